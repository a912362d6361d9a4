"""The planner against measurement (issue 20), on generated schemas: build and report.

For 5, 8, 10, 12, 16 and 20 object features (``tests/support/plan_schemas.py``: 3–6 states, the
truth over 3–10 of them, 3 000 trials, half on objects outside the catalog), each of
``--seeds`` data seeds (default ten: 0-9) and each command line — the default one, then
``--no-protocol`` where the default refuses for the wire, then the networks the refusal
suggests where it refuses for size — this runs, for ``build`` and for ``report`` (with
``--ess-grid none --replicates 0 --no-figures``):

* the command with ``--plan`` (its latency: the time a refusal takes) and reads the plan's
  total time and peak memory;
* the command itself in a child process: wall time, CPU time (user + system), peak RSS
  (``ru_maxrss``), exit code, and whether anything but the one-line refusal reached stderr;

and prints, per command, shape and command line, the minimum, maximum and worst (farthest
from 1) of estimate / measured for time (against CPU time: on a shared, loaded machine the
CPU time is what an idle machine's wall time would be; against wall time too) and for
peak memory, with the largest refusal latency. A ratio within 0.5–2 is the planner's
target; the estimate compared is the plan's expected time (DP+MCMC converging in its first
round), not its bound; the bound ("at most") against CPU time is printed too, and whether
every build stayed within the default limits (60 s CPU, 1 GiB peak). ``--json FILE`` keeps every row; ``--replan FILE`` re-runs only the
plans of those rows (after recalibrating :mod:`graspaff.compiler.plan.costs`) and prints the
summary against the stored measurements.
Run: ``nice -n 10 .venv/bin/python tests/bench/scale/bench_plan.py [--sizes 5,8] [--seeds 0-9]
[--what build,report] [--json rows.json]``.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "tests" / "support"))

from plan_schemas import generated  # noqa: E402

BUILD = r"""
import resource, sys, time
from graspaff.cli import main
t0 = time.perf_counter()
code = main(sys.argv[1:])
ru = resource.getrusage(resource.RUSAGE_SELF)
print("BENCH", code, time.perf_counter() - t0, ru.ru_maxrss, ru.ru_utime + ru.ru_stime,
      file=sys.stderr)
"""
_PLAN = re.compile(r"plan: ~([\d,.]+) s(?:, at most ~([\d,.]+) s)?, peak ~([\d,.]+) (MiB|GiB)")


def _plan(args: list[str]) -> dict:
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "graspaff", *args, "--plan"], capture_output=True,
                       text=True, timeout=120)
    out = {"latency": time.perf_counter() - t0, "rc": p.returncode}
    m = _PLAN.search(p.stdout)
    if m:
        out["est_s"] = float(m.group(1).replace(",", ""))
        out["worst_s"] = float((m.group(2) or m.group(1)).replace(",", ""))
        out["est_mb"] = float(m.group(3).replace(",", "")) * (1024 if m.group(4) == "GiB" else 1)
    last = p.stdout.strip().splitlines()[-1:] or p.stderr.strip().splitlines()[-1:] or [""]
    out["verdict"] = last[0]
    return out


def _build(args: list[str], timeout: float) -> dict:
    t0 = time.perf_counter()
    try:
        p = subprocess.run([sys.executable, "-c", BUILD, *args], capture_output=True, text=True,
                           timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"outcome": f"killed at {timeout:.0f} s", "wall": time.perf_counter() - t0}
    res = {"wall": time.perf_counter() - t0}
    lines = p.stderr.splitlines()
    bench = [x for x in lines if x.startswith("BENCH ")]
    other = [x for x in lines if not x.startswith("BENCH ")]
    if bench:
        _, code, wall, rss, cpu = bench[-1].split()
        res.update(code=int(code), wall=float(wall), mb=int(rss) / 1024, cpu=float(cpu))
    else:
        res["code"] = p.returncode
    res["clean"] = len(other) <= (1 if res["code"] else 0) and "Traceback" not in p.stderr
    res["outcome"] = ("built" if res["code"] == 0 else
                      f"refused in {res['wall']:.1f} s: {other[-1] if other else '?'}")
    return res


def _seeds(text: str) -> list[int]:
    """``0-9`` or ``0,3,5``."""
    if "-" in text:
        lo, hi = text.split("-")
        return list(range(int(lo), int(hi) + 1))
    return [int(x) for x in text.split(",")]


def _lines_for(base: list[str], a, n: int, seed: int, rows: list) -> None:
    """The default command line, then what its refusal suggests (at most 4 lines)."""
    lines = [("default", [])]
    seen = set()
    while lines:
        label, extra = lines.pop(0)
        if label in seen or len(seen) > 3:
            continue
        seen.add(label)
        pl = _plan(base + extra)
        b = _build(base + extra, a.timeout)
        print(f"[{base[0]} {n} features, seed {seed}, {label}] plan {pl.get('est_s')} s "
              f"{pl.get('est_mb')} MiB ({pl['latency']:.1f} s); {b['outcome'][:90]}, "
              f"cpu {b.get('cpu', 0):.1f} s, {b.get('mb', 0):.0f} MiB", file=sys.stderr, flush=True)
        rows.append({"cmd": base[0], "n": n, "seed": seed, "label": label, "extra": extra,
                     "plan": pl, "run": b})
        why = b["outcome"]
        if "--no-protocol" in why and "--no-protocol" not in extra:
            lines.append((label.replace("default", "") + " --no-protocol", extra + ["--no-protocol"]))
        m = re.search(r"\(--networks ([\w,]+)(?: --default (\w+))?\)", why)
        if m and m.group(1) not in extra:   # the advice again, on a smaller set of networks
            keep = [x for k, x in enumerate(extra) if x not in ("--networks", "--default")
                    and (k == 0 or extra[k - 1] not in ("--networks", "--default"))]
            more = ["--networks", m.group(1)] + (["--default", m.group(2)] if m.group(2) else [])
            base_label = label.split(" --networks")[0]
            lines.append((f"{base_label} --networks {m.group(1)}".strip(), keep + more))


def _ratio(pl: dict, b: dict, key: str, meas: str) -> float | None:
    if b.get("code") != 0 or key not in pl or not b.get(meas):
        return None
    return pl[key] / b[meas]


def _summary(rows: list[dict]) -> None:
    """Per (command, shape, command line): worst and spread of estimate / measured."""
    import os
    print(f"\nload average at the end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print("\ncommand | features | command line | runs | ran | time est/CPU min–max (worst) | "
          "time est/wall min–max | memory est/peak min–max (worst) | refusal latency max s | "
          "CPU s max | peak MiB max | stderr clean | bound/CPU min | every build ≤ limits")
    print("---|---|---|---|---|---|---|---|---|---|---|---|---|---")
    groups: dict[tuple, list] = {}
    for r in rows:
        groups.setdefault((r["cmd"], r["n"], r["label"]), []).append(r)
    for (cmd, n, label), rs in sorted(groups.items()):
        ran = [r for r in rs if r["run"].get("code") == 0]

        def span(key, meas):
            vals = [v for v in (_ratio(r["plan"], r["run"], key, meas) for r in rs) if v]
            if not vals:
                return "—"
            worst = max(vals, key=lambda v: max(v, 1 / v))
            return f"{min(vals):.2f}–{max(vals):.2f} ({worst:.2f})"
        refused = [r["plan"]["latency"] for r in rs if r["run"].get("code") not in (0, None)]
        print(f"{cmd} | {n} | {label} | {len(rs)} | {len(ran)} | {span('est_s', 'cpu')} | "
              f"{span('est_s', 'wall')} | {span('est_mb', 'mb')} | "
              f"{max(refused):.1f} | " if refused else
              f"{cmd} | {n} | {label} | {len(rs)} | {len(ran)} | {span('est_s', 'cpu')} | "
              f"{span('est_s', 'wall')} | {span('est_mb', 'mb')} | — | ", end="")
        print(f"{max((r['run'].get('cpu', 0) for r in ran), default=0):.1f} | "
              f"{max((r['run'].get('mb', 0) for r in ran), default=0):.0f} | "
              f"{'yes' if all(r['run'].get('clean') for r in rs) else 'NO'} | "
              f"{min((_ratio(r['plan'], r['run'], 'worst_s', 'cpu') or 9e9 for r in ran), default=0):.2f} | "
              f"{'yes' if all(r['run'].get('cpu', 0) <= LIMIT_S and r['run'].get('mb', 0) <= LIMIT_MB for r in ran) else 'NO'}")


LIMIT_S, LIMIT_MB = 60.0, 1024.0     # the default --max-time and --max-memory
REPORT_FAST = ["--ess-grid", "none", "--replicates", "0", "--no-figures", "-q"]


def _base(cmd: str, work: Path, n: int) -> list[str]:
    common = ["--schema", str(work / "s.toml"), "--data", str(work / "t.csv")]
    if cmd == "build":
        return ["build", *common, "--out", str(work / f"g{n}.msgpack"), "-q"]
    return ["report", *common, "--out", str(work / f"r{n}"), *REPORT_FAST]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="5,8,10,12,16,20")
    ap.add_argument("--seeds", default="0-9", help="data seeds: 0-9 (default) or 0,3,5")
    ap.add_argument("--timeout", type=float, default=300)
    ap.add_argument("--what", default="build,report",
                    help="build, report or both (the report with " + " ".join(REPORT_FAST) + ")")
    ap.add_argument("--json", metavar="FILE", help="also write every row (plan and measurement)")
    ap.add_argument("--summary", metavar="FILE", nargs="+",
                    help="print the summary of --json files (e.g. of runs split by --sizes)")
    ap.add_argument("--replan", metavar="FILE",
                    help="re-run only the plans of a --json file's rows (after recalibrating "
                         "the cost model) and print the summary against its measurements")
    a = ap.parse_args()
    rows: list[dict] = []
    if a.summary:
        import json
        for f in a.summary:
            rows += json.loads(Path(f).read_text())
        _summary(rows)
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        if a.replan:
            import json
            rows = json.loads(Path(a.replan).read_text())
        for r in rows:
            toml, csv = generated(r["n"], r["seed"])
            (work / "s.toml").write_text(toml)
            (work / "t.csv").write_text(csv)
            r["plan"] = _plan(_base(r["cmd"], work, r["n"]) + r["extra"])
        if not a.replan:
            for seed in _seeds(a.seeds):
                for n in [int(x) for x in a.sizes.split(",")]:
                    toml, csv = generated(n, seed)
                    (work / "s.toml").write_text(toml)
                    (work / "t.csv").write_text(csv)
                    for cmd in ("build", "report"):
                        if cmd in a.what:
                            _lines_for(_base(cmd, work, n), a, n, seed, rows)
                    if a.json:
                        import json
                        Path(a.json).write_text(json.dumps(rows, indent=1))
    _summary(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())

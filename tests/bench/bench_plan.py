"""The build planner against measurement (issue 20), on generated schemas.

For 5, 8, 10, 12, 16 and 20 object features (``tests/plan_schemas.py``: 3–6 states, the
truth over 3–10 of them, 3 000 trials, half on objects outside the catalog) and each command
line — the default one, and ``--no-protocol`` where the default refuses for the wire, and the
networks the refusal suggests where it refuses for size — this runs

* ``graspaff build --plan`` (its latency: the time a refusal takes) and reads the plan's
  total time and peak memory;
* the build itself in a child process: wall time, peak RSS (``ru_maxrss``), exit code, and
  whether anything but the one-line refusal reached stderr (a warning or a traceback);

and prints estimate / measured for both, against wall time and against the child's CPU time
(user + system: on a shared, loaded machine the CPU time is what an idle machine's wall time
would be). A ratio within 0.5–2 is the planner's target; the estimate compared is the
plan's expected time (DP+MCMC converging in its first round), not its bound.
Run: ``.venv/bin/python tests/bench/bench_plan.py [--sizes 5,8] [--seeds 0]``.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))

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
_PLAN = re.compile(r"plan: ~([\d,.]+) s(?:, at most ~[\d,.]+ s)?, peak ~([\d,.]+) (MiB|GiB)")


def _plan(args: list[str]) -> dict:
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "graspaff", *args, "--plan"], capture_output=True,
                       text=True, timeout=120)
    out = {"latency": time.perf_counter() - t0, "rc": p.returncode}
    m = _PLAN.search(p.stdout)
    if m:
        out["est_s"] = float(m.group(1).replace(",", ""))
        out["est_mb"] = float(m.group(2).replace(",", "")) * (1024 if m.group(3) == "GiB" else 1)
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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="5,8,10,12,16,20")
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--timeout", type=float, default=300)
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for seed in [int(x) for x in a.seeds.split(",")]:
            for n in [int(x) for x in a.sizes.split(",")]:
                toml, csv = generated(n, seed)
                (work / "s.toml").write_text(toml)
                (work / "t.csv").write_text(csv)
                base = ["build", "--schema", str(work / "s.toml"), "--data", str(work / "t.csv"),
                        "--out", str(work / f"g{n}.msgpack"), "-q"]
                lines = [("default", [])]
                seen = set()
                while lines:
                    label, extra = lines.pop(0)
                    if label in seen or len(seen) > 3:
                        continue
                    seen.add(label)
                    pl = _plan(base + extra)
                    print(f"[{n} features, seed {seed}, {label}] plan: {pl.get('est_s')} s, "
                          f"{pl.get('est_mb')} MiB, {pl['latency']:.1f} s", file=sys.stderr,
                          flush=True)
                    b = _build(base + extra, a.timeout)
                    rows.append((n, seed, label, pl, b))
                    why = b["outcome"]
                    if "--no-protocol" in why and "--no-protocol" not in extra:
                        lines.append((label.replace("default", "") + " --no-protocol", extra + ["--no-protocol"]))
                    m = re.search(r"\(--networks ([\w,]+)(?: --default (\w+))?\)", why)
                    if m and "--networks" not in extra:
                        more = ["--networks", m.group(1)] + (["--default", m.group(2)] if m.group(2) else [])
                        lines.append((f"{label} --networks {m.group(1)}".strip(), extra + more))
    print("\nfeatures | seed | command line | plan s | build wall s | build CPU s | plan/wall | "
          "plan/CPU | plan MiB | peak MiB | MiB ratio | plan latency s | outcome | stderr clean")
    print("---|---|---|---|---|---|---|---|---|---|---|---|---|---")
    for n, seed, label, pl, b in rows:
        built = b.get("code") == 0
        sr = f"{pl['est_s'] / b['wall']:.2f}" if built and "est_s" in pl else "—"
        cr = f"{pl['est_s'] / b['cpu']:.2f}" if built and "est_s" in pl else "—"
        mr = f"{pl['est_mb'] / b['mb']:.2f}" if built and "est_mb" in pl and "mb" in b else "—"
        print(f"{n} | {seed} | {label} | {pl.get('est_s', '—')} | {b['wall']:.1f} | "
              f"{b.get('cpu', 0):.1f} | {sr} | {cr} | "
              f"{pl.get('est_mb', '—')} | {b.get('mb', 0):.0f} | {mr} | {pl['latency']:.1f} | "
              f"{b['outcome']} | {'yes' if b.get('clean') else 'NO'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

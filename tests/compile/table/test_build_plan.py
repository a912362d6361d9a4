"""The build planner (issue 20): every stage estimated before learning; refusals in one line
that name the network, the stage, the estimate, the limit and what to change."""

from __future__ import annotations

import re

import pytest

from graspaff.cli import main
from graspaff.compiler.plan import plan_build
from graspaff.schema import load_schema, parse_schema
from plan_schemas import generated


@pytest.fixture(scope="module")
def gen(tmp_path_factory):
    """Generated schemas and trials (5, 8 and 20 object features) as files."""
    d = tmp_path_factory.mktemp("gen")
    out = {}
    for n in (5, 8, 20):
        toml, csv = generated(n, 0)
        (d / f"s{n}.toml").write_text(toml)
        (d / f"t{n}.csv").write_text(csv)
        out[n] = (d / f"s{n}.toml", d / f"t{n}.csv")
    return out


def _no_learning(monkeypatch):
    import graspaff.compiler.learn.structure as st

    def boom(*a, **k):
        raise AssertionError("a network was learned before the refusal")
    monkeypatch.setattr(st, "learn_structure", boom)


def test_plan_lists_every_stage_and_fits_for_the_bundled_schema(schema):
    p = plan_build(schema, ["dp", "dpmcmc", "k2", "en", "bma"], 758)
    names = {(s.networks, s.name) for s in p.stages}
    assert {(("dp", "dpmcmc", "bma"), "structure scores"), (("dp", "dpmcmc", "bma"), "exact DP"),
            (("dpmcmc", "bma"), "DP+MCMC"), (("k2",), "structure search"),
            (("en",), "answers"), (("en",), "intervals"), (("en",), "verification"),
            (("en",), "encoding")} <= names
    assert p.refusal() is None and p.seconds < p.max_seconds and p.peak_bytes < p.max_bytes
    assert p.lines()[0].startswith("plan: ~")


def test_en_too_big_is_refused_before_learning_in_one_line(gen, monkeypatch, capsys):
    _no_learning(monkeypatch)
    s, t = gen[8]
    rc = main(["build", "--schema", str(s), "--data", str(t), "--dry-run", "-q"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and err.startswith("graspaff build: build refused before learning")
    assert "network en, stage answers" in err and "limit" in err
    assert "--networks dp,dpmcmc,k2,bma" in err           # what to change, runnable as written
    assert "Traceback" not in err and "payload." not in err


def test_plan_prints_and_writes_nothing(gen, monkeypatch, capsys, tmp_path):
    _no_learning(monkeypatch)
    s, t = gen[8]
    out = tmp_path / "x.msgpack"
    assert main(["build", "--schema", str(s), "--data", str(t), "--out", str(out), "--plan"]) == 0
    text = capsys.readouterr().out
    assert text.startswith("plan: ~") and "en: answers" in text
    assert "refused before learning" in text.splitlines()[-1]
    assert not out.exists()


def test_dp_beyond_the_memory_limit_names_the_stage_and_the_fix(gen):
    schema = load_schema(gen[20][0])
    p = plan_build(schema, ["dp", "k2"], 3000)
    line = p.refusal()
    assert re.search(r"network dp, stage exact DP: ~[\d.,]+ GiB \(limit 1\.00 GiB, --max-memory\)", line)
    assert "--networks k2 --default k2" in line
    assert plan_build(schema, ["k2"], 3000).refusal() is None


def test_time_limit_is_blamed_on_the_largest_stage(gen):
    schema = load_schema(gen[5][0])
    p = plan_build(schema, ["dp", "dpmcmc", "k2", "en", "bma"], 3000, max_seconds=5)
    line = p.refusal()
    assert "stage intervals" in line and "(limit 5.0 s, --max-time)" in line
    assert "--no-intervals" in line


def test_the_mcmc_bound_follows_the_time_limit_and_the_user(gen):
    schema = load_schema(gen[5][0])
    nets = ["dp", "dpmcmc", "bma"]
    roomy = plan_build(schema, nets, 3000, max_seconds=10_000).mcmc_max_samples
    tight = plan_build(schema, nets, 3000, max_seconds=15).mcmc_max_samples
    assert roomy == 160_000 and 5000 <= tight < roomy
    given = plan_build(schema, nets, 3000, max_seconds=15, mcmc={"max_samples": 80_000},
                       mcmc_max_given=True)
    assert given.mcmc_max_samples == 80_000                # never lowered behind the user's back


def _wide_schema(n_vars: int, states: int = 3) -> str:
    v = "".join(f'[[variable]]\nname = "f{k}"\nrole = "object"\nlayer = 1\n'
                f'states = [{", ".join(chr(34) + f"s{j}" + chr(34) for j in range(states))}]\n'
                for k in range(n_vars))
    return ('[schema]\nname = "wide"\n[goal]\nvariable = "y"\nstate = "a"\n'
            '[structure]\nwithin_layer_edges = false\n[structure.engineered]\ny = ["f0", "act"]\n'
            + v + '[[variable]]\nname = "act"\nrole = "action"\nlayer = 1\nstates = ["p", "q"]\n'
            '[[variable]]\nname = "y"\nrole = "effect"\nlayer = 2\nintervened = false\n'
            'states = ["a", "b"]\n')


def test_table_format_limits_are_checked_before_learning_by_name():
    p = plan_build(parse_schema(_wide_schema(31)), ["k2", "en"], 100)
    line = p.refusal()
    assert "stage table format: 33 variables (a table holds at most 32)" in line
    assert "payload" not in line
    p = plan_build(parse_schema(_wide_schema(2, states=300)), ["en"], 100)
    assert "variable 'f0' has 300 states (a table holds at most 255)" in p.refusal()


def test_build_accepts_max_parents_and_records_it(bundled_csv, tmp_path, capsys):
    out = tmp_path / "t.msgpack"
    assert main(["build", "--data", str(bundled_csv), "--out", str(out), "--networks", "dp,k2",
                 "--max-parents", "2", "--no-intervals", "-q"]) == 0
    from graspaff.runtime.table.lookup import load_table
    t = load_table(out)
    assert t.provenance["params"]["max_parents"] == 2


def test_every_documented_limit_is_the_enforced_one():
    from pathlib import Path

    from graspaff.compiler.infer.inference import MAX_DENSE_CELLS, MAX_FACTOR_CELLS
    from graspaff.compiler.learn.structure import DP_MAX_VARS, FAMILY_BUDGET
    from graspaff.compiler.plan import DEFAULT_MAX_MEMORY, DEFAULT_MAX_SECONDS
    from graspaff.runtime.table.format import DEFAULT_LIMITS
    doc = (Path(__file__).resolve().parents[3] / "docs" / "schema.md").read_text()
    limits = doc[doc.index("## Limits"):doc.index("## The trial CSV")]
    sup = str.maketrans("0123456789", "⁰¹²³⁴⁵⁶⁷⁸⁹")
    assert f"at most {DEFAULT_LIMITS.max_variables} in a table" in limits
    assert f"(`dp`, `dpmcmc`, `bma`) at most {DP_MAX_VARS} " in limits
    assert f"2{str(MAX_FACTOR_CELLS.bit_length() - 1).translate(sup)} = {MAX_FACTOR_CELLS:,}" in limits
    assert f"at most {DEFAULT_LIMITS.max_block_rows:,} points" in limits
    assert f"stay within 2{str(FAMILY_BUDGET.bit_length() - 1).translate(sup)} " in limits
    assert f"`--max-time` ({DEFAULT_MAX_SECONDS:g} s) and `--max-memory` ({DEFAULT_MAX_MEMORY >> 20} MiB)" in limits
    assert f"at most {MAX_DENSE_CELLS:,} cells" in limits
    from graspaff.compiler.evaluate.linkstrength import JOINT_CELLS
    assert f"the joint where it has at most {JOINT_CELLS:,} cells" in limits
    assert "20,000,000 cells (exact dense inference)" not in limits


def test_report_refuses_what_build_refuses_and_never_a_dense_view(gen, monkeypatch, capsys,
                                                                  tmp_path):
    """20 features: the report refuses before learning with build's own line (DP's memory,
    EN's CPT) and the advice build gives; no stage is a dense view any more."""
    _no_learning(monkeypatch)
    s, t = gen[20]
    src = ["--schema", str(s), "--data", str(t)]
    main(["build", *src, "--table", str(tmp_path / "t.msgpack"), "--plan", "--no-protocol"])
    build_line = capsys.readouterr().out.strip().splitlines()[-1]
    rc = main(["report", *src, "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and err.startswith("graspaff report: report refused before learning")
    assert err == "graspaff report: " + build_line.replace("build refused", "report refused", 1)
    assert "(--networks k2 --default k2)" in err and "dense view" not in err
    assert not (tmp_path / "r").exists()
    assert main(["report", *src, "--out", str(tmp_path / "r"), "--plan"]) == 0
    assert "dense view" not in capsys.readouterr().out


def test_dpmcmc_rounds_appear_in_progress_and_the_plan_comes_first(bundled_csv):
    from graspaff.compiler.tabulate import rebuild
    from graspaff.compiler.settings import DEFAULT_SETTINGS, BuildSettings
    said = []
    settings = BuildSettings(networks=("dpmcmc",), intervals=False,
                             learning=DEFAULT_SETTINGS.replace(mcmc_samples=200, mcmc_burn_in=1000,
                                                               mcmc_chains=2))
    result, _ = rebuild("unused", settings, data=bundled_csv, write=False, progress=said.append)
    assert said[0].startswith("plan: ~")
    rounds = [s for s in said if "dpmcmc: round" in s]
    assert rounds and re.search(r"round 1: 200 samples per chain, between-chain spread [\d.]+", rounds[0])
    st = [a for a in result.arrays if a.name == "dpmcmc"][0].settings["structure"]
    assert st["starts"] == ["dp-map", "empty"] and st["stopped_by"] in ("converged", "max_samples")


def test_a_learned_network_too_big_is_refused_right_after_its_structure(gen):
    from graspaff.compiler.plan import BuildPlan, plan_network
    schema = load_schema(gen[8][0])
    parents = [()] * schema.n
    parents[schema.goal_index] = tuple(range(schema.n - 1))     # every feature and action
    p = BuildPlan(plan_network("k2", schema, parents), 1 << 30, 60.0, ("k2", "dp"))
    line = p.refusal()
    assert "network k2, stage answers" in line and "--networks dp" in line


def test_an_explicit_interval_bootstrap_that_does_not_fit_is_refused_before_learning(tmp_path,
                                                                                   monkeypatch,
                                                                                   capsys):
    """Each bootstrap resample is one more structure search: at 12 features their DP
    searches alone break the time limit, so an explicit --interval-bootstrap 12 is refused
    before learning, naming the stage and --interval-bootstrap 0; the default count is
    lowered instead (here to 0: the plan then has no bootstrap stage and says why)."""
    _no_learning(monkeypatch)
    toml, csv = generated(12, 1)
    (tmp_path / "s.toml").write_text(toml)
    (tmp_path / "t.csv").write_text(csv)
    base = ["build", "--schema", str(tmp_path / "s.toml"), "--data", str(tmp_path / "t.csv"),
            "--table", str(tmp_path / "t.msgpack"), "--no-protocol", "--networks", "dp,dpmcmc,k2,bma"]
    assert main([*base, "--interval-bootstrap", "12"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "stage structure bootstrap (intervals):" in err
    assert "--interval-bootstrap 0" in err
    assert main([*base, "--plan"]) == 0
    out = capsys.readouterr().out
    assert "stage structure bootstrap" not in out and "the plan fits the limits" in out
    assert re.search(r"structure bootstrap for the intervals: \d+ resamples \(12 would take "
                     r"~[\d,]+ s, over the 60 s limit; --interval-bootstrap sets it\)", out)


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """3 object features, 600 trials: a build of dp and k2 takes a few seconds."""
    d = tmp_path_factory.mktemp("small")
    toml, csv = generated(3, 0, trials=600)
    (d / "s.toml").write_text(toml)
    (d / "t.csv").write_text(csv)
    return ["build", "--schema", str(d / "s.toml"), "--data", str(d / "t.csv"),
            "--networks", "dp,k2", "--no-next-trial"]


def _limit_between_bootstraps(small):
    """A --max-time that the default 12 resamples exceed and no resamples fit."""
    from graspaff.compiler.tabulate import DEFAULT_BUILD, rebuild
    from graspaff.schema import load_schema
    s, t = small[small.index("--schema") + 1], small[small.index("--data") + 1]
    sets = DEFAULT_BUILD.replace(networks=("dp", "k2"), default="dp", next_trial=False)
    full = rebuild("x", sets.replace(interval_bootstrap=12), data=t, schema=load_schema(s),
                   plan_only=True)
    none = rebuild("x", sets.replace(interval_bootstrap=0), data=t, schema=load_schema(s),
                   plan_only=True)
    assert none.worst_seconds < full.worst_seconds
    return round((none.worst_seconds + full.worst_seconds) / 2, 3)


def test_the_default_interval_bootstrap_shrinks_to_fit_and_says_so(small, tmp_path, capsys,
                                                                    caplog):
    """With the limit lowered so that the default 12 resamples do not fit, the build picks
    fewer (the largest that fits), says so in the plan and in progress, and records the count
    it used; an explicit --interval-bootstrap 12 is refused in one line."""
    import logging
    caplog.set_level(logging.INFO, logger="graspaff.build")
    limit = _limit_between_bootstraps(small)
    lim = ["--max-time", str(limit)]
    assert main([*small, *lim, "--out", str(tmp_path / "p.msgpack"), "--plan"]) == 0
    out = capsys.readouterr().out
    m = re.search(r"structure bootstrap for the intervals: (\d+) resamples \(12 would take "
                  r"~[\d.,]+ s, over the [\d.,]+ s limit; --interval-bootstrap sets it\)", out)
    assert m and int(m.group(1)) < 12 and "the plan fits the limits" in out
    table = tmp_path / "t.msgpack"
    assert main([*small, *lim, "--out", str(table), "-v"]) == 0
    err = caplog.text
    said = re.findall(r"structure bootstrap for the intervals: (\d+) resamples \(", err)
    assert said and int(said[-1]) <= int(m.group(1))     # lowered again only if the learned
    from graspaff.runtime.table.lookup import load_table  # structures need it
    assert load_table(table).provenance["params"]["interval_bootstrap"] == int(said[-1])
    assert main([*small, *lim, "--out", str(tmp_path / "x.msgpack"),
                 "--interval-bootstrap", "12"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("graspaff build: build refused before learning")
    assert "--max-time" in err and not (tmp_path / "x.msgpack").exists()


def test_the_step_down_after_the_bootstrap_is_one_line_and_recorded(small, tmp_path,
                                                                     monkeypatch, caplog):
    """When the resampled DAGs' intervals break the limit, the default count falls back
    one resample at a time until they fit: progress says it once (the count used and what
    the first one would have taken), and the table records the count used."""
    import logging
    from graspaff.compiler.plan import planner
    from graspaff.compiler.plan.costs import Cost
    real, calls = planner.member_interval_stage, []

    def priced(name, schema, members, draws=400):
        calls.append(name)
        st = real(name, schema, members, draws)
        # the first three counts tried (two networks each) are too slow
        st.cost = Cost(1000.0 if len(calls) <= 6 else 0.1, st.cost.bytes)
        return st
    monkeypatch.setattr(planner, "member_interval_stage", priced)
    caplog.set_level(logging.INFO, logger="graspaff.build")
    table = tmp_path / "t.msgpack"
    assert main([*small, "--out", str(table), "-v"]) == 0
    said = re.findall(r"structure bootstrap for the intervals: (\d+) resamples \(the resampled "
                      r"DAGs learned: (\d+) would take ~([\d,]+) s", caplog.text)
    assert said == [("9", "12", said[0][2])] and float(said[0][2].replace(",", "")) > 1000
    from graspaff.runtime.table.lookup import load_table
    assert load_table(table).provenance["params"]["interval_bootstrap"] == 9


def test_with_room_the_default_is_the_full_bootstrap_and_no_word_of_it(small):
    from graspaff.compiler.plan import plan_build
    from graspaff.schema import load_schema
    schema = load_schema(small[small.index("--schema") + 1])
    p = plan_build(schema, ["dp", "k2"], 600)
    assert p.interval_bootstrap == 12 and p.bootstrap_note == ""
    assert plan_build(schema, ["dp", "k2"], 600, interval_bootstrap=3).interval_bootstrap == 3
    assert plan_build(schema, ["dp", "k2"], 600, max_seconds=1.0).refusal()   # nothing fits


def test_report_learns_dpmcmc_with_the_bound_build_chooses(bundled_csv, tmp_path, capsys,
                                                          monkeypatch):
    """The report evaluates the DP+MCMC build would ship: the same doubling bound (on the
    bundled trials lower than the settings' 160 000), said in its plan; --max-samples wins."""
    from graspaff.compiler.tabulate import DEFAULT_BUILD, rebuild
    from graspaff.compiler.settings import DEFAULT_SETTINGS
    want = rebuild("x", DEFAULT_BUILD, data=bundled_csv, plan_only=True).mcmc_max_samples
    assert want < DEFAULT_SETTINGS.mcmc_max_samples
    seen = {}
    import graspaff.compiler.report.assemble as assemble

    def fake(data, out, *, settings, **kw):        # what the report would learn with
        seen["bound"] = settings.mcmc_max_samples
        raise SystemExit(0)
    monkeypatch.setattr(assemble, "build_report", fake)
    base = ["report", "--data", str(bundled_csv), "--out", str(tmp_path / "r"), "-q"]
    assert main([*base, "--plan"]) == 0
    out = capsys.readouterr().out
    assert f"DP+MCMC doubles up to {want:,} samples per chain, the bound build chooses" in out
    with pytest.raises(SystemExit):
        main(base)
    assert seen["bound"] == want
    with pytest.raises(SystemExit):
        main([*base, "--max-samples", "10000"])
    assert seen["bound"] == 10000


def test_the_intervals_after_the_bootstrap_follow_each_structure_and_its_share():
    """Once the resampled DAGs are known (gen12 seed 6: most picked the goal's two parents,
    one gave it seven), the interval stage costs each structure's own answer and redrawn
    CPTs by its share of the draws: the small structure alone is cheap, the mixture is
    priced by the large one, and more of the large one costs more. (The old model priced
    every draw over the union of the axes: ~3 000 s planned for dp against 104 s measured;
    now ~51 s against 39 s CPU, 16 chunks of 256 MiB.)"""
    from graspaff.compiler.plan.planner import member_interval_stage
    s = parse_schema(generated(12, 6)[0])
    ix, g = s.index, s.goal_index
    small, large = [()] * s.n, [()] * s.n           # the DAGs learned (no action parent)
    small[g] = (ix("f5"), ix("f8"))
    large[g] = tuple(ix(f) for f in ("f1", "f4", "f5", "f6", "f7", "f9", "f11"))
    alone = member_interval_stage("dp", s, [(1.0, small)])
    mix = member_interval_stage("dp", s, [(0.833, small), (0.167, large)])
    heavy = member_interval_stage("dp", s, [(0.5, small), (0.5, large)])
    assert alone.cost.seconds < 5 < mix.cost.seconds < heavy.cost.seconds
    assert 20 < mix.cost.seconds < 80            # measured 39 s CPU for this mixture
    assert mix.cost.bytes < (1 << 30) and "2 structures" in mix.detail
    assert "17% of the draws" in mix.detail


def test_no_word_of_the_bootstrap_when_something_else_is_too_big(gen, monkeypatch, capsys):
    """EN's intervals alone break a low --max-memory: the refusal names them, and the plan
    does not claim the bootstrap was lowered for it."""
    _no_learning(monkeypatch)
    s, t = gen[5]
    rc = main(["build", "--schema", str(s), "--data", str(t), "--max-memory", "150", "--plan"])
    out = capsys.readouterr().out
    assert rc == 0 and "structure bootstrap for the intervals:" not in out
    assert out.strip().splitlines()[-1].startswith("build refused before learning: network en, "
                                                   "stage intervals")


def test_every_draw_of_a_learned_network_is_priced_with_the_saturated_family():
    """Issue 33: a learned network's intervals go through the saturated goal family at every
    draw (compiler/infer/extrapolation.py), bootstrap or not, so the planner adds it with a
    share of 1 — and not for EN, whose goal already has the saturated parents."""
    from graspaff.compiler.learn.bootstrap import saturated_parents
    from graspaff.compiler.plan.planner import averaged_members, member_interval_stage
    from graspaff.schema import default_schema
    s = default_schema()
    g, ix = s.goal_index, s.index
    dp = [()] * s.n
    dp[g] = (ix("rigidity"), ix("texture"))
    en = [()] * s.n
    en[g] = saturated_parents(s)
    full = list(dp)
    full[g] = saturated_parents(s)
    assert averaged_members(s, dp, 0) == [(1.0, dp), (1.0, full)]
    assert averaged_members(s, dp, 12) == [(1.0, dp), (1.0, full)]
    assert averaged_members(s, en, 0) is None and averaged_members(s, en, 12) == [(1.0, en)]
    with_sat = member_interval_stage("dp", s, [(1.0, dp)])
    assert "2 structures" in with_sat.detail
    assert member_interval_stage("en", s, [(1.0, en)]).cost.seconds < with_sat.cost.seconds

"""Issue 10: compiler and runtime cost in proportion to what the table stores.

* The new runtime gives exactly the answers of the previous one (format 1, per-point
  expansion) on the bundled table, every network, every extended point — pinned by digests
  the old runtime computed (``tests/compile/table/data/golden_answers_v1.json``), and the new compiler
  rebuilds those very answers.
* Relevance: the axes an answer depends on, checked against the dense joint (brute force):
  constant along every other axis, and really varying along the kept ones.
* At 8 and 10 object features, table answers equal pgmpy's variable elimination on ≥ 2 000
  sampled points with unknowns; at 16 features the table (4·10⁹ extended object points)
  loads with memory in proportion to its file.
* Refusals: a schema past the wire's limits, past the DP's, or whose answers would not fit
  memory gives one line, exit 2, no traceback, no file.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from graspaff.cli import main
from graspaff.compiler import tabulate as B
from graspaff.compiler.dataset import Dataset
from graspaff.compiler.infer.inference import (ModelTooLargeError, joint, stability_compact,
                                         stability_table)
from graspaff.compiler.learn.params import fit_network
from graspaff.compiler.infer.relevance import pea_object_vars, stability_vars
from graspaff.runtime import load_table
from graspaff.schema import load_schema, parse_schema
from helpers import random_dataset, schema_toml
from scaling import scaled_grasp

GOLDEN = Path(__file__).parent / "data" / "golden_answers_v1.json"


def answer_digests(t) -> dict:
    """SHA-256 per network and answer kind over every extended point (as the v1 runtime)."""
    out = {}
    for k, name in enumerate(t.networks):
        h = {kind: hashlib.sha256() for kind in ("stability", "support", "pda", "pea", "best", "pea_best")}
        for o in range(t.n_object_points):
            for a in range(t.n_action_points):
                h["stability"].update(repr(tuple(t.stability_raw(o, a, k))).encode())
                h["support"].update(repr(t.support_raw(o, a, k)).encode())
            h["pda"].update(repr(tuple(t.pda_raw(o, k))).encode())
            h["pea"].update(repr(tuple(t.pea_raw(o, k))).encode())
            h["best"].update(repr(tuple(t.best_raw(o, k))).encode())
            h["pea_best"].update(repr(tuple(t.pea_best_raw(o, k))).encode())
        out[name] = {kind: x.hexdigest() for kind, x in h.items()}
    return out


# The v1 tables were built with PEA's design prior (issue 11 made uniform the default);
# unknown features meant "independent" then and still do by default.
_PEA_KINDS = ("pea", "pea_best")


def test_new_runtime_and_compiler_give_the_v1_answers(default_build):
    """Built from the bundled trials with the defaults, every answer equals the one the v1
    runtime gave on the v1 shipped table (stability, support, PDA, best); PEA and its best
    action too when built as v1 was, below."""
    from graspaff.compiler.infer.unknowns import DEFAULT_UNKNOWN
    assert DEFAULT_UNKNOWN == "independent", "the v1 stability answers assume independent"
    result, _ = default_build
    want = json.loads(GOLDEN.read_text())
    got = answer_digests(result.table)
    for name in want:
        for kind in want[name]:
            if kind not in _PEA_KINDS:
                assert got[name][kind] == want[name][kind], (name, kind)


def test_built_with_the_v1_settings_every_answer_is_the_v1_one(tmp_path, capsys):
    """``--pea-prior design --unknown independent``: PEA and PEA best as well."""
    out = tmp_path / "v1.msgpack"
    assert main(["build", "--out", str(out), "--pea-prior", "design", "--unknown",
                 "independent", "-q"]) == 0
    capsys.readouterr()
    want = json.loads(GOLDEN.read_text())
    got = answer_digests(load_table(out))
    for name in want:
        for kind in want[name]:
            assert got[name][kind] == want[name][kind], (name, kind)


def test_shipped_table_gives_the_v1_answers():
    from graspaff.runtime import default_table_path
    t = load_table(default_table_path())
    params = t.provenance.get("params") or {}
    want = json.loads(GOLDEN.read_text())
    got = answer_digests(t)
    # what the table's own settings leave as v1 built it (a catalog table changes them all;
    # tests/runtime/table/test_runtime.py checks the shipped table against exact inference either way)
    kinds = [] if params.get("unknown", "independent") != "independent" else \
        ["stability", "pda", "best"] + (list(_PEA_KINDS) if params.get("pea_prior", "design")
                                        == "design" else [])
    for name in want:
        for kind in kinds:
            assert got[name][kind] == want[name][kind], (name, kind)


# --- relevance, against brute force ---------------------------------------------------------

EFFECT_SCHEMA = schema_toml("chain", [
    ("f1", "object", ["a", "b", "c"]), ("f2", "object", ["x", "y"]),
    ("f3", "object", ["p", "q", "r"]), ("f4", "object", ["u", "v"]),
    ("act", "action", ["push", "pull", "lift"]), ("tool", "action", ["hand", "hook"]),
    ("moved", "effect", ["yes", "no"]), ("noise", "effect", ["lo", "hi"]),
    ("goal", "effect", ["ok", "meh", "bad"])], goal="goal", state="ok",
    weights={"ok": 2, "meh": 0, "bad": -1})


def _net(schema, parents_by_name, seed=0):
    names = schema.names
    parents = [tuple(names.index(p) for p in parents_by_name.get(n, ())) for n in names]
    data = random_dataset(schema, 400, seed=seed)
    return fit_network(data, parents, name="hand", method="hand", ess=1.0)


CASES = {
    # goal <- act, moved <- f1, f2 : the object reaches the goal only through an effect
    "through-effect": ({"moved": ("f1", "f2"), "goal": ("act", "moved"), "noise": ("f3", "act")},
                       {"f1", "f2", "act"}),
    # f1 <- f2 (not layered): f2 matters once f1 is unknown; f3 only feeds a barren effect
    "through-unknown": ({"f1": ("f2",), "goal": ("f1", "tool"), "noise": ("f3",)},
                        {"f1", "f2", "tool"}),
    # two parents of moved married in the moral graph: f4 co-parents with act
    "co-parents": ({"moved": ("f4", "act"), "goal": ("moved", "f1")}, {"f4", "act", "f1"}),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_relevant_axes_are_exactly_those_the_dense_answer_varies_along(case):
    schema = parse_schema(EFFECT_SCHEMA)
    structure, expected = CASES[case]
    net = _net(schema, structure)
    got = {schema.names[v] for v in stability_vars(schema, net.parents)}
    assert got == expected
    dense = stability_table(net)               # the compact answer broadcast
    # brute force from the full joint: P(goal | every evidence pattern), unknown = summed
    j = joint(net)
    g = schema.goal_index
    axes = list(schema.object_vars) + list(schema.action_vars)
    others = [v for v in range(schema.n) if v not in axes and v != g]
    q = j.sum(axis=tuple(others))
    kept = [v for v in range(schema.n) if v not in others]
    q = np.transpose(q, [kept.index(v) for v in axes] + [kept.index(g)])
    for k in range(len(axes)):
        q = np.concatenate([q, q.sum(axis=k, keepdims=True)], axis=k)
    brute = q / q.sum(axis=-1, keepdims=True)
    np.testing.assert_allclose(dense, brute, atol=1e-12)
    for k, v in enumerate(axes):
        varies = not np.allclose(np.take(brute, [0], axis=k), brute, atol=1e-9)
        assert varies == (schema.names[v] in expected), schema.names[v]


def test_pea_object_axes_include_what_the_actions_depend_on():
    schema = parse_schema(EFFECT_SCHEMA)
    # act <- f3 (not layered): the design prior P(a | o) depends on f3 though the goal does not
    net = _net(schema, {"act": ("f3",), "goal": ("act", "f1")})
    assert {schema.names[v] for v in pea_object_vars(schema, net.parents)} == {"f1", "f3"}


# --- wider schemas: exact answers and proportional memory ----------------------------------

def _build(tmp_path, n_features, networks, *extra):
    text, csv = scaled_grasp(n_features)
    (tmp_path / "s.toml").write_text(text)
    (tmp_path / "t.csv").write_text(csv)
    out = tmp_path / f"g{n_features}.msgpack"
    code = main(["build", "--schema", str(tmp_path / "s.toml"), "--data", str(tmp_path / "t.csv"),
                 "--out", str(out), "--networks", networks, "--default", networks.split(",")[0],
                 "-q", *extra])
    assert code == 0
    return out, load_schema(tmp_path / "s.toml"), tmp_path / "t.csv"


@pytest.mark.parametrize("n_features", [8, 10])
def test_wide_tables_equal_pgmpy_variable_elimination(tmp_path, capsys, n_features):
    """≥ 2 000 sampled points (unknowns included) against pgmpy VE on the same networks."""
    pytest.importorskip("pgmpy")
    from graspaff.compiler.pgmpy_adapter import variable_elimination_queries
    from graspaff.trials import read_trials_csv
    out, schema, csv = _build(tmp_path, n_features, "en,k2,dp", "--no-protocol")
    capsys.readouterr()
    t = load_table(out)
    data = Dataset.from_trials(read_trials_csv(csv, schema), schema)
    models = B.learn_models(data, ("en", "k2", "dp"))
    rng = np.random.default_rng(n_features)
    axes = list(schema.object_vars) + list(schema.action_vars)
    n_obj = len(schema.object_vars)
    checked = 0
    for name, n_points in (("en", 1200), ("dp", 500), ("k2", 300)):
        net = models[name][0]
        specs, queries = [], []
        for _ in range(n_points):
            codes = [int(rng.integers(0, schema.cards[v] + 1)) for v in axes]
            codes = [None if c == schema.cards[v] else c for c, v in zip(codes, axes)]
            specs.append(codes)
            queries.append({v: c for v, c in zip(axes, codes) if c is not None})
        ref = variable_elimination_queries(net, queries)
        for codes, want in zip(specs, ref):
            got = t.stability(codes[:n_obj], codes[n_obj:], network=name).probs
            assert np.abs(np.array(got) - want).max() <= 1 / 65535 + 1e-9
            checked += 1
    assert checked >= 2000


def test_sixteen_features_load_in_proportion_to_the_file(tmp_path, capsys):
    out, schema, _ = _build(tmp_path, 16, "k2,en", "--no-protocol")
    capsys.readouterr()
    size = out.stat().st_size
    from graspaff.runtime import default_table_path

    def peak_of(path):
        tracemalloc.start()
        table = load_table(path)
        _, top = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        return table, top
    _, bundled_peak = peak_of(default_table_path())
    t, peak = peak_of(out)
    # the rows as Python tuples cost ~200 B per stored row: memory follows the file, and a
    # 4·10⁹-point table costs within 5 MiB of the bundled 960-point one
    assert peak - bundled_peak < 5 << 20, (peak, bundled_peak)
    assert t.n_object_points == 4 ** 11 * 5 * 3 * 4 ** 3      # 4.0e9 extended object points
    assert t.stored_rows < 20_000
    assert peak < 64 * size, f"loading a {size} B table allocated {peak} B"
    # answers at the far corners of the space, and by catalog name
    last = t.n_object_points - 1
    assert sum(t.stability_raw(last, t.n_action_points - 1, 0)) == t.scale
    assert t.stability("dvd", 0, "en").raw == t.stability_raw(t.object_index("dvd"), t.action_index(0), 1)
    from graspaff.runtime.protocol.identity import protocol_problem
    assert t.in_process_only and "no-protocol" in protocol_problem(t)


# --- refusals: one line, exit 2, nothing written ------------------------------------------

def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


def test_a_schema_past_the_wire_limits_is_refused_without_no_protocol(tmp_path, capsys):
    text, csv = scaled_grasp(16)
    (tmp_path / "s.toml").write_text(text)
    (tmp_path / "t.csv").write_text(csv)
    out = tmp_path / "x.msgpack"
    code = main(["build", "--schema", str(tmp_path / "s.toml"), "--data", str(tmp_path / "t.csv"),
                 "--out", str(out), "--networks", "k2", "--default", "k2"])
    line = _one_line(capsys)
    assert code == 2 and "18 object+action variables" in line and "--no-protocol" in line
    assert not out.exists()


def _wide_schema(n_features: int, engineered_all: bool) -> str:
    variables = [(f"f{k}", "object", ["a", "b", "c"]) for k in range(n_features)]
    variables += [("act", "action", ["x", "y"]), ("out", "effect", ["ok", "bad"])]
    text = schema_toml("wide", variables, goal="out", state="ok", weights={"ok": 1, "bad": -1})
    if engineered_all:
        text += ("\n[structure.engineered]\nout = [" + ", ".join(f'"f{k}"' for k in range(n_features))
                 + ', "act"]\n')
    return text


def test_an_answer_too_large_for_memory_is_refused_before_heavy_work(tmp_path, capsys):
    """EN over 24 three-state features: 4^24 · 3 · 2 cells; refused naming network and axes."""
    (tmp_path / "w.toml").write_text(_wide_schema(24, True))
    rows = ["f" + ",f".join(str(k) for k in range(24)) + ",act,out"]
    rng = np.random.default_rng(0)
    for _ in range(50):
        rows.append(",".join(str(x) for x in rng.integers(1, 4, 24)) + f",{rng.integers(1, 3)},{rng.integers(1, 3)}")
    (tmp_path / "w.csv").write_text("\n".join(rows) + "\n")
    out = tmp_path / "w.msgpack"
    code = main(["build", "--schema", str(tmp_path / "w.toml"), "--data", str(tmp_path / "w.csv"),
                 "--out", str(out), "--networks", "en", "--default", "en", "--no-protocol", "-q"])
    line = _one_line(capsys)
    assert code == 2 and "network en, stage parameters: the CPT of out over 25 parents" in line
    assert "GiB;" in line and "refused before learning" in line
    assert not out.exists()


def test_exact_dp_past_its_budget_is_refused_before_learning(tmp_path, capsys):
    (tmp_path / "w.toml").write_text(_wide_schema(26, False))
    (tmp_path / "w.csv").write_text("f" + ",f".join(str(k) for k in range(26)) + ",act,out\n"
                                    + ",".join(["1"] * 28) + "\n")
    code = main(["build", "--schema", str(tmp_path / "w.toml"), "--data", str(tmp_path / "w.csv"),
                 "--out", str(tmp_path / "w.msgpack"), "--networks", "dp,k2", "--default", "dp",
                 "--no-protocol", "-q"])
    line = _one_line(capsys)
    assert code == 2 and "network dp, stage exact DP: 28 variables (exact DP holds at most 24)" in line
    assert "--networks k2 --default k2" in line


def test_compact_answers_never_touch_the_whole_space():
    """A 30-feature network whose goal has two parents: the compact answer is tiny although
    the extended space has 4^30 points (a dense joint would be 3^30 · 6 cells)."""
    schema = parse_schema(_wide_schema(30, False))
    data = random_dataset(schema, 60, seed=1)
    parents = [()] * schema.n
    parents = list(parents)
    parents[schema.goal_index] = (schema.index("f3"), schema.index("act"))
    net = fit_network(data, parents, name="two", method="hand")
    comp = stability_compact(net)
    assert comp.values.shape == (4, 3, 2)
    with pytest.raises(ModelTooLargeError):
        joint(net)
    assert list(itertools.islice(comp.axes, 2)) == [3, 30]


def test_serve_client_and_dbc_refuse_a_schema_past_the_wire_limits(tmp_path, capsys):
    """One line and exit 2 from serve (on an in-process table), client and the DBC renderer."""
    import subprocess
    import sys
    out, _, _ = _build(tmp_path, 16, "k2", "--no-protocol")
    capsys.readouterr()
    code = main(["serve", "--table", str(out), "--tcp", "127.0.0.1:0", "--duration", "1"])
    line = _one_line(capsys)
    assert code == 2 and "in-process use only" in line
    code = main(["client", "--schema", str(tmp_path / "s.toml"), "--tcp", "127.0.0.1:9", "info"])
    line = _one_line(capsys)
    assert code == 2 and "18 object+action variables" in line and "--no-protocol" in line
    p = subprocess.run([sys.executable, "-m", "graspaff.runtime.protocol.dbc", "--schema",
                        str(tmp_path / "s.toml"), "-o", str(tmp_path / "x.dbc")],
                       capture_output=True, text=True)
    err = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(err) == 1 and "18 object+action variables" in err[0]
    assert not (tmp_path / "x.dbc").exists()


def test_u8_goal_rows_sum_exactly_to_255_on_the_wire():
    """A 4-state goal travels as u8: largest remainder keeps each row a distribution."""
    from graspaff.runtime.protocol.fastpath import rescale
    rng = np.random.default_rng(3)
    for _ in range(2000):
        p = rng.dirichlet(np.ones(4) * 0.3)
        from graspaff.compiler.emit.tables import quantize
        raw = tuple(int(x) for x in quantize(p))
        u8 = rescale(raw, 65535, 255)
        assert sum(u8) == 255
        assert all(abs(c - v * 255 / 65535) < 1 for c, v in zip(u8, raw))
    assert rescale((65535,), 65535, 255) == (255,)      # a single probability: rounded

"""``graspaff build``: reproducible, atomic, verified, with a summary of what changed."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import listing
from graspaff.cli import main
from graspaff.compiler import tabulate as B
from graspaff.compiler.dataset import load_dataset
from graspaff.compiler.emit.tables import NetworkArrays
from graspaff.runtime import default_table_path, load_table
from helpers import schema_toml


def run(capsys, *argv) -> tuple[int, str, str]:
    try:
        code = main(["build", *argv])
    except SystemExit as exc:          # an option's own type refused it (graspaff.argtypes)
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def cli_default_table(tmp_path_factory) -> bytes:
    """The bytes of a plain ``graspaff build`` of the bundled trials (built once per module:
    the determinism and the shipped-table tests compare against it)."""
    out = tmp_path_factory.mktemp("default") / "t.msgpack"
    with pytest.MonkeyPatch.context() as mp:    # the build time must come from the trials
        mp.delenv("SOURCE_DATE_EPOCH", raising=False)
        assert main(["build", "--out", str(out), "-q"]) == 0
    return out.read_bytes()


def test_two_builds_are_byte_identical(tmp_path, capsys, monkeypatch, cli_default_table):
    monkeypatch.delenv("SOURCE_DATE_EPOCH", raising=False)
    b = tmp_path / "b.msgpack"
    code, out, err = run(capsys, "--out", str(b))
    assert code == 0 and b.read_bytes() == cli_default_table
    assert err == ""  # progress is shown on a terminal only (tests/core/cli/test_console.py)
    assert "new table: sha256" in out and "bytes per network" in out


def test_the_shipped_table_is_the_build_of_the_bundled_trials(cli_default_table):
    shipped = default_table_path().read_bytes()
    assert shipped == cli_default_table, (
        "tables/grasp.msgpack is stale: rebuild it with 'graspaff build --table tables/grasp.msgpack' in the repository root")
    t = load_table(default_table_path())
    assert t.provenance["n_trials"] == 758 and t.networks[t.default_network] == "dp"


def test_every_network_fits_the_size_target(schema, bundled_csv):
    result, _ = B.rebuild("unused", data=bundled_csv, write=False)
    sizes = result.sizes()
    assert set(sizes) == {"dp", "dpmcmc", "k2", "en", "bma"}
    assert max(sizes.values()) <= 64 * 1024, sizes


def test_summary_of_changes(tmp_path, capsys, bundled_csv):
    out = tmp_path / "t.msgpack"
    code, text, _ = run(capsys, "--out", str(out), "--networks", "dp,k2", "-q")
    assert code == 0 and "no previous table" in text
    code, text, _ = run(capsys, "--out", str(out), "--networks", "dp,k2", "-q")
    assert "identical to the previous table" in text
    code, text, _ = run(capsys, "--out", str(out), "--networks", "dp,k2,en", "--ess", "300", "-q")
    assert "build parameters changed" in text and "networks added: en" in text
    assert "  dp: best action changed at" in text and "max |dP(outcome)|" in text
    assert len(text.splitlines()) <= 24  # one screen
    # Fewer trials.
    lines = bundled_csv.read_text().splitlines()
    small = tmp_path / "small.csv"
    small.write_text("\n".join(lines[:301]) + "\n")
    code, text, _ = run(capsys, "--data", str(small), "--out", str(out), "--networks", "dp", "-q")
    assert "trials changed: 758 -> 300" in text and "removed: k2, en" in text
    # An unreadable previous table is reported and replaced.
    out.write_bytes(b"garbage")
    code, text, _ = run(capsys, "--out", str(out), "--networks", "dp", "-q")
    assert code == 0 and "previous table unreadable" in text
    assert load_table(out).networks == ("dp",)


def test_a_failed_build_leaves_the_old_table_alone(tmp_path, capsys, monkeypatch):
    out = tmp_path / "t.msgpack"
    assert run(capsys, "--out", str(out), "--networks", "k2", "--default", "k2", "-q")[0] == 0
    before, files = out.read_bytes(), listing(tmp_path)

    def broken(table, arrays):
        raise B.BuildError("verification failed on purpose")

    monkeypatch.setattr(B.encode, "verify_table", broken)
    code, _, err = run(capsys, "--out", str(out), "--networks", "dp", "-q")
    assert code == 2 and "verification failed on purpose" in err
    assert out.read_bytes() == before and listing(tmp_path) == files
    monkeypatch.undo()
    bad = tmp_path / "bad.csv"
    bad.write_text("shape,height\n1,2\n")
    code, _, err = run(capsys, "--data", str(bad), "--out", str(out), "-q")
    assert code == 2 and "missing column" in err and "Traceback" not in err
    assert out.read_bytes() == before and listing(tmp_path) == sorted(files + ["bad.csv"])


def test_verify_table_catches_a_wrong_entry(schema, bundled_csv):
    result, _ = B.rebuild("unused", B.BuildSettings(networks=("k2",)), data=bundled_csv, write=False)
    arr = result.arrays[0]
    stab = arr.dense("stability", schema).copy()
    stab[0, 0, 0, 0, 0, 0, 0] += [3e-4, -3e-4, 0]
    with pytest.raises(B.TableVerifyError, match="stability entry"):
        B.verify_table(result.table, [NetworkArrays(arr.name, arr.method, stab, arr.dense("support", schema),
                                                    arr.dense("pda", schema), arr.dense("pea", schema))])
    sup = arr.dense("support", schema).copy()
    sup[1, 1, 1, 1, 1, 1, 1] += 1
    with pytest.raises(B.TableVerifyError, match="support"):
        B.verify_table(result.table, [NetworkArrays(arr.name, arr.method, arr.dense("stability", schema), sup,
                                                    arr.dense("pda", schema), arr.dense("pea", schema))])
    assert B.verify_table(result.table, [arr])["k2"] <= result.table.resolution


def test_build_from_a_store_equals_build_from_its_csv(tmp_path, capsys, schema, bundled_csv):
    from graspaff.store import TrialStore
    store = tmp_path / "trials.sqlite"
    with TrialStore(store, schema) as st:
        st.import_csv(bundled_csv, keep_ids=True)
    a, b = tmp_path / "a.msgpack", tmp_path / "b.msgpack"
    assert run(capsys, "--store", str(store), "--out", str(a), "--networks", "dp,en", "-q",
               "--built-at", "0")[0] == 0
    assert run(capsys, "--out", str(b), "--networks", "dp,en", "-q")[0] == 0
    assert a.read_bytes() == b.read_bytes()
    # Without --built-at the store's newest recorded_at is the build time.
    assert run(capsys, "--store", str(store), "--out", str(a), "--networks", "dp", "-q")[0] == 0
    assert load_table(a).built_at > 1_600_000_000


def test_built_at_comes_from_the_inputs(monkeypatch):
    monkeypatch.delenv("SOURCE_DATE_EPOCH", raising=False)
    assert B.built_at_from([]) == 0
    assert B.built_at_from(["", "2026-01-02T03:04:05+00:00", "2025-01-01T00:00:00Z"]) == 1767323045
    assert B.built_at_from(["2026-01-02T03:04:05"], override=7) == 7
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "42")
    assert B.built_at_from(["2026-01-02T03:04:05"]) == 42
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "soon")
    with pytest.raises(B.BuildError, match="SOURCE_DATE_EPOCH"):
        B.built_at_from([])


@pytest.mark.parametrize("argv, message", [
    (["--networks", "dp,xx"], "unknown network 'xx'"),
    (["--networks", "k2", "--default", "dp"], "default network 'dp'"),
    (["--networks", "dp,dp"], "listed twice"),
    (["--networks", ","], "no network given"),
    (["--ess", "-1"], "--ess: -1 is out of range; allowed > 0"),
])
def test_bad_arguments_are_one_line_errors(tmp_path, capsys, argv, message):
    out = tmp_path / "t.msgpack"
    code, _, err = run(capsys, "--out", str(out), "-q", *argv)
    assert code == 2 and message in err and not out.exists()


def test_tables_keep_readable_permissions(tmp_path, capsys):
    out = tmp_path / "t.msgpack"
    assert run(capsys, "--out", str(out), "--networks", "k2", "--default", "k2", "-q")[0] == 0
    assert out.stat().st_mode & 0o044  # group/other may read (mkstemp alone gives 0600)
    out.chmod(0o640)
    assert run(capsys, "--out", str(out), "--networks", "k2", "--default", "k2", "-q")[0] == 0
    assert out.stat().st_mode & 0o777 == 0o640


def test_an_unwritable_target_is_a_one_line_error(tmp_path, capsys):
    target = tmp_path / "adir"
    target.mkdir()
    code, _, err = run(capsys, "--out", str(target), "--networks", "k2", "--default", "k2", "-q")
    assert code == 2 and "cannot write the table" in err and target.is_dir()
    assert listing(tmp_path) == ["adir"]


def test_dry_run_writes_nothing(tmp_path, capsys):
    out = tmp_path / "t.msgpack"
    code, text, _ = run(capsys, "--out", str(out), "--networks", "k2", "--default", "k2",
                        "--dry-run", "-q")
    assert code == 0 and "dry run" in text and not out.exists()


def test_learned_models_are_the_thesis_topologies(schema, bundled_csv):
    data = load_dataset(bundled_csv, schema)
    models = B.learn_models(data, ("dp", "en"))
    g = schema.goal_index
    names = lambda pa: {schema.names[p] for p in pa}  # noqa: E731
    assert names(models["dp"][1]["parents"][g]) == {"height", "rigidity", "texture", "grasp"}
    assert names(models["en"][1]["parents"][g]) == {"shape", "height", "rigidity", "texture",
                                                     "grasp", "probe"}
    probs = dict(zip(schema.names, models["dp"][1]["goal_edge_probs"]))   # P(edge into the goal)
    assert all(probs[n] > 0.9 for n in ("height", "rigidity", "texture", "grasp")), probs
    assert all(probs[n] < 0.1 for n in ("shape", "probe")), probs


OTHER_SCHEMA = schema_toml(
    "push",
    [("mass", "object", ["light", "medium", "heavy"]), ("base", "object", ["flat", "round"]),
     ("push", "action", ["low", "mid", "high"]), ("moved", "effect", ["yes", "no"]),
     ("noise", "effect", ["quiet", "loud"])],
    goal="moved", state="yes", weights={"yes": 2, "no": -1},
    objects={"box": ["heavy", "flat"], "ball": ["light", "round"]})


def test_another_schema_builds_and_answers_exactly(tmp_path, capsys):
    """A schema with other features, a three-state action and two effects works the same."""
    schema_path = tmp_path / "push.toml"
    schema_path.write_text(OTHER_SCHEMA)
    rng = np.random.default_rng(5)
    rows = ["mass,base,push,moved,noise"]
    for _ in range(300):
        m, b, p = rng.integers(0, 3), rng.integers(0, 2), rng.integers(0, 3)
        moved = 1 if rng.random() < 0.2 + 0.25 * p - 0.2 * m else 2
        rows.append(f"{m + 1},{b + 1},{p + 1},{moved},{rng.integers(1, 3)}")
    csv = tmp_path / "push.csv"
    csv.write_text("\n".join(rows) + "\n")
    out = tmp_path / "push.msgpack"
    code, text, err = run(capsys, "--schema", str(schema_path), "--data", str(csv), "--out",
                          str(out), "--networks", "dp,k2,en", "-q")
    assert code == 0, err
    t = load_table(out)
    assert (t.n_object_points, t.n_action_points, t.n_actions) == (12, 4, 3)
    assert t.schema.goal == "moved" and t.schema.weights == (2.0, -1.0)
    from graspaff.schema import load_schema
    result, _ = B.rebuild(out, B.BuildSettings(networks=("dp", "k2", "en")), data=csv,
                          schema=load_schema(schema_path), write=False)
    for arr in result.arrays:
        k = t.network_index(arr.name)
        stab = arr.dense("stability", t.schema.to_schema()).reshape(12, 4, 2)
        for o in range(12):
            for a in range(4):
                assert np.abs(np.array(t.stability_raw(o, a, k)) / t.scale - stab[o, a]).max() <= 1 / 65535 + 1e-9
            assert np.abs(np.array(t.pda_raw(o, k)) / t.scale - arr.dense("pda", t.schema.to_schema()).reshape(12, 3)[o]).max() <= 1 / 65535 + 1e-9
    assert t.stability("box", [2], "en").probs == t.stability(["heavy", "flat"], {"push": "high"}, "en").probs

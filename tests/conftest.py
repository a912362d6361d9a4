"""Shared fixtures: the bundled schema and trials, and small helpers for tests.

The tests are grouped by what they exercise (``core/``, ``learn/``, ``infer/``, ``compile/``,
``runtime/``, ``serve/``, ``tui/``, ``conformance/``; the larger groups by seam in subfolders,
``core/cli/``, ``compile/table/``, ``tui/pilot/``, ...); the modules they share (``helpers``,
``proto_support``, ``pg_cluster``, ...) live in ``support/``, the stations' drivers and the
YARP peer in ``support/stations/`` and ``support/yarp/``. This file puts ``support/``, its
subfolders and every group on ``sys.path``, so that a test imports a shared module — or another group's
test module, e.g. ``from test_schema import OTHER`` — by name whichever tests are selected
(pytest alone adds a group's folder only once it collects that group). Test module names
are unique across the groups.
"""

from __future__ import annotations

import sys
from importlib import resources
from pathlib import Path

_HERE = Path(__file__).resolve().parent
for _group in ("core", "learn", "infer", "compile", "runtime", "serve", "tui", "support"):
    # a group of more than a dozen files is split by seam into subfolders (core/cli, ...):
    # those are on the path too
    for _dir in [_HERE / _group, *sorted((_HERE / _group).glob("*/"))]:
        if _dir.is_dir() and any(_dir.glob("*.py")):
            sys.path.insert(0, str(_dir))

import pytest

from graspaff.schema import Schema, default_schema
from graspaff.store import TrialStore


@pytest.fixture(autouse=True)
def _private_table_location(monkeypatch, tmp_path_factory):
    """Every test gets its own per-user data directory and no GRASPAFF_TABLE: a test's
    ``graspaff build`` never writes into the real user's data, and a table built there
    never changes what another test's ``query`` answers from (subprocesses inherit it)."""
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path_factory.mktemp("xdg-data")))
    monkeypatch.delenv("GRASPAFF_TABLE", raising=False)


@pytest.fixture(scope="session")
def schema() -> Schema:
    """The bundled thesis grasp schema."""
    return default_schema()


@pytest.fixture(scope="session")
def pg_cluster():
    """One throwaway PostgreSQL server for the whole session (tests/support/pg_cluster.py); skips
    with the reason only where the server binaries are missing."""
    import pg_cluster as pgc
    why = pgc.missing()
    if why:
        pytest.skip(why)
    cluster = pgc.Cluster()
    try:
        yield cluster
    finally:
        cluster.close()


@pytest.fixture(params=["sqlite", "postgresql"])
def store_where(request, tmp_path):
    """Where a fresh store lives, once per backend: a SQLite path, then a new PostgreSQL
    database's URL on the session's cluster."""
    if request.param == "sqlite":
        return tmp_path / "t.sqlite"
    return request.getfixturevalue("pg_cluster").new_db()


@pytest.fixture()
def store(schema, tmp_path):
    """An empty trial store on the grasp schema, closed after the test."""
    with TrialStore(tmp_path / "t.sqlite", schema) as s:
        yield s


@pytest.fixture(scope="session")
def bundled_csv() -> Path:
    """The bundled simulated trials (758 rows)."""
    return Path(str(resources.files("graspaff") / "data" / "trials.csv"))


def listing(folder: Path) -> list[str]:
    """Every file under ``folder`` (to check that a failed write left nothing behind)."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


@pytest.fixture(scope="session")
def bundled_dataset(schema, bundled_csv):
    """The bundled trials as a compiler Dataset."""
    from graspaff.compiler.dataset import load_dataset
    return load_dataset(bundled_csv, schema)


@pytest.fixture(scope="session")
def default_build(bundled_dataset):
    """``(BuildResult, models)``: the default five-network table of the bundled trials."""
    from graspaff.compiler.tabulate import build_table, learn_models, network_arrays
    data = bundled_dataset
    models = learn_models(data, ("dp", "dpmcmc", "k2", "en", "bma"), seed=0)
    arrays = [network_arrays(n, m, data, structure=st, settings=se)
              for n, (m, st, se) in models.items()]
    return build_table(data, arrays, default="dp", seed=0, params={}, built_at=1234567890), models


def pytest_collection_modifyitems(config, items):
    """``slow`` tests are not in the default run (pyproject's marker says so): without a
    ``-m`` expression they are skipped; ``-m slow`` runs them."""
    if config.getoption("markexpr", ""):
        return
    skip = pytest.mark.skip(reason="slow: select with -m slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)

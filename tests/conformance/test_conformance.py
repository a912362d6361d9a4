"""The conformance suite: generated schemas and data sets through the whole product.

For each seed (:mod:`conformance.generate`): ``graspaff build`` completes or refuses in one
line with exit 2; every network's answers equal pgmpy's variable elimination within one
fixed-point unit on seeded queries with unknowns; every stored interval holds its own point
answer; and on a share of the seeds the C export equals the runtime on every point and on
seeded frames, the schema's DBC decodes the bridge's answers as the codec does, and a socket
server answers a TCP client as the runtime. The fast slice runs in the default suite (small
schemas); the long sweep (``-m slow``, 500 seeds at the generator's full limits) is the one
the issue's "≥ 500 schemas" refers to.
"""

from __future__ import annotations

import pytest

import export_c_support as S
from conformance.checks import (build_case, check_c, check_dbc, check_intervals, check_pgmpy,
                                check_serve, one_line_refusal)

# Small enough that a build takes about a second: the fast slice is about code paths.
FAST_LIMITS = {"objects": (1, 3), "states": (2, 4), "max_object_points": 36, "max_actions": 12}
# DP+MCMC and BMA with short chains: the code paths (rounds, the bound, the ensemble) at a
# tenth of the default sampling (the default bound made this one build ~60 s of the suite).
FAST_EXTRA = ("--interval-bootstrap", "2", "--samples", "500", "--max-samples", "2000")
# The fast seeds build the single-DAG networks only (no DP+MCMC, no bootstrap); the first
# builds the defaults and runs the C, DBC and socket checks too (so does the action-first
# test below).
LEAN_EXTRA = ("--networks", "dp,k2,en", "--interval-bootstrap", "0")
FAST_SEEDS = range(1000, 1014)
HOST = S.compiler()


def _run(tmp_path, seed, *, full: bool, n_trials: int, extra=(), **limits):
    case = build_case(tmp_path / f"s{seed}", seed, n_trials, extra=extra, **limits)
    if case.refused:
        one_line_refusal(case)
        return "refused"
    assert check_pgmpy(case, n_queries=6) > 0
    check_intervals(case)
    if full:
        check_dbc(case, n_frames=120)
        check_serve(case, n_queries=8)
        if HOST is not None:
            check_c(case, tmp_path / f"s{seed}" / "c", n_frames=400, max_points=3000)
    return "built"


@pytest.mark.parametrize("seed", FAST_SEEDS)
def test_fast_slice(tmp_path, seed):
    full = seed == FAST_SEEDS[0]
    _run(tmp_path, seed, full=full, n_trials=120, extra=FAST_EXTRA if full else LEAN_EXTRA,
         **FAST_LIMITS)


@pytest.mark.parametrize("order", ["action_first"])
def test_action_declared_first_builds_serves_and_exports(tmp_path, order):
    """The schema class of issue 19: an action declared before every object."""
    if HOST is None:
        pytest.skip("no host C compiler (gcc): the C export is not compared")
    for seed in (7,):
        assert _run(tmp_path, seed, full=True, n_trials=150, extra=FAST_EXTRA, order=order,
                    **{k: v for k, v in FAST_LIMITS.items()}) == "built"


@pytest.mark.slow
@pytest.mark.timeout(3 * 3600)     # 25 builds at full limits: 5-30 min per block on 2 cores
@pytest.mark.parametrize("block", range(20))
def test_long_sweep(tmp_path, block):
    """500 seeds at the generator's default limits, 25 per test; C on every 10th seed."""
    for seed in range(block * 25, block * 25 + 25):
        _run(tmp_path, seed, full=seed % 10 == 0, n_trials=300)

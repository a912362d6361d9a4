"""What each stage of a build costs, from its inputs alone: seconds and peak bytes.

Every function here is arithmetic on sizes (no learning, no arrays), so the whole plan of a
build takes milliseconds. The constants are per-unit costs measured on the project's
2-core reference machine, idle (``tests/bench/bench_scaling.py`` prints estimate against
measurement for every stage it can time; keep them within 2× there). A stage's memory is
the *extra* peak it allocates above the interpreter with the compiler imported
(:data:`BASE_BYTES`).

The interval stage's model, :func:`interval_cost`, follows the chunked Monte Carlo of
:mod:`graspaff.compiler.infer.uncertainty` (the draws replayed once per chunk of entries).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["BASE_BYTES", "BASE_SECONDS", "Cost", "answers_cost", "dp_cost", "encode_cost",
           "interval_cost", "k2_cost", "mcmc_cost", "mcmc_step_seconds", "scores_cost",
           "verify_cost"]

# The interpreter with numpy, scipy and the compiler imported, and the time to get there and
# to read a few thousand trials.
BASE_BYTES = 110 << 20
BASE_SECONDS = 1.5

# BDeu scoring: per (family, row) the key arithmetic and the count; per family the fixed
# cost of a batch row and the lgamma sums.
_SCORE_S_PER_FAMILY_ROW = 0.15e-6
_SCORE_S_PER_FAMILY = 20e-6
# Peak of the counting batches: ~14 B per (family, row) until the batches are full, then a
# plateau that grows with the families (measured 8–19 variables, 3 000 rows).
_SCORE_BYTES_PER_FAMILY_ROW = 14
_SCORE_BATCH_PLATEAU = 260 << 20
_SCORE_PLATEAU_PER_FAMILY = 4096
_SCORE_BYTES_PER_FAMILY = 200         # masks, scores, and the sampler's lookup dicts
# Exact DP: per n·2^n cell of the truncated transforms and order recursions.
_DP_S_PER_CELL = 0.05e-6
_DP_BYTES_PER_CELL = 5
# One Metropolis–Hastings step: Python overhead, plus the O(n^2)–O(n^3) closure and moves.
_MCMC_S_PER_STEP = 70e-6
_MCMC_S_PER_STEP_N2 = 0.8e-6
# Variable elimination of a compact answer, per stored float64 cell (all four answers).
_ANSWER_S_PER_CELL = 0.15e-6
_ANSWER_BYTES_PER_CELL = 8 * 6
# Monte Carlo intervals: one posterior draw re-runs the elimination (and draws the CPTs);
# the draws are replayed once per chunk of entries (uncertainty.CHUNK_BYTES of draws at
# once). Measured on CPU time (process_time, the machine loaded): EN of 4-6 generated
# features, one chunk, 50-66 ns per answer cell per draw (55,125-2,381,400 cells); the
# learned networks' 400 small draws ~2.5 ms each.
_MC_S_PER_DRAW = 2.5e-3
_MC_S_PER_DRAW_CELL = 60e-9
# Exact Beta intervals: two scipy quantiles per entry (equal-tailed; 12.6 µs CPU measured
# over 200 000 entries), a, b and the quantiles' working arrays.
_BETA_S_PER_ENTRY = 13e-6
_BETA_BYTES_PER_ENTRY = 8 * 8
# Verification through the runtime: one Python lookup per stored point and kind.
_VERIFY_S_PER_POINT = 4e-6
# Encoding: quantising, msgpack, loading back; per stored cell.
_ENCODE_S_PER_CELL = 0.5e-6
_ENCODE_BYTES_PER_CELL = 40


@dataclass(frozen=True)
class Cost:
    """Seconds and peak extra bytes of one stage."""

    seconds: float
    bytes: int

    def __add__(self, other: "Cost") -> "Cost":
        return Cost(self.seconds + other.seconds, max(self.bytes, other.bytes))


def scores_cost(families: int, family_rows: int) -> Cost:
    """BDeu scores of ``families`` families over ``family_rows`` (family, row) pairs."""
    batches = min(_SCORE_BYTES_PER_FAMILY_ROW * family_rows,
                  _SCORE_BATCH_PLATEAU + _SCORE_PLATEAU_PER_FAMILY * families)
    return Cost(families * _SCORE_S_PER_FAMILY + family_rows * _SCORE_S_PER_FAMILY_ROW,
                (20 << 20) + batches + families * _SCORE_BYTES_PER_FAMILY)


def dp_cost(n: int, max_parents: int) -> Cost:
    """Exact DP and the MAP DAG over ``n`` variables (O(k·n·2^n), memory n·2^(n−1) cells)."""
    cells = n * 2 ** n
    k = max(1, min(max_parents, n - 1))
    return Cost(cells * _DP_S_PER_CELL * (1 + k) / 4, cells * _DP_BYTES_PER_CELL)


def mcmc_step_seconds(n: int) -> float:
    """Seconds per Metropolis–Hastings step over ``n`` variables."""
    return _MCMC_S_PER_STEP + _MCMC_S_PER_STEP_N2 * n * n


def mcmc_cost(n: int, chains: int, burn_in: int, samples: int, families: int) -> Cost:
    """``chains`` chains of ``burn_in + samples`` steps (the lookup dicts stay resident)."""
    steps = chains * (burn_in + samples)
    return Cost(steps * mcmc_step_seconds(n), families * _SCORE_BYTES_PER_FAMILY + (8 << 20))


def k2_cost(candidates_rows: int, max_parents: int) -> Cost:
    """Greedy K2: per node at most ``max_parents + 1`` passes over its candidates' scores."""
    return Cost(candidates_rows * (max_parents + 1) * _SCORE_S_PER_FAMILY_ROW * 2, 16 << 20)


def answers_cost(cells: int) -> Cost:
    """Stability, support, PDA and PEA over ``cells`` stored cells in all."""
    return Cost(cells * _ANSWER_S_PER_CELL, cells * _ANSWER_BYTES_PER_CELL)


def interval_cost(entries: int, mc_entries: int, draws: int, cells_per_draw: int) -> Cost:
    """Credible intervals of ``entries`` stored entries, ``mc_entries`` of them by Monte
    Carlo and the others exact (a Beta's equal-tailed interval, two
    scipy quantiles: ~13 µs and ~64 B per entry): ``draws`` re-computations of
    ``cells_per_draw`` cells, replayed once per chunk of at most 128 MiB of draws × entries
    (:data:`graspaff.compiler.infer.uncertainty.CHUNK_BYTES`), so memory is one chunk
    (and its sorted copy) plus the answers."""
    from graspaff.compiler.infer.uncertainty import CHUNK_BYTES   # the one the stage uses
    exact = max(0, entries - mc_entries)
    seconds = exact * _BETA_S_PER_ENTRY
    peak = exact * _BETA_BYTES_PER_ENTRY
    if mc_entries > 0 and draws > 0:
        chunks = max(1, math.ceil(draws * mc_entries * 8 / CHUNK_BYTES))
        seconds += chunks * draws * (_MC_S_PER_DRAW + cells_per_draw * _MC_S_PER_DRAW_CELL)
        peak = max(peak, 2 * min(draws * mc_entries * 8, CHUNK_BYTES) + cells_per_draw * 8 * 4)
    return Cost(seconds, peak)


def verify_cost(points: int) -> Cost:
    """Every stored point of every kind checked through the runtime's lookups."""
    return Cost(points * _VERIFY_S_PER_POINT, points * 16)


def encode_cost(cells: int) -> Cost:
    """Quantise, pack, load back: proportional to the stored cells."""
    return Cost(cells * _ENCODE_S_PER_CELL, cells * _ENCODE_BYTES_PER_CELL)


def families(candidates: int, max_parents: int) -> int:
    """Parent sets of at most ``max_parents`` among ``candidates``."""
    return sum(math.comb(candidates, j) for j in range(min(max_parents, candidates) + 1))

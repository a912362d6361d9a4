"""What each stage of a build costs, from its inputs alone: seconds and peak bytes.

Every function here is arithmetic on sizes (no learning, no arrays), so the whole plan of a
build takes milliseconds. The constants are per-unit costs measured on the project's
2-core reference machine, idle (``tests/bench/scale/bench_scaling.py`` prints estimate against
measurement for every stage it can time; keep them within 2× there). A stage's memory is
the *extra* peak it allocates above the interpreter with the compiler imported
(:data:`BASE_BYTES`).

The interval stage's model, :func:`interval_cost`, follows the chunked Monte Carlo of
:mod:`graspaff.compiler.infer.uncertainty` (each structure's draws kept between chunks of
entries or replayed once per chunk).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from graspaff.compiler.infer import uncertainty   # by module: what a test sets there, the cost model sees

__all__ = ["BASE_BYTES", "BASE_SECONDS", "Cost", "Member", "answers_cost", "cuts_cost", "dp_cost", "held_out_cuts_cost",
           "encode_cost", "interval_cost", "k2_cost", "mcmc_cost", "mcmc_step_seconds",
           "scores_cost", "verify_cost"]

# The interpreter with numpy, scipy and the compiler imported, and the time to get there and
# to read a few thousand trials.
BASE_BYTES = 110 << 20
BASE_SECONDS = 1.0

# BDeu scoring: per (family, row) the key arithmetic and the count; per family the fixed
# cost of a batch row and the lgamma sums.
_SCORE_S_PER_FAMILY_ROW = 0.15e-6
_SCORE_S_PER_FAMILY = 20e-6
# Peak of the counting batches: ~4 B per (family, row) until the batches are full, then a
# plateau: a batch holds at most bdeu._BATCH_CELLS keys and counts densely over at most
# bdeu._DENSE_MAX_CELLS cells, whatever the states (measured 8–19 variables, 3 000 rows,
# 3–6 states: 81–97 MiB at 8 features, 158–174 at 10, 253–256 at 12 and 16, peak RSS).
_SCORE_BYTES_PER_FAMILY_ROW = 4
_SCORE_BATCH_PLATEAU = 120 << 20
_SCORE_BYTES_PER_FAMILY = 200         # masks, scores, and the sampler's lookup dicts
# Exact DP: per n·2^n cell of the truncated transforms and order recursions.
_DP_S_PER_CELL = 0.05e-6
_DP_BYTES_PER_CELL = 5
# One Metropolis–Hastings step: Python overhead, plus the O(n^2)–O(n^3) closure and moves.
# Measured (4 chains x 5 500 steps, progress timestamps, load ~1): 136 µs at 8 variables,
# 110 at 11, 132 at 15, 142 at 19 — nearly flat; 130 µs + 0.06 µs·n² stays at or above them
# (the doubling bound is chosen on this: an estimate below the run would break --max-time).
_MCMC_S_PER_STEP = 130e-6
_MCMC_S_PER_STEP_N2 = 0.06e-6
# Variable elimination of a compact answer, per stored float64 cell (all four answers).
_ANSWER_S_PER_CELL = 0.15e-6
_ANSWER_BYTES_PER_CELL = 8 * 6
# Monte Carlo intervals: one posterior draw redraws the CPTs of the goal's ancestral set and
# recomputes the drawn structure's own answer; the draws are replayed once per chunk of
# entries (uncertainty.CHUNK_BYTES of draws at once), except those of structures whose
# answers are small enough to keep (uncertainty.KEEP_FRACTION of a chunk); then every
# (draw, entry) sample is read, sorted and cut. Measured on CPU time (process_time): per
# drawn CPT cell 82-85 ns, per answer cell 32-45 ns (EN of 5 generated features, 556 K
# cells, 8.4-31.5 s; a 12-feature bootstrap DAG with 7 goal parents, 544 K cells), per draw
# ~0.3 ms fixed, per sample 27-33 ns (12 features: 1.27 M entries x 400 draws in 13.6 s).
_MC_S_PER_DRAW = 0.3e-3
_MC_S_PER_DRAWN_CELL = 85e-9
_MC_S_PER_ANSWER_CELL = 40e-9
_MC_S_PER_SAMPLE = 30e-9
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


# The cut search of a measured feature (compiler/measure/cuts.py): per sweep, G²/2 segment
# scores of q0 · r lgamma cells each, and a Python DP of K · G argmaxes (measured: ~1e-7 s a
# cell, ~5 µs an argmax on this machine class).
_CUT_S_PER_CELL = 0.2e-6
_CUT_S_PER_STEP = 8e-6
_CUT_S_PER_ROW = 0.2e-6
# The held-out search: per (segment, atom) ~6 gathered differences and two logs (measured
# below in tests/measured/learn/test_held_out_cuts.py's stage test and `bench_measured.py`),
# per row the sorts and uniques.
_HELD_OUT_S_PER_ATOM = 0.04e-6
_HELD_OUT_S_PER_ROW = 2e-6


def held_out_cuts_cost(n_rows: int, candidates: int, max_states: int, passes: int) -> Cost:
    """One measured feature's cut search by held-out loss (compiler/measure/held_out.py):
    per pass G²/2 segments × at most ``n_rows`` (fold, cell, goal state) atoms, each a few
    gathers and two logs, and a Python DP of K · G argmins; memory: four cumulated count
    arrays of G × atoms and one segment's gathers."""
    g = candidates + 2
    one = (g * g / 2 * n_rows * _HELD_OUT_S_PER_ATOM + max_states * g * _CUT_S_PER_STEP
           + n_rows * _HELD_OUT_S_PER_ROW)
    return Cost(passes * one, int(6 * g * n_rows * 8 + g * g * 8 + n_rows * 64))


def cuts_cost(n_rows: int, candidates: int, configs: int, goal_states: int, max_states: int,
              sweeps: int, folds: int = 0) -> Cost:
    """One measured feature's cut search: ``candidates`` boundaries, the goal's ``configs``
    other-parent configurations, ``goal_states``, ``sweeps`` passes; ``folds`` held-out
    folds choosing the number of bins (one more DP each, and a held-out loss per bin count:
    compiler/measure/select.py)."""
    g = candidates + 2
    cells = g * g / 2 * configs * goal_states
    one = cells * _CUT_S_PER_CELL + max_states * g * _CUT_S_PER_STEP + n_rows * _CUT_S_PER_ROW
    seconds = sweeps * (one * (1 + folds) + folds * max_states * n_rows * _CUT_S_PER_ROW)
    return Cost(seconds, int(g * g * 8 + 3 * g * configs * goal_states * 8 + n_rows * 48))


def scores_cost(families: int, family_rows: int) -> Cost:
    """BDeu scores of ``families`` families over ``family_rows`` (family, row) pairs."""
    batches = min(_SCORE_BYTES_PER_FAMILY_ROW * family_rows, _SCORE_BATCH_PLATEAU)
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


@dataclass(frozen=True)
class Member:
    """One structure an interval's draws pick: its share of the draws, the entries of its own
    answer (over its own axes), the goal's states, and the CPT cells each draw redraws."""

    weight: float
    entries: int
    states: int
    drawn: int


def interval_cost(entries: int, mc_entries: int, draws: int, members) -> Cost:
    """Credible intervals of ``entries`` stored entries, ``mc_entries`` of them by Monte
    Carlo and the others exact (a Beta's equal-tailed interval, two scipy quantiles: ~13 µs
    and ~64 B per entry). ``members``: the :class:`Member` structures the draws pick (one:
    the network's own). The draws are held for at most
    :data:`graspaff.compiler.infer.uncertainty.CHUNK_BYTES` of entries at once; with several
    chunks, a member's draws are kept between chunks when they fit (the smallest answers
    first, as :func:`graspaff.compiler.infer.uncertainty.interval_compact` decides) and
    replayed per chunk otherwise. Memory: one chunk (sorted in place; its windows' widths
    a tenth more), the kept draws, and the working arrays of the largest answer."""
    exact = max(0, entries - mc_entries)
    seconds = exact * _BETA_S_PER_ENTRY
    peak = exact * _BETA_BYTES_PER_ENTRY
    if mc_entries > 0 and draws > 0 and members:
        chunks = max(1, math.ceil(draws * mc_entries * 8 / uncertainty.CHUNK_BYTES))
        counts = [math.ceil(draws * m.weight) for m in members]   # each member's expected draws
        sizes = [m.entries for m in members]
        room = int(uncertainty.CHUNK_BYTES * uncertainty.KEEP_FRACTION)
        keep = (uncertainty.kept_members(counts, sizes, room) if chunks > 1
                else [False] * len(members))
        kept_bytes = sum(c * e * 8 for c, e, k in zip(counts, sizes, keep) if k)
        for m, kept in zip(members, keep):
            per_draw = (_MC_S_PER_DRAW + m.drawn * _MC_S_PER_DRAWN_CELL
                        + m.entries * m.states * _MC_S_PER_ANSWER_CELL)
            seconds += draws * m.weight * (1 if kept else chunks) * per_draw
        seconds += draws * mc_entries * _MC_S_PER_SAMPLE
        largest = max(m.entries * m.states + m.drawn for m in members)
        peak = max(peak, min(draws * mc_entries * 8, uncertainty.CHUNK_BYTES) * 11 // 10 + kept_bytes
                   + largest * 8 * 4)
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

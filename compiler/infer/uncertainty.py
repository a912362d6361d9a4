"""How sure an answer is: credible intervals of ``P(goal = desired | a, o)`` per entry.

The CPTs are BDeu posterior *means*; their posterior is a Dirichlet per row,
``Dir(N_ijk + α_ijk)`` (:attr:`~graspaff.compiler.learn.params.Network.posteriors`). An answer of
the table is a function of those rows, and its posterior spread says what the mean alone
cannot: a P(stable) of 0.7 resting on 3 trials and one resting on 300 differ in width
(thesis 6.2.1 worries about exactly this and reports only KL).

Two ways to the interval, chosen per entry:

* **exact** — where the answer *is* one CPT row: every relevant axis known and the goal's
  parents are exactly those object/action variables, so ``P(desired | a, o) = θ_desired``
  of one Dirichlet row, whose marginal is ``Beta(α_s, α_0 − α_s)``; the interval is its
  exact quantiles (scipy).
* **Monte Carlo** — everywhere else (an unknown feature marginalised, an effect between the
  goal and the object, an ensemble): ``draws`` seeded joint draws of every CPT row in the
  ancestral set of the answer, the answer recomputed for each draw by variable elimination
  (the same code as the means), and the empirical quantiles. An ensemble draws its member
  for each draw by weight first. Seeded from the network's name, so builds are
  byte-reproducible.

The interval is **equal-tailed** (``(1 − level)/2`` of the posterior mass outside on each
side, 0.9 by default), with an end at the support's bound where the density runs up to it:
``[0, q(1 − tail)]`` when no trial reached the desired state (a ≤ 1 < b), ``[q(tail), 1]``
when every one did — Jeffreys' interval with Brown, Cai & DasGupta's boundary modification,
whose frequentist coverage stays near the level from 3 trials up. The shortest (highest
density) interval used before is narrower but covered only 79–87 % of mid-range
probabilities at the 4–20 trials a catalog cell typically has (:func:`_beta_interval`).
Monte Carlo intervals are the same quantiles of the draws, with an end at 0 (1) where the
draws' density rises towards it (:func:`_draws_interval`); without that a probability of
exactly 1 was never covered, every draw lying below it.

Three things make the interval honest beyond one DAG's parameter posterior
(docs/method.md, "How sure an answer is"):

* **a prior of its own, Jeffreys'** — the interval's posterior is every row's counts plus
  ``prior_count`` (½) pseudo-counts per cell, whatever BDeu's α. BDeu spreads the thesis's
  ESS (10 % of the trials) over every cell of a family, which is degenerate both ways: on
  EN's 1 728 goal rows α ≈ 0.04, so a row of 4 trials that never reached the desired state
  had the interval ``[0, 0.015]``; on a goal with one 2-state parent α = 15, so 300 trials
  at 0.09 gave an interval around 0.13 that missed the truth at every entry. The point
  answers keep the BDeu mean (the thesis's estimate); the stored interval is widened to hold
  it;
* **structure averaging** — ``structures`` (weight, network) pairs, e.g. the DAGs learned on
  bootstrap resamples of the trials and fitted on all of them (:mod:`graspaff.compiler.learn.bootstrap`):
  each draw picks a structure by weight, then its parameters;
* **the stored meaning of unknown** — with ``catalog`` the draws are turned into the
  catalog answer (:func:`~graspaff.compiler.infer.unknowns.catalog_stability`), so the
  interval is of the answer the table stores; the table writer then makes sure the stored
  point lies inside it (:func:`~graspaff.compiler.emit.tables.table_payload`).

Memory is bounded: draws are kept only for entries with no exact form, and at most
:data:`CHUNK_BYTES` of them at once — above that the entries are split into chunks and the
same seeded draws are replayed per chunk. The build's planner estimates the stage's time and
peak memory before it runs (:func:`graspaff.compiler.plan.costs.interval_cost`).
"""

from __future__ import annotations

import math
import zlib
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from graspaff.compiler.infer.elimination import ancestral_closure
from graspaff.compiler.infer.inference import Compact, answer_vars, query_axes, stability_compact
from graspaff.compiler.infer.posterior_draws import (_draw_network, _interval_posterior,
                                                     _population_prior)
from graspaff.compiler.learn.params import Ensemble, Network

if TYPE_CHECKING:
    from graspaff.compiler.infer.extrapolation import Hierarchy

__all__ = ["CHUNK_BYTES", "DEFAULT_DRAWS", "DEFAULT_LEVEL", "DEFAULT_PRIOR_COUNT", "Interval",
           "KEEP_FRACTION", "interval_compact", "kept_members"]

DEFAULT_LEVEL = 0.9
DEFAULT_DRAWS = 400
# A window of the draws that reaches the smallest or largest draw and is at most this much
# wider than the shortest one says the density rises to that end (see _draws_interval).
WINDOW_SLACK = 0.05
# ... and only where the draws reach that end: the smallest draw within this share of the
# shortest window's width of 0 (the largest of 1). None: the window alone (the rule before)
BOUND_NEAR = 0.1
# Pseudo-counts of every cell in the interval's Dirichlet posterior, in place of BDeu's α
# (see above): Jeffreys' prior.
DEFAULT_PRIOR_COUNT = 0.5
# At most this many bytes of Monte Carlo draws are held at once (draws x entries x 8, sorted
# in place); each chunk replays the draws it cannot keep, so a small chunk costs time
# (5 generated features, EN: 7 chunks of 32 MiB took 48 s CPU, 2 of 128 MiB 14 s; seed 4:
# 4 chunks of 128 MiB 56 s) and a large one memory.
CHUNK_BYTES = 256 << 20
# Up to this share of CHUNK_BYTES holds the draws of the members with small answers between
# chunks (a bootstrap DAG with the goal's two parents: a few KiB per draw), so only the
# members with large answers are replayed per chunk.
KEEP_FRACTION = 0.25


class Interval:
    """The credible interval of one network over the extended space.

    Attributes:
        compact: a :class:`~graspaff.compiler.infer.inference.Compact` whose rows are ``(lo, hi)``.
        level: the credible level (0.9).
        method: ``"exact"``, ``"monte-carlo"`` or ``"exact+monte-carlo"`` (which entries).
        draws: Monte Carlo draws used (0 when every entry is exact).
        prior_count: pseudo-counts per cell of the interval's posterior (BDeu's α replaced).
        structures: how many structures the draws average over (1: the network's own).
        chunks: how many entry chunks the draws were replayed over.
    """

    def __init__(self, compact: Compact, level: float, method: str, draws: int, *,
                 prior_count: float = DEFAULT_PRIOR_COUNT, structures: int = 1, chunks: int = 1,
                 unknown: str = "independent", hierarchy: dict | None = None):
        self.compact, self.level, self.method, self.draws = compact, level, method, draws
        self.hierarchy = hierarchy
        self.prior_count, self.structures, self.chunks = prior_count, structures, chunks
        self.unknown = unknown

    def settings(self) -> dict:
        out = {"level": self.level, "method": self.method, "draws": self.draws,
               "prior_count": self.prior_count, "structures": self.structures, "unknown": self.unknown}
        if self.hierarchy is not None:
            out["hierarchy"] = self.hierarchy
        return out


def _seed(name: str, seed: int) -> int:
    return zlib.crc32(f"{name}:{seed}".encode())


def _draws_interval(samples: np.ndarray, level: float,
                    point: np.ndarray | None = None) -> np.ndarray:
    """Per entry (axis 0 = draws): the equal-tailed ``level`` interval of the draws, with an
    end at the support's bound (0 or 1) where the draws' density rises towards it — the Monte
    Carlo image of :func:`_beta_interval`'s rule for a Beta with no trial on one side.

    "Rises towards the end" is read off the sorted draws: the shortest window holding
    ``level`` of them starts at the smallest (ends at the largest) draw, or a window that does
    is within :data:`WINDOW_SLACK` of the shortest's width (the shortest of ~40 windows is
    itself noisy), *and* the draws reach that end — the smallest draw lies within
    :data:`BOUND_NEAR` of the shortest window's width of 0 (the largest of 1). Without the
    window rule a probability of exactly 1 — a grasp that never failed — was never covered:
    every draw lies below it. Without the reach, the slack alone put the lower end at 0 for
    draws that never come near it (400 draws of Beta(11.5, 234.5), 11 of 245 trials held:
    in 3–6 % of entries, Beta(6, 234.5) in 22 %, Beta(4, ·) in 28–51 %; the exact rule,
    :func:`_beta_interval`, does it for a ≤ 1 only): with it Beta(≤ 2, ·) still always
    reaches 0, Beta(6, ·) and above never. ``samples`` is sorted in place (no second
    chunk-sized array: the chunk can be twice as large in the same memory).

    ``point`` (per entry, the stored answer): where it lies outside that interval, the
    ``level`` window of the draws that starts (ends) at it instead — still ``level`` of the
    draws, now with the point as its end. Widening the equal-tailed interval to the point
    (what the build's hull does) holds more than ``level`` of them: where a structure's
    point is off its own draws (its structure outweighed by one that predicts better), the
    hull covered nearly every catalog entry (grasp seeds 4000–4011: 99–100 % on the seeds
    where DP's own structure dropped a parent)."""
    d = samples.shape[0]
    k = max(1, int(np.ceil(level * d)))
    samples.sort(axis=0)
    srt = samples
    tail = (1.0 - level) / 2.0
    lo, hi = (_sorted_quantile(srt, q) for q in (tail, 1.0 - tail))
    widths = srt[k - 1:] - srt[:d - k + 1]
    shortest = widths.min(axis=0)
    best = shortest * (1.0 + WINDOW_SLACK)
    top, bottom = widths[-1] <= best, widths[0] <= best   # both: nearly flat, two-sided
    if BOUND_NEAR is not None:
        near = BOUND_NEAR * shortest
        top, bottom = top & (1.0 - srt[-1] <= near), bottom & (srt[0] <= near)
    lo = np.where(bottom & ~top, 0.0, lo)
    hi = np.where(top & ~bottom, 1.0, hi)
    if point is not None:
        below, above = point < lo, point > hi
        if below.any() or above.any():
            cols = np.arange(srt.shape[1])
            under = (srt < point).sum(axis=0)          # draws below the point
            over = (srt > point).sum(axis=0)
            hi_b = srt[np.minimum(under + k - 1, d - 1), cols]
            lo_a = srt[np.maximum(d - over - k, 0), cols]
            lo = np.where(below, point, np.where(above, np.maximum(lo, lo_a), lo))
            hi = np.where(above, point, np.where(below, np.minimum(hi, hi_b), hi))
    return np.stack([lo, hi], axis=-1)


def _sorted_quantile(srt: np.ndarray, q: float) -> np.ndarray:
    """``np.quantile(..., method="linear")`` along axis 0 of draws already sorted (no second
    sort)."""
    pos = q * (srt.shape[0] - 1)
    k = int(np.floor(pos))
    if k >= srt.shape[0] - 1:
        return srt[-1].copy()
    return srt[k] + (pos - k) * (srt[k + 1] - srt[k])


def _beta_interval(a: np.ndarray, b: np.ndarray, level: float) -> np.ndarray:
    """The ``level`` interval of Beta(a, b), elementwise: equal-tailed, with the lower end at 0
    where the density falls from 0 (a ≤ 1 < b: no trial in the desired state) and the upper
    end at 1 where it rises to 1 (b ≤ 1 < a: every trial in it).

    This is Jeffreys' interval with Brown, Cai & DasGupta's (2001) modification at the
    boundary: with Jeffreys' prior its frequentist coverage stays near ``level`` from 3
    trials up (90 %, exactly over p at 3–60 trials: 0.90–0.92 averaged over p, 0.75–0.87 at
    the worst p), where the shortest (highest-density) interval of the same posterior
    covered 0.79–0.87 averaged over mid-range p at 4–20 trials (the catalog cells' typical
    support) and 0.66–0.79 at the worst p (docs/method.md)."""
    from scipy.stats import beta
    a, b = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
    tail = (1.0 - level) / 2.0
    lo = beta.ppf(tail, a, b)
    hi = beta.ppf(1.0 - tail, a, b)
    lo = np.where((a <= 1) & (b > 1), 0.0, lo)
    hi = np.where((b <= 1) & (a > 1), 1.0, hi)
    return np.stack([lo, hi], axis=-1)


def _exact_axes(net: Network) -> tuple[int, ...] | None:
    """The query axes of the goal's parents when the answer at a fully known point is one
    CPT row of the goal (every goal parent is an object/action variable), else ``None``."""
    schema = net.schema
    q = query_axes(schema)
    pa = net.parents[schema.goal_index]
    if any(p not in q for p in pa):
        return None
    return tuple(sorted(q.index(p) for p in pa))


def _exact(net: Network, level: float, prior_count: float) -> np.ndarray:
    """The Beta intervals of the goal's own CPT rows, axes in query order (known codes)."""
    schema = net.schema
    g, s = schema.goal_index, schema.goal_state
    q = query_axes(schema)
    pa = net.parents[g]
    post = _interval_posterior(net, g, prior_count)
    # CPT axes are in parents order; the compact's in query order.
    order = sorted(range(len(pa)), key=lambda k: q.index(pa[k]))
    post = np.transpose(post, order + [len(pa)])
    a = post[..., s]
    return _beta_interval(a, post.sum(axis=-1) - a, level)


def _members(model, structures) -> list[tuple[float, Network]]:
    if structures:
        out = [(float(w), m) for w, m in structures]
    elif isinstance(model, Ensemble):
        out = [(float(w), m) for w, m in model.members]
    else:
        out = [(1.0, model)]
    total = sum(w for w, _ in out)
    return [(w / total, m) for w, m in out]


def _target_axes(schema, members, answer) -> tuple[tuple[int, ...], list[int]]:
    """Union of the axes of every member's answer (of its mean CPTs), and the number of
    entries of each member's own answer (what keeping one of its draws costs)."""
    found: set[int] = set()
    sizes = []
    for _, m in members:
        comp = answer(m)
        found.update(comp.axes)
        sizes.append(int(np.prod(comp.values.shape[:len(comp.axes)], dtype=np.int64)))
    return tuple(sorted(found)), sizes


def kept_members(counts: Sequence[int], sizes: Sequence[int], budget: int) -> list[bool]:
    """Which members' draws are kept between chunks: the smallest answers first, while all
    of a member's draws (``counts[k]`` draws of ``sizes[k]`` float64 entries) fit ``budget``
    bytes; the others are replayed once per chunk. The planner's cost model calls it too."""
    keep = [False] * len(sizes)
    for k in sorted(range(len(sizes)), key=lambda k: (sizes[k], k)):
        need = int(counts[k]) * sizes[k] * 8
        if need <= budget:
            keep[k] = True
            budget -= need
    return keep


class _Reader:
    """A drawn answer's goal column read at one chunk's entries through the answer's own
    axes (no array the size of every entry per draw); indices cached per axes."""

    def __init__(self, chunk: np.ndarray, axes: Sequence[int], shape: Sequence[int]):
        # an answer over no axes at all (the goal's family reaches no query axis) is one
        # entry: nothing to unravel (numpy refuses indices into a 0-d shape)
        self.coords = np.unravel_index(chunk, tuple(shape)) if len(shape) else ()
        self.axes, self.size = tuple(axes), chunk.size
        self.cache: dict[tuple, np.ndarray] = {}

    def __call__(self, own_axes: tuple[int, ...], column: np.ndarray) -> np.ndarray:
        idx = self.cache.get(own_axes)
        if idx is None:
            if own_axes:
                idx = np.ravel_multi_index([self.coords[self.axes.index(a)] for a in own_axes],
                                           column.shape)
            else:
                idx = np.zeros(self.size, dtype=np.intp)
            self.cache[own_axes] = idx
        return column.ravel()[idx]


def interval_compact(model: Network | Ensemble, *, level: float = DEFAULT_LEVEL,
                     draws: int = DEFAULT_DRAWS, seed: int = 0, mean: Compact | None = None,
                     prior_count: float = DEFAULT_PRIOR_COUNT,
                     structures: Sequence[tuple[float, Network]] | None = None,
                     answer: Callable[[Network], Compact] | None = None,
                     unknown: str = "independent", chunk_bytes: int = CHUNK_BYTES,
                     hierarchy: Hierarchy | Sequence[Hierarchy] | None = None) -> Interval:
    """The ``level`` credible interval of ``P(goal = goal_state | a, o)`` for every extended
    point, over the axes the answer depends on (rows ``(lo, hi)``).

    ``structures``: (weight, network) pairs to average over instead of the model's own
    structure(s); ``answer``: how a drawn network answers (default
    :func:`~graspaff.compiler.infer.inference.stability_compact`; the catalog meaning
    passes its own, and names itself in ``unknown``); ``mean`` adds its axes to the output
    and is the point each Monte Carlo interval holds (:func:`_draws_interval`).
    ``hierarchy``: each draw's structure answers only as the prior mean of the saturated goal
    family's cells (:mod:`graspaff.compiler.infer.extrapolation`), whose drawn network then
    answers; every entry is by Monte Carlo then. One hierarchy serves every structure; a
    sequence gives each structure (aligned with ``structures``, or the model's members) its
    own fitted strength.
    """
    if not 0 < level < 1:
        raise ValueError(f"the credible level must be in (0, 1), got {level}")
    if not prior_count > 0:
        raise ValueError(f"the interval's pseudo-counts per cell must be > 0, got {prior_count}")
    answer = answer or stability_compact
    schema = model.schema
    s = schema.goal_state
    members = _members(model, structures)
    axes, sizes = _target_axes(schema, members, answer)
    hierarchies = None
    if hierarchy is not None:
        from graspaff.compiler.infer.extrapolation import hierarchy_settings  # lazy (cycle)
        hierarchies = (list(hierarchy) if isinstance(hierarchy, (list, tuple))
                       else [hierarchy] * len(members))
        if len(hierarchies) != len(members):
            raise ValueError(f"{len(hierarchies)} hierarchies for {len(members)} structures")
        hierarchy = hierarchies[0]
        sat_axes, sat_size = _target_axes(schema, [(1.0, hierarchy.saturated)], answer)
        axes, sizes = tuple(sorted(set(axes) | set(sat_axes))), sat_size * len(members)
    if mean is not None:
        axes = tuple(sorted(set(axes) | set(mean.axes)))
    q = query_axes(schema)
    ext = [schema.cards[q[a]] + 1 for a in axes]
    shape = tuple(ext)
    out = np.empty(shape + (2,))
    exact_mask = np.zeros(shape, dtype=bool)
    if len(members) == 1 and hierarchy is None:
        net = members[0][1]
        pa_axes = _exact_axes(net)
        if pa_axes is not None and set(pa_axes) <= set(axes):
            # exact where every axis the goal's parents use is known (other axes, known or
            # not, do not change that row under either meaning of unknown: they are not
            # parents and, known, select nothing; unknown ones are excluded below)
            known = np.ones(shape, dtype=bool)
            for k in range(len(axes)):
                idx = [slice(None)] * len(shape)
                idx[k] = shape[k] - 1
                known[tuple(idx)] = False
            # with the catalog meaning an unknown non-parent axis is a mixture; so only fully
            # known points are exact, which `known` already is
            beta = _exact(net, level, prior_count)              # over pa_axes, known codes
            pos = [axes.index(a) for a in pa_axes]
            full = np.empty(shape + (2,))
            full[...] = np.nan
            sl = tuple(slice(0, n - 1) for n in shape)
            b_shape = [1] * len(axes)
            for k, a in zip(pos, pa_axes):
                b_shape[k] = schema.cards[q[a]]
            full[sl] = np.broadcast_to(beta.reshape(tuple(b_shape) + (2,)),
                                       tuple(n - 1 for n in shape) + (2,))
            exact_mask = known
            out[known] = full[known]
    mc_flat = np.flatnonzero(~exact_mask.ravel())
    if mc_flat.size == 0:
        return Interval(Compact(axes, out, len(q)), level, "exact", 0, prior_count=prior_count,
                        structures=len(members), unknown=unknown)
    per_chunk = max(1, int(chunk_bytes // (8 * max(draws, 1))))
    chunks = [mc_flat[i:i + per_chunk] for i in range(0, mc_flat.size, per_chunk)]
    flat_out = out.reshape(-1, 2)
    weights = np.array([w for w, _ in members])
    nodes = [sorted(ancestral_closure(m.parents, (schema.goal_index, *(q[a] for a in axes))))
             for _, m in members]
    if hierarchy is not None:
        sat = hierarchy.saturated
        sat_nodes = sorted(ancestral_closure(sat.parents, (schema.goal_index, *(q[a] for a in axes))))
        sat_counts = hierarchy.goal_counts()
    # trial-less goal rows: the family's tried rows' population, per structure
    populations = [_population_prior(m, prior_count) for _, m in members]
    rng = np.random.default_rng(_seed(model.name, seed))
    picks = rng.choice(len(members), size=draws, p=weights)
    # Later chunks need the same draws: a draw of a member whose answers are small is kept
    # (KEEP_FRACTION of a chunk in all), any other is replayed from the generator state it started from,
    # so chunking changes time and memory, never the answer.
    keep = (kept_members(np.bincount(picks, minlength=len(members)), sizes,
                          int(chunk_bytes * KEEP_FRACTION)) if len(chunks) > 1
            else [False] * len(members))
    kept: list = [None] * draws
    starts: list = [None] * draws

    def drawn(d: int, k: int) -> tuple[tuple[int, ...], np.ndarray]:
        if kept[d] is not None:
            return kept[d]
        if starts[d] is None:                   # first chunk: the draws in their order
            if len(chunks) > 1 and not keep[k]:
                starts[d] = rng.bit_generator.state
            gen = rng
        else:
            gen = np.random.Generator(np.random.PCG64())
            gen.bit_generator.state = starts[d]
        net = _draw_network(members[k][1], gen, nodes[k], prior_count, empty=populations[k])
        if hierarchy is not None:
            net = hierarchies[k].draw(stability_compact(net), gen, sat_counts, sat_nodes,
                                      prior_count, _draw_network)
        comp = answer(net)
        column = (tuple(comp.axes), np.ascontiguousarray(comp.values[..., s]))
        if keep[k]:
            kept[d] = column
        return column
    point = None if mean is None else (tuple(mean.axes),
                                       np.ascontiguousarray(mean.values[..., s]))
    for chunk in chunks:
        read = _Reader(chunk, axes, shape)
        samples = np.empty((draws, chunk.size))
        for d in range(draws):
            samples[d] = read(*drawn(d, int(picks[d])))
        flat_out[chunk] = _draws_interval(samples, level,
                                          None if point is None else read(*point))
    method = "monte-carlo" if not exact_mask.any() else "exact+monte-carlo"
    return Interval(Compact(axes, out, len(q)), level, method, draws, prior_count=prior_count,
                    structures=len(members), chunks=len(chunks), unknown=unknown,
                    hierarchy=None if hierarchies is None else hierarchy_settings(
                        [(w, h) for (w, _), h in zip(members, hierarchies)]))

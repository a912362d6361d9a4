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

The interval is the *shortest* (highest posterior density) one holding ``level`` of the
posterior mass, 0.9 by default. Where a Beta's density is monotone — a row whose trials all
fell in the desired state, or none did — that interval is one-sided, ``[q(1 − level), 1]``
or ``[0, q(level)]``, so a true probability of exactly 1 (a tailored grasp that never
fails) can be covered; an equal-tailed interval never could, and on the bundled simulated
data missed such rows in ~6 of every 8 misses. Monte Carlo intervals are the shortest
window over the sorted draws.
"""

from __future__ import annotations

import zlib

import numpy as np

from graspaff.compiler.infer.elimination import ancestral_closure
from graspaff.compiler.infer.inference import Compact, stability_compact
from graspaff.compiler.learn.params import Ensemble, Network

__all__ = ["DEFAULT_DRAWS", "DEFAULT_LEVEL", "Interval", "interval_compact"]

DEFAULT_LEVEL = 0.9
DEFAULT_DRAWS = 400


class Interval:
    """The credible interval of one network over the extended space.

    Attributes:
        compact: a :class:`~graspaff.compiler.infer.inference.Compact` whose rows are ``(lo, hi)``.
        level: the credible level (0.9).
        method: ``"exact"``, ``"monte-carlo"`` or ``"exact+monte-carlo"`` (which entries).
        draws: Monte Carlo draws used (0 when every entry is exact).
    """

    def __init__(self, compact: Compact, level: float, method: str, draws: int):
        self.compact, self.level, self.method, self.draws = compact, level, method, draws

    def settings(self) -> dict:
        return {"level": self.level, "method": self.method, "draws": self.draws}


def _seed(name: str, seed: int) -> int:
    return zlib.crc32(f"{name}:{seed}".encode())


def _draw_network(net: Network, rng: np.random.Generator, nodes) -> Network:
    """One posterior draw of the CPTs of ``nodes`` (the others keep their means)."""
    if net.posteriors is None:
        raise ValueError(f"network {net.name!r} has no parameter posterior (hand-made CPTs)")
    cpts = list(net.cpts)
    for i in nodes:
        g = rng.standard_gamma(net.posteriors[i])
        cpts[i] = g / g.sum(axis=-1, keepdims=True)
    return Network(name=net.name, method=net.method, schema=net.schema, parents=net.parents,
                   cpts=tuple(cpts), settings=net.settings)


def _monte_carlo(model, mean: Compact, draws: int, level: float, rng) -> np.ndarray:
    """``(lo, hi)`` per entry of ``mean``'s axes from ``draws`` posterior draws."""
    schema = model.schema
    s = schema.goal_state
    members = list(model.members) if isinstance(model, Ensemble) else [(1.0, model)]
    weights = np.array([w for w, _ in members])
    picks = rng.choice(len(members), size=draws, p=weights / weights.sum())
    samples = np.empty((draws,) + mean.values.shape[:len(mean.axes)])
    q = tuple(schema.object_vars) + tuple(schema.action_vars)
    for d in range(draws):
        net = members[picks[d]][1]
        nodes = ancestral_closure(net.parents, (schema.goal_index, *(q[a] for a in mean.axes)))
        comp = stability_compact(_draw_network(net, rng, sorted(nodes)))
        samples[d] = comp.on_axes(mean.axes)[..., s]
    return _shortest_window(samples, level)


def _shortest_window(samples: np.ndarray, level: float) -> np.ndarray:
    """Per entry (axis 0 = draws): the shortest interval holding ``level`` of the draws."""
    d = samples.shape[0]
    k = max(1, int(np.ceil(level * d)))
    srt = np.sort(samples, axis=0)
    widths = srt[k - 1:] - srt[:d - k + 1]
    start = np.argmin(widths, axis=0)
    lo = np.take_along_axis(srt, start[None], axis=0)[0]
    hi = np.take_along_axis(srt, (start + k - 1)[None], axis=0)[0]
    return np.stack([lo, hi], axis=-1)


def _beta_hpd(a: np.ndarray, b: np.ndarray, level: float) -> np.ndarray:
    """Shortest ``level`` interval of Beta(a, b), elementwise: one-sided where the density
    is monotone (a ≤ 1 < b: at 0; b ≤ 1 < a: at 1), equal-tailed where it is U-shaped,
    else the narrowest of 401 windows [q(t), q(t + level)] (within 1e-4 of the optimum)."""
    from scipy.stats import beta
    a, b = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
    t = np.linspace(0.0, 1.0 - level, 401)
    lo_q = beta.ppf(t, a[..., None], b[..., None])
    hi_q = beta.ppf(t + level, a[..., None], b[..., None])
    best = np.argmin(hi_q - lo_q, axis=-1)[..., None]
    lo = np.take_along_axis(lo_q, best, axis=-1)[..., 0]
    hi = np.take_along_axis(hi_q, best, axis=-1)[..., 0]
    at0 = (a <= 1) & (b > 1)
    at1 = (b <= 1) & (a > 1)
    ushape = (a <= 1) & (b <= 1)
    lo = np.where(at0, 0.0, np.where(at1, beta.ppf(1 - level, a, b), lo))
    hi = np.where(at0, beta.ppf(level, a, b), np.where(at1, 1.0, hi))
    lo = np.where(ushape, beta.ppf((1 - level) / 2, a, b), lo)
    hi = np.where(ushape, beta.ppf((1 + level) / 2, a, b), hi)
    return np.stack([lo, hi], axis=-1)


def _exact_mask(net: Network, mean: Compact):
    """``(mask over the compact's points, goal-parent positions)`` of the entries that are
    one CPT row, or ``None`` when no entry is (the goal has a non-query parent, or an axis
    the answer depends on is not a goal parent)."""
    schema = net.schema
    q = tuple(schema.object_vars) + tuple(schema.action_vars)
    pa = net.parents[schema.goal_index]
    if any(p not in q for p in pa) or sorted(q.index(p) for p in pa) != list(mean.axes):
        return None
    shape = mean.values.shape[:len(mean.axes)]
    known = np.ones(shape, dtype=bool)
    for k in range(len(mean.axes)):
        idx = [slice(None)] * len(shape)
        idx[k] = shape[k] - 1            # the "unknown" value of that axis
        known[tuple(idx)] = False
    return known


def _exact(net: Network, mean: Compact, level: float) -> np.ndarray:
    """The Beta intervals of the goal's own CPT rows, over the compact's known points."""
    schema = net.schema
    g, s = schema.goal_index, schema.goal_state
    q = tuple(schema.object_vars) + tuple(schema.action_vars)
    pa = net.parents[g]
    post = np.asarray(net.posteriors[g], dtype=np.float64)
    # CPT axes are in parents order; the compact's in query order.
    order = sorted(range(len(pa)), key=lambda k: q.index(pa[k]))
    post = np.transpose(post, order + [len(pa)])
    a = post[..., s]
    return _beta_hpd(a, post.sum(axis=-1) - a, level)


def interval_compact(model: Network | Ensemble, *, level: float = DEFAULT_LEVEL,
                     draws: int = DEFAULT_DRAWS, seed: int = 0,
                     mean: Compact | None = None) -> Interval:
    """The ``level`` credible interval of ``P(goal = goal_state | a, o)`` for every extended
    point, over the axes the answer depends on (rows ``(lo, hi)``)."""
    if not 0 < level < 1:
        raise ValueError(f"the credible level must be in (0, 1), got {level}")
    if isinstance(model, Ensemble) and len(model.members) == 1:
        model = model.members[0][1]       # one DAG: its own posterior, exact where it can be
    mean = mean or stability_compact(model)
    shape = mean.values.shape[:len(mean.axes)]
    out = np.empty(shape + (2,))
    exact = None if isinstance(model, Ensemble) else _exact_mask(model, mean)
    if exact is not None and exact.all():
        out[...] = _exact(model, mean, level)
        return Interval(Compact(mean.axes, out, mean.n_axes), level, "exact", 0)
    rng = np.random.default_rng(_seed(model.name, seed))
    mc = _monte_carlo(model, mean, draws, level, rng)
    if exact is None:
        return Interval(Compact(mean.axes, mc, mean.n_axes), level, "monte-carlo", draws)
    known = tuple(slice(0, n - 1) for n in shape)
    out[...] = mc
    out[known] = _exact(model, mean, level)
    return Interval(Compact(mean.axes, out, mean.n_axes), level, "exact+monte-carlo", draws)

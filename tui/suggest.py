"""Curiosity (thesis 7.3): which trial would teach the model most?

Each *cell* — an object configuration and an action, or coarser, the goal's parent
configuration in the current network — has an unknown outcome distribution θ = P(s | cell).
Its posterior after counts ``n`` is Dirichlet(α + n). The next label ``s`` in that cell is
worth the mutual information between ``s`` and θ, which equals the expected reduction of
the posterior's (differential) entropy:

    EIG = h(Dir(α)) − E_{s ~ predictive} h(Dir(α + e_s))
        = H(E[θ]) − E_θ[H(θ)]                          (the same number, cheaper)
    E_θ[H(θ)] = ψ(α₀ + 1) − Σ_k (α_k / α₀) ψ(α_k + 1)

so a cell gains most when few labels are in it and when those disagree. The suggestion is
the candidate (object, action) whose cell has the largest EIG, with a sentence saying why.

**With a table that stores the next-trial choice** (:func:`suggest_from_table`, what the
session uses): the suggestion is the table's own — NEXT_SET's explore answer over the
candidates' objects, the value of :mod:`graspaff.compiler.infer.choice.trial_value` (the expected
drop of the query-weighted held-out loss over the structures the data allow, a balanced
share, the structure evidence, the learner's prior) — so the operator, NEXT on the wire and
``follow`` ask for the same trial. The per-cell gain below is the fallback without such a
table (none loaded, or one built with ``--no-next-trial``): counts from the store, which
is current after every label, the table contributing only the pooling. Standard library
only (``math.lgamma`` and a digamma below) so the TUI starts fast.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Iterable, Mapping, Sequence

from graspaff.schema import Schema
from graspaff.trials import Trial
from graspaff.tui.plan import action_codes

__all__ = ["Candidate", "Suggestion", "digamma", "dirichlet_entropy",
           "expected_information_gain", "expected_information_gain_direct", "plain_reason",
           "suggest", "suggest_from_table"]

_EXPLORE = 1                # the explore mode's place in a stored next-trial row
_GAIN_UNIT = 1e-4           # bits per unit of a stored gain (compiler/infer/choice/next_trial.py)


def digamma(x: float) -> float:
    """ψ(x) for x > 0: recurrence up to x ≥ 10, then the asymptotic series (abs. error < 1e-12)."""
    if x <= 0:
        raise ValueError(f"digamma needs x > 0, got {x}")
    acc = 0.0
    while x < 10.0:
        acc -= 1.0 / x
        x += 1.0
    f = 1.0 / (x * x)
    series = f * (1 / 12 - f * (1 / 120 - f * (1 / 252 - f * (1 / 240 - f * (1 / 132)))))
    return acc + math.log(x) - 0.5 / x - series


def dirichlet_entropy(alpha: Sequence[float]) -> float:
    """Differential entropy (nats) of Dirichlet(α)."""
    a0 = sum(alpha)
    k = len(alpha)
    log_b = sum(math.lgamma(a) for a in alpha) - math.lgamma(a0)
    return log_b + (a0 - k) * digamma(a0) - sum((a - 1) * digamma(a) for a in alpha)


def expected_information_gain(alpha: Sequence[float]) -> float:
    """I(s; θ) in nats for θ ~ Dirichlet(α), via H(E θ) − E H(θ)."""
    a0 = sum(alpha)
    pred = [a / a0 for a in alpha]
    h_pred = -sum(p * math.log(p) for p in pred if p > 0)
    e_h = digamma(a0 + 1) - sum(p * digamma(a + 1) for p, a in zip(pred, alpha))
    return max(0.0, h_pred - e_h)  # ≥ 0 in exact arithmetic; clip rounding noise


def expected_information_gain_direct(alpha: Sequence[float]) -> float:
    """The same quantity as the expected drop in posterior entropy (the definition)."""
    a0 = sum(alpha)
    before = dirichlet_entropy(alpha)
    after = 0.0
    for k, a in enumerate(alpha):
        post = list(alpha)
        post[k] += 1
        after += a / a0 * dirichlet_entropy(post)
    return before - after


@dataclass(frozen=True)
class Candidate:
    """A trial the operator could run: an object (name and 0-based features) and an action."""

    object: str
    features: tuple[int, ...]
    action: int


@dataclass(frozen=True)
class Suggestion:
    """A scored candidate. ``counts`` are the goal outcomes already in its cell."""

    candidate: Candidate
    counts: tuple[int, ...]
    predictive: tuple[float, ...]
    gain: float
    cell: tuple[int, ...]
    reason: str


def plain_reason(schema: Schema, what: str, counts: Sequence[int], *,
                 ignored: Sequence[str] = (), best: bool = False, n_cells: int = 0) -> str:
    """Why a trial is worth running, in words an operator reads at a glance (no nats).

    ``ignored``: variables the pooled cell does not tell apart (named in the sentence)."""
    goal = schema.variables[schema.goal_index]
    total = sum(counts)
    seen = ", ".join(f"{s.name} {k}" for s, k in zip(goal.states, counts) if k)
    similar = (f" (counting trials that differ only in {', '.join(ignored)})"
               if ignored else "")
    if total == 0:
        why = f"{what}: never tried yet{similar} — any outcome is possible"
    elif sum(1 for k in counts if k) > 1:
        why = (f"{what}: the {total} label{'s' * (total != 1)} so far disagree ({seen})"
               f"{similar} — one more shows which outcome is usual")
    else:
        why = (f"{what}: only {total} label{'s' * (total != 1)} so far ({seen}){similar} — "
               f"not yet sure it always ends this way")
    return why + (f"; the least certain of {n_cells} cases" if best and n_cells > 1 else "")


def _cell(schema: Schema, pool: Sequence[int], codes: Sequence[int]) -> tuple[int, ...]:
    return tuple(int(codes[i]) for i in pool)


def suggest(schema: Schema, trials: Iterable[Trial], candidates: Sequence[Candidate], *,
            alpha: float = 1.0, pool: Sequence[int] | None = None,
            describe=None, counts: Mapping[tuple[int, ...], int] | None = None
            ) -> list[Suggestion]:
    """Score every candidate by the EIG of its cell; best first (ties: candidate order).

    ``alpha`` is the symmetric Dirichlet prior per goal state (1 = uniform, Laplace).
    ``pool`` lists the variable indices that define a cell (default: every object and action
    variable, i.e. one cell per object configuration × action); pass the goal's parents in
    the current network to pool cells the model cannot tell apart. Variables outside the
    object and action roles are ignored (a label gives no value for them). ``describe(c)``
    names a candidate's action in the reason (default: state names joined by '/').
    ``counts`` (0-based codes → number of trials) may replace ``trials``: the session keeps
    them up to date label by label, so a suggestion costs the same at any store size.
    """
    if alpha <= 0:
        raise ValueError(f"alpha must be > 0, got {alpha}")
    g = schema.goal_index
    goal = schema.variables[g]
    allowed = set(schema.object_vars) | set(schema.action_vars)
    pool = tuple(sorted(allowed if pool is None else (set(pool) & allowed)))
    weighted = ((t.codes, 1) for t in trials) if counts is None else counts.items()
    by_cell: dict[tuple[int, ...], Counter] = {}
    for codes, k in weighted:
        if k:
            by_cell.setdefault(_cell(schema, pool, codes), Counter())[codes[g]] += k
    scored = []
    cache: dict[tuple[int, ...], tuple[tuple[int, ...], tuple[float, ...], float]] = {}
    for order, c in enumerate(candidates):
        codes = [0] * schema.n
        for i, f in zip(schema.object_vars, c.features):
            codes[i] = f
        for i, a in zip(schema.action_vars, action_codes(schema, c.action)):
            codes[i] = a
        cell = _cell(schema, pool, codes)
        if cell not in cache:
            n = tuple(by_cell.get(cell, Counter()).get(k, 0) for k in range(goal.card))
            post = [alpha + x for x in n]
            total = sum(post)
            cache[cell] = (n, tuple(p / total for p in post), expected_information_gain(post))
        n, pred, gain = cache[cell]
        scored.append((-gain, order, c, n, pred, gain, cell))
    scored.sort(key=lambda s: (s[0], s[1]))
    out = []
    n_cells = len(cache)
    for rank, (_, _, c, n, pred, gain, cell) in enumerate(scored):
        what = describe(c) if describe else "/".join(
            schema.variables[i].states[a].name
            for i, a in zip(schema.action_vars, action_codes(schema, c.action)))
        reason = plain_reason(schema, f"{c.object} × {what}", n,
                              ignored=[schema.names[i] for i in sorted(allowed - set(pool))],
                              best=rank == 0, n_cells=n_cells)
        out.append(Suggestion(c, n, pred, gain, cell, reason))
    return out


def suggest_from_table(schema: Schema, table, network, candidates: Sequence[Candidate], *,
                       counts: Mapping[tuple[int, ...], int] | None = None,
                       skip: Iterable[tuple[str, int]] = (), describe=None
                       ) -> Suggestion | None:
    """The table's stored explore choice over the candidates' objects, as NEXT_SET answers
    it (the first object with the largest stored gain; its stored action), skipping
    ``(object, action)`` pairs in ``skip`` and actions no candidate offers. ``None`` when
    the table stores no choice or every choice is skipped (the caller falls back to
    :func:`suggest`). ``counts`` (0-based codes → trials) fill the reason's outcome counts."""
    if table is None or not getattr(table, "has_next", False):
        return None
    net = table.network_index(network)
    offered = {(c.object, c.action) for c in candidates}
    skip = set(skip)
    best = None
    for c in dict((c.object, c) for c in candidates).values():
        row = table.next_raw(table.object_index(list(c.features)), net)
        action, _, gain, _reason = row[4 * _EXPLORE:4 * _EXPLORE + 4]
        if (c.object, action) in skip or (c.object, action) not in offered:
            continue
        if best is None or gain > best[1]:
            best = (Candidate(c.object, tuple(c.features), int(action)), gain)
    if best is None:
        return None
    cand, gain = best
    g = schema.goal_index
    goal = schema.variables[g]
    n = [0] * goal.card
    for codes, k in (counts or {}).items():
        if (tuple(codes[i] for i in schema.object_vars) == tuple(cand.features)
                and tuple(codes[i] for i in schema.action_vars)
                == tuple(action_codes(schema, cand.action))):
            n[codes[g]] += k
    what = describe(cand) if describe else "/".join(
        schema.variables[i].states[a].name
        for i, a in zip(schema.action_vars, action_codes(schema, cand.action)))
    reason = plain_reason(schema, f"{cand.object} × {what}", n)
    reason += " — the table's choice: it lowers the expected held-out loss most"
    total = sum(n) + goal.card
    return Suggestion(cand, tuple(n), tuple((k + 1) / total for k in n), gain * _GAIN_UNIT,
                      (), reason)

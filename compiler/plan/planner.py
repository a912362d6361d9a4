"""The build plan: every stage's time and peak memory, known before any network is learned.

:func:`plan_build` takes the requested networks, the learning settings, the schema and the
number of trials, and estimates each stage (:mod:`.costs`): the structure scores, exact DP
and DP+MCMC rounds shared by ``dp``/``dpmcmc``/``bma``, K2, and for every network whose
structure is known in advance (``en``) its compact answers, intervals, verification and
encoding. :meth:`BuildPlan.refusal` is the one line ``graspaff build`` refuses with when a
stage breaks a hard limit (the table format's, the DP's, the factor limit) or the plan breaks
the time or memory limit; it names the network, the stage, the estimate, the limit and what
to change. Learned networks' answer stages depend on the structure found, so they are
planned again right after learning (:func:`plan_network`) and refused then, before any
answer is computed.

The structure bootstrap of the intervals: when ``--interval-bootstrap`` is not given, the
plan takes the largest resample count up to the default whose plan fits the limits (down to
0), and says so in a note; an explicit count is planned as given and refused if it does not
fit. :func:`plan_build` with ``learned`` plans the build again once the structures are known.

DP+MCMC's doubling rule: when ``--max-samples`` is not given, the plan chooses the largest
bound ``samples · 2^j`` (j ≤ 5, the settings' bound) whose worst case fits what the time
limit leaves after the other stages (the bootstrap's count is chosen first), and says so in
the plan; the limit is checked on that worst case. Both choices are functions of the inputs
only, so the table stays byte-reproducible. The plan's data (:class:`Stage`,
:class:`BuildPlan`, the refusal) live in :mod:`.stages`.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from graspaff.compiler.infer.elimination import ancestral_closure
from graspaff.compiler.infer.inference import MAX_FACTOR_CELLS
from graspaff.compiler.infer.relevance import pea_object_vars, stability_vars
from graspaff.compiler.learn.bootstrap import DEFAULT_BOOTSTRAP, saturated_parents
from graspaff.compiler.learn.structure import DP_MAX_VARS, default_max_parents
from graspaff.compiler.measure.cuts import MAX_CANDIDATES
from graspaff.compiler.measure.resolve import SELECT_BY_HELD_OUT, SWEEPS, conditioning
from graspaff.compiler.measure.select import MAX_OBJECT_FOLDS
from graspaff.compiler.plan import costs
from graspaff.compiler.plan.costs import Cost
from graspaff.compiler.plan.stages import BuildPlan, Stage, _fmt_s, fmt_bytes
from graspaff.compiler.settings import DEFAULT_SETTINGS
from graspaff.runtime.table.format import DEFAULT_LIMITS

__all__ = ["DEFAULT_MAX_MEMORY", "DEFAULT_MAX_SECONDS", "BuildPlan", "Stage", "averaged_members",
           "fmt_bytes", "member_interval_stage", "plan_build", "plan_network"]

DEFAULT_MAX_MEMORY = 1 << 30        # bytes: a build stays within 1 GiB unless told otherwise
DEFAULT_MAX_SECONDS = 60.0          # a default build is interactive; --max-time to allow more
_DP_NETS = ("dp", "dpmcmc", "bma")


def _ext_points(schema, vars_) -> int:
    return int(np.prod([schema.cards[v] + 1 for v in vars_], dtype=np.float64))


def averaged_members(schema, parents, bootstrap: int):
    """The structures a learned network's intervals draw from, as ``(weight, parents)``
    pairs before the resamples are learned: the network's own structure (the ``bootstrap``
    resampled DAGs taken to be it) and, with weight 1 — every draw computes it too — the
    saturated goal family whose cells the drawn structure's answer is the prior of
    (:mod:`graspaff.compiler.infer.extrapolation`); ``None`` when the intervals are the
    network's own (no saturated family or it is the network's, and ``bootstrap`` 0)."""
    full = saturated_member(schema, parents)
    if full is None:
        return [(1.0, parents)] if bootstrap > 0 else None
    return [(1.0, parents), full]


def saturated_member(schema, parents):
    """``(1.0, parents with the goal's replaced by the saturated family's)``, or ``None``
    where there is no hierarchy (build's ``interval_hierarchy``)."""
    g = schema.goal_index
    sat = saturated_parents(schema)
    if sat is None or tuple(sorted(parents[g])) == tuple(sat):
        return None
    full = list(parents)
    full[g] = tuple(sat)
    return (1.0, full)


def _interval_members(schema, weighted, iv_vars) -> list[costs.Member]:
    """The cost model's view of ``(weight, parents)`` structures drawn over the axes of
    ``iv_vars``: each one's own answer entries, and the CPT cells of the goal's ancestral set
    a draw redraws."""
    g = schema.goal_index
    out = []
    for w, pa in weighted:
        nodes = ancestral_closure(pa, (g, *iv_vars))
        drawn = sum(schema.cards[i] * int(np.prod([schema.cards[p] for p in pa[i]],
                                                  dtype=np.float64)) for i in nodes)
        out.append(costs.Member(float(w), _ext_points(schema, stability_vars(schema, pa)),
                                schema.cards[g], drawn))
    return out


def _answer_stages(name: str, schema, parents, *, intervals: bool, draws: int,
                   after_learning: bool, interval_members=None) -> list[Stage]:
    """The stages of one network whose structure ``parents`` is known; its intervals over
    the union of the axes of ``interval_members`` (``(weight, parents)``) when they average
    over other structures (all entries by Monte Carlo then)."""
    g = schema.goal_index
    r = schema.cards[g]
    out = []
    for i, pa in enumerate(parents):      # the CPTs (check_families' rule, before learning)
        cpt = schema.cards[i] * int(np.prod([schema.cards[p] for p in pa], dtype=np.float64))
        if cpt > MAX_FACTOR_CELLS:
            return [Stage((name,), "parameters", Cost(0.0, cpt * 8),
                             f"the CPT of {schema.names[i]} over {len(pa)} parents",
                             problem=(f"the CPT of {schema.names[i]} over {len(pa)} parents needs "
                                      f"{cpt:,} cells (~{fmt_bytes(cpt * 8)}; limit {MAX_FACTOR_CELLS:,})"),
                          fix=(f"fewer parents of {schema.names[i]} in the schema's "
                               f"[structure.engineered], or fewer states") if name == "en"
                          else "a smaller fan-in (--max-parents)",
                          after_learning=after_learning)]
    sv = stability_vars(schema, parents)
    pv = pea_object_vars(schema, parents)
    n_act = int(np.prod([schema.cards[a] for a in schema.action_vars]))
    stab_pts = _ext_points(schema, sv)
    obj_pts = _ext_points(schema, pv)
    cells = stab_pts * r * 2 + obj_pts * (n_act + 2)          # stability, support, PDA, PEA
    st = Stage((name,), "answers", costs.answers_cost(cells),
               f"P({schema.goal} | …) over {len(sv)} axes, {stab_pts:,} points",
               after_learning=after_learning)
    if stab_pts * r > MAX_FACTOR_CELLS:
        st.problem = (f"{stab_pts * r:,} cells (~{fmt_bytes(stab_pts * r * 8)}; limit "
                      f"{MAX_FACTOR_CELLS:,}) over {len(sv)} axes")
        st.fix = "fewer parents of the goal or fewer states"
    elif stab_pts > DEFAULT_LIMITS.max_block_rows:
        st.problem = f"{stab_pts:,} rows in one block (the table format's limit {DEFAULT_LIMITS.max_block_rows:,})"
        st.fix = "fewer parents of the goal or fewer states"
    out.append(st)
    if st.problem:                  # nothing after an answer that cannot be computed
        return out
    if intervals:
        iv_pts, known = stab_pts, int(np.prod([schema.cards[v] for v in sv], dtype=np.float64))
        exact = (set(parents[g]) == set(sv))
        weighted, iv_vars = [(1.0, parents)], sv
        if interval_members is not None:
            weighted = interval_members
            iv_vars = sorted({v for _, pa in weighted for v in stability_vars(schema, pa)})
            iv_pts, exact = _ext_points(schema, iv_vars), False
        mc = iv_pts - known if exact else iv_pts
        iv = Stage((name,), "intervals",
                   costs.interval_cost(iv_pts, mc, draws, _interval_members(schema, weighted, iv_vars)),
                   f"{mc:,} of {iv_pts:,} entries by Monte Carlo × {draws} draws"
                   + (" (over the structure average's axes)" if interval_members is not None else ""),
                   after_learning=after_learning)
        iv.fix = ("--interval-bootstrap 0 (intervals over the network's own axes), or "
                  "--no-intervals") if interval_members is not None else "--no-intervals"
        out.append(iv)
    points = stab_pts * (3 if intervals else 2) + 2 * obj_pts
    out.append(Stage((name,), "verification", costs.verify_cost(points),
                     f"{points:,} lookups", after_learning=after_learning))
    out.append(Stage((name,), "encoding", costs.encode_cost(cells),
                     f"~{fmt_bytes(cells * 2)} of table", after_learning=after_learning))
    return out


def plan_network(name: str, schema, parents, *, intervals: bool = True, draws: int = 400,
                 interval_bootstrap: int = 0) -> list[Stage]:
    """The answer stages of a network just learned (``parents``: its DAG, or for an
    ensemble the union of its members' parent sets; ``interval_bootstrap``: the resamples
    its intervals average over, 0 for none)."""
    return _answer_stages(name, schema, parents, intervals=intervals, draws=draws,
                          after_learning=True,
                          interval_members=averaged_members(schema, parents, interval_bootstrap))


def member_interval_stage(name: str, schema, members, draws: int = 400) -> Stage:
    """The intervals of a network averaged over the structures ``members`` (``(weight,
    parents)`` pairs, known once the bootstrap DAGs are learned; the first is the network's
    own): every entry over the union of their stability axes by Monte Carlo, each draw
    redrawing the CPTs of the goal's ancestral set in the structure it picks and computing
    that structure's own answer, then the saturated family's (:func:`saturated_member`)."""
    sat = saturated_member(schema, members[0][1])
    members = list(members) + ([sat] if sat is not None else [])
    iv_vars = sorted({v for _, pa in members for v in stability_vars(schema, pa)})
    pts = _ext_points(schema, iv_vars)
    model = _interval_members(schema, members, iv_vars)
    largest = max(model, key=lambda m: m.entries)
    return Stage((name,), "intervals", costs.interval_cost(pts, pts, draws, model),
                 f"{pts:,} entries over {len(iv_vars)} axes, {len(members)} structures; the "
                 f"largest: {largest.entries:,} entries, {largest.drawn:,} CPT cells drawn, "
                 f"{largest.weight:.0%} of the draws", after_learning=True)


def plan_build(schema, networks: Sequence[str], n_rows: int, *,
               interval_bootstrap: int | None = None, bootstrap_cap: int | None = None,
               **kw) -> BuildPlan:
    """The plan of ``graspaff build`` (see the module docstring).

    ``rows_per_node``: rows each node's family counts use (default: ``n_rows`` for nodes the
    schema does not intervene, else 0); ``mcmc``: the DP+MCMC options (chains, samples,
    max_samples, burn_in); ``mcmc_max_given``: ``max_samples`` came from the user (never
    lowered then, only checked). ``learned``: name → parents of networks already learned
    (their answer stages then follow their structure, not the guess). ``searched``: name →
    (candidates, passes) of a held-out cut search already run on these trials (priced by
    those instead of the bounds: at most 96 candidates and 1 + SWEEPS passes).

    ``interval_bootstrap``: the resamples whose structures the intervals average over, each
    one structure search of DP (for dp, dpmcmc, bma) and of K2; strict when given (the plan
    is refused if it does not fit). ``None`` (the user did not choose): the largest count
    up to the default (:data:`~graspaff.compiler.learn.bootstrap.DEFAULT_BOOTSTRAP`, or
    ``bootstrap_cap``) whose plan fits the limits, down to 0 (no structure average), said in
    :attr:`BuildPlan.bootstrap_note` and the plan's notes; if even 0 does not fit, the plan
    without the bootstrap and without that note, whose refusal names what else is too big. A function of the
    inputs only, as the DP+MCMC bound is, so the table stays byte-reproducible. The count
    chosen is :attr:`BuildPlan.interval_bootstrap`.
    """
    if interval_bootstrap is not None or not kw.get("intervals", True):
        b = DEFAULT_BOOTSTRAP if interval_bootstrap is None else int(interval_bootstrap)
        plan = _plan_build(schema, networks, n_rows, b=b, **kw)
        plan.interval_bootstrap = b
        return plan
    top = DEFAULT_BOOTSTRAP if bootstrap_cap is None else int(bootstrap_cap)
    plans: dict[int, BuildPlan] = {}

    def at(b: int) -> BuildPlan:
        if b not in plans:
            plans[b] = _plan_build(schema, networks, n_rows, b=b, **kw)
            plans[b].interval_bootstrap = b
        return plans[b]

    def fits(b: int) -> bool:
        return _fresh_refusal(schema, networks, n_rows, b, kw) is None
    if top <= 0 or fits(top):
        return at(max(0, top))
    if not fits(0):                 # something else is too big: its refusal says what, and
        return at(0)                # a word on the bootstrap would only mislead
    lo, hi = 0, top                 # fits(lo), not fits(hi): the cost grows with b
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if fits(mid):
            lo = mid
        else:
            hi = mid
    full, plan = at(top), at(lo)
    if full.worst_seconds > full.max_seconds:
        why = (f"{top} would take ~{_fmt_s(full.worst_seconds)}, over the "
               f"{_fmt_s(full.max_seconds)} limit")
    elif full.peak_bytes > full.max_bytes:
        why = (f"{top} would need ~{fmt_bytes(full.peak_bytes)}, over the "
               f"{fmt_bytes(full.max_bytes)} limit")
    else:
        bad = _fresh(schema, networks, n_rows, top, kw)
        bad.refusal()
        first = next((s for s in bad.stages if s.problem), None)
        why = (f"{top} would break a limit: {', '.join(first.networks)} {first.name} "
               f"{first.problem}" if first else f"{top} would not fit")
    plan.bootstrap_note = (f"structure bootstrap for the intervals: {lo} resamples ({why}; "
                           f"--interval-bootstrap sets it)")
    plan.notes.append(plan.bootstrap_note)
    return plan


def _fresh(schema, networks, n_rows, b, kw) -> BuildPlan:
    return _plan_build(schema, networks, n_rows, b=b, **kw)


def _fresh_refusal(schema, networks, n_rows, b, kw) -> str | None:
    """The refusal of the plan with ``b`` resamples (on a fresh plan: refusal() marks
    the stages it blames)."""
    return _fresh(schema, networks, n_rows, b, kw).refusal()


def _cut_stages(schema, networks: Sequence[str], n_rows: int,
                searched: dict | None = None) -> list[Stage]:
    """The cut search of each measured feature whose cut points are learned (before any
    network: every network learns from the codes it gives). ``searched``: name →
    (candidates, passes) of a search already run on these trials (``graspaff build`` bins
    the trials before it plans): those, not the bounds, price it."""
    learn = [i for i in schema.measured_vars if schema.variables[i].measure.cuts is None]
    out = []
    r = schema.variables[schema.goal_index].card
    for i in learn:
        v = schema.variables[i]
        k = v.measure.max_states or v.card
        g = min(MAX_CANDIDATES, max(n_rows - 1, 0))
        if v.measure.learn == "held-out":
            # candidates between objects (at most one per row); the first pass and at most
            # SWEEPS more when several features are learned (compiler/measure/resolve.py)
            passes = 1 + (SWEEPS if len(learn) > 1 else 0)
            done = (searched or {}).get(v.name)
            if done is not None:
                g, passes = min(g, int(done[0])), min(passes, int(done[1]))
            how = (f"{g} candidates × {n_rows} rows, exact DP over segments, {passes} pass(es)"
                   if done is not None else
                   f"at most {g} candidates × {n_rows} rows, exact DP over segments, at most "
                   f"{passes} pass(es)")
            out.append(Stage(tuple(networks), f"cut points of {v.name}",
                             costs.held_out_cuts_cost(n_rows, g, k, passes),
                             f"held-out: {how}"))
            continue
        par = conditioning(schema, i, n_rows)
        q0 = int(np.prod([schema.variables[j].card for j in par])) if par else 1
        sweeps = 1 + (SWEEPS if len(learn) > 1 else 0)
        # bdeu: the number of bins by held-out loss, one fold per object (at most one per
        # candidate boundary + 1: the candidates lie between objects; at most
        # MAX_OBJECT_FOLDS; unnamed: 10 folds)
        folds = (min(g + 1, n_rows, MAX_OBJECT_FOLDS)
                 if v.measure.learn == "bdeu" and SELECT_BY_HELD_OUT else 0)
        out.append(Stage(tuple(networks), f"cut points of {v.name}",
                         costs.cuts_cost(n_rows, g, q0, r, k, sweeps, folds),
                         f"{v.measure.learn}: at most {g} candidates × {q0} configurations of "
                         f"{', '.join(schema.names[j] for j in par) or 'nothing'}, {sweeps} sweep(s)"
                         + (f", bins chosen over at most {folds} held-out folds" if folds else "")))
    return out


def _plan_build(schema, networks: Sequence[str], n_rows: int, *, b: int, rows_per_node=None,
                layering: bool = True, max_parents: int | None = None, mcmc: dict | None = None,
                mcmc_max_given: bool = False, mcmc_budget: float | None = None,
                intervals: bool = True, draws: int = 400, max_bytes: int = DEFAULT_MAX_MEMORY,
                max_seconds: float = DEFAULT_MAX_SECONDS, learned: dict | None = None,
                searched: dict | None = None) -> BuildPlan:
    """The plan with ``b`` bootstrap resamples for the intervals (see :func:`plan_build`)."""
    n = schema.n
    mcmc = {**DEFAULT_SETTINGS.mcmc_options(), **(mcmc or {})}
    if rows_per_node is None:
        rows_per_node = [0 if v.intervened else n_rows for v in schema.variables]
    allowed = np.array(schema.allowed_edges(layering), dtype=bool)
    np.fill_diagonal(allowed, False)
    k = default_max_parents(allowed) if max_parents is None else int(min(max_parents, n - 1))
    cand = allowed.sum(axis=0)
    stages: list[Stage] = []
    notes: list[str] = []
    fmt_problems = []
    if n > DEFAULT_LIMITS.max_variables:
        fmt_problems.append(f"{n} variables (a table holds at most {DEFAULT_LIMITS.max_variables})")
    for v in schema.variables:
        if v.card > DEFAULT_LIMITS.max_states:
            fmt_problems.append(f"variable {v.name!r} has {v.card} states (a table holds at "
                                f"most {DEFAULT_LIMITS.max_states})")
    if len(networks) > DEFAULT_LIMITS.max_networks:
        fmt_problems.append(f"{len(networks)} networks (at most {DEFAULT_LIMITS.max_networks})")
    if fmt_problems:
        stages.append(Stage(tuple(networks), "table format", Cost(0.0, 0),
                            problem="; ".join(fmt_problems),
                            fix="fewer variables or states in the schema"))
    stages += _cut_stages(schema, networks, n_rows, searched)
    dp_nets = tuple(x for x in _DP_NETS if x in networks)
    fams = sum(costs.families(int(c), k) for c in cand)
    fam_rows = sum(costs.families(int(c), k) * int(rw) for c, rw in zip(cand, rows_per_node))
    if dp_nets:
        sc = Stage(dp_nets, "structure scores", costs.scores_cost(fams, fam_rows),
                   f"{fams:,} families, {fam_rows:,} family-rows, fan-in {k}",
                   fix=f"a smaller fan-in (--max-parents {max(1, k - 2)})")
        stages.append(sc)
        dp = Stage(dp_nets, "exact DP", costs.dp_cost(n, k), f"{n} variables, {n * 2 ** n:,} cells",
                   fix="fewer object features")
        if n > DP_MAX_VARS:
            dp.problem = f"{n} variables (exact DP holds at most {DP_MAX_VARS})"
        stages.append(dp)
    if "k2" in networks:
        stages.append(Stage(("k2",), "structure search",
                            costs.k2_cost(int(sum(int(c) * int(rw) for c, rw in zip(cand, rows_per_node))), k),
                            f"greedy, fan-in {k}"))
    if intervals:
        # every resample is one more structure search (build's interval_structures)
        for who, names in ((dp_nets, ("structure scores", "exact DP")), (("k2",), ("structure search",))):
            if b <= 0 or not any(x in networks for x in who):
                continue
            one = [s.cost for s in stages if s.name in names and set(s.networks) & set(who)]
            if not one:
                continue
            per = sum(one, Cost(0.0, 0))
            stages.append(Stage(tuple(x for x in who if x in networks),
                                "structure bootstrap (intervals)",
                                Cost(per.seconds * b, per.bytes),
                                f"{b} resamples × one {'DP' if who != ('k2',) else 'K2'} search",
                                fix="--interval-bootstrap 0 (no structure averaging)"))
    for name in networks:
        if name == "en":
            eng = schema.engineered_parents()
            parents = [()] * n
            for child, pas in eng.items():
                parents[schema.index(child)] = tuple(sorted(schema.index(p) for p in pas))
            stages.extend(_answer_stages("en", schema, parents, intervals=intervals, draws=draws,
                                         after_learning=False))
    for name, pa in (learned or {}).items():      # structures known: no guess for them
        stages.extend(plan_network(name, schema, pa, intervals=intervals, draws=draws,
                                   interval_bootstrap=b))
    learned = [x for x in networks if x in ("dp", "dpmcmc", "k2", "bma") and x not in (learned or {})]
    if learned:
        # A guess until the structure is known: the goal with the actions and the two object
        # features of most states as parents (what a truth over a few features gives).
        objs = sorted(schema.object_vars, key=lambda v: -schema.cards[v])[:2]
        guess = [()] * n
        guess[schema.goal_index] = tuple(sorted(list(objs) + list(schema.action_vars)))
        one = _answer_stages("x", schema, guess, intervals=intervals, draws=draws,
                             after_learning=True,
                             interval_members=averaged_members(schema, guess, b))
        total = sum((st.cost for st in one), Cost(0.0, 0))
        guessed = Stage(tuple(learned), "answers … encoding (a guess)",
                        Cost(total.seconds * len(learned), total.bytes),
                        "the goal with the actions and 2 features as parents; planned "
                        "again right after each structure is learned", after_learning=True)
        if intervals and b > 0:     # most of it is the structure average's wider intervals
            guessed.fix = ("--interval-bootstrap 0 (each learned network's intervals over its "
                           "own axes), or --no-intervals")
        stages.append(guessed)
    chosen = None
    if "dpmcmc" in networks or "bma" in networks:
        mc_nets = tuple(x for x in ("dpmcmc", "bma") if x in networks)
        chains, burn, first = int(mcmc["chains"]), int(mcmc["burn_in"]), int(mcmc["samples"])
        bound = max(int(mcmc["max_samples"]), first)
        others = costs.BASE_SECONDS + sum(s.cost.seconds for s in stages if not s.problem)
        left = max(0.0, max_seconds - others)
        if mcmc_budget is not None:
            left = min(left, mcmc_budget)
        if mcmc_max_given or mcmc_budget is not None:
            chosen = bound
        else:
            chosen = first
            while chosen * 2 <= bound and costs.mcmc_cost(n, chains, burn, chosen * 2, fams).seconds <= left:
                chosen *= 2
            if chosen < bound and bound // first <= 32 and costs.mcmc_cost(n, chains, burn, bound, fams).seconds <= left:
                chosen = bound
        worst = costs.mcmc_cost(n, chains, burn, chosen, fams)
        if mcmc_budget is not None:
            worst = Cost(min(worst.seconds, mcmc_budget), worst.bytes)
        rnd = costs.mcmc_cost(n, chains, burn, first, fams)
        st = Stage(mc_nets, "DP+MCMC", rnd,
                   f"{chains} chains × {first:,} samples, doubled while not converged up to "
                   f"{chosen:,} (then ~{_fmt_s(worst.seconds)})"
                   + ("" if mcmc_max_given or mcmc_budget is not None or chosen == bound else
                      f" (the bound that fits --max-time; --max-samples to choose)")
                   + (f", at most {mcmc_budget:g} s (--mcmc-budget)" if mcmc_budget is not None else ""),
                   fix=f"fewer samples per round (--samples {max(100, first // 4)})", worst=worst)
        stages.append(st)
    return BuildPlan(stages, int(max_bytes), float(max_seconds), tuple(networks), chosen, notes)

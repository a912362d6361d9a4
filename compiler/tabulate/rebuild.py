"""The whole of ``graspaff build`` (:func:`rebuild`): plan, learn, answer, encode, verify,
write — and where the trials come from (:func:`load_trials`)."""

from __future__ import annotations

import os
from pathlib import Path

from graspaff.compiler.dataset import Dataset
from graspaff.compiler.emit.table_diff import diff_summary, load_previous
from graspaff.compiler.infer.unknowns import DEFAULT_UNKNOWN, UNKNOWN_MEANINGS, resolve_pea_prior
from graspaff.compiler.plan import (DEFAULT_MAX_MEMORY, DEFAULT_MAX_SECONDS, BuildPlan, plan_build,
                                    plan_network)
from graspaff.compiler.plan import planner   # by module: a test prices the member intervals
from graspaff.compiler.settings import BuildSettings
from graspaff.compiler.tabulate import learning   # learn_models via the module: tests replace it
from graspaff.compiler.tabulate.arrays import interval_structures, learned_parents, network_arrays
from graspaff.compiler.tabulate.base import (DEFAULT_BUILD, NETWORK_METHODS, BuildError, BuildResult,
                                          Progress)
from graspaff.compiler.tabulate.encode import build_table, built_at_from, write_table
from graspaff.errors import StoreError
from graspaff.schema import Schema, default_schema
from graspaff.schema.compare import mismatch
from graspaff.sources import is_store
from graspaff.store import TrialStore
from graspaff.trials import read_trials_csv
from graspaff.compiler.measure import MeasuredError, resolve_measured
from graspaff.compiler.measure import reach as measured_reach

def load_trials(path: str | os.PathLike | None, schema: Schema | None):
    """Trials and schema from a CSV (default: the bundled trials) or a ``.sqlite`` store.

    A store brings its own schema; a schema given as well must be the same one.
    """
    from importlib import resources

    if path is None:
        path = Path(str(resources.files("graspaff") / "data" / "trials.csv"))
    if is_store(path):
        with TrialStore.open(path, read_only=True) as store:
            p = store.path  # a URL without its password
            if schema is not None and schema.sha256() != store.schema.sha256():
                raise StoreError(mismatch(str(p), store.schema, schema))
            return store.effective_trials(), store.schema
    schema = schema or default_schema()
    return read_trials_csv(Path(path), schema), schema


def rebuild(out: str | os.PathLike, settings: BuildSettings = DEFAULT_BUILD, *,
            data: str | os.PathLike | None = None, schema: Schema | None = None,
            write: bool = True, progress: Progress | None = None,
            plan_only: bool = False) -> tuple[BuildResult, list[str]]:
    """The whole of ``graspaff build``: returns the result and the change summary.

    ``settings`` (:class:`~graspaff.compiler.settings.BuildSettings`) says what to build;
    ``data`` (a trial CSV or store; default the bundled trials) and ``schema`` what from;
    ``write`` False builds and verifies without touching ``out``.

    Layering defaults to on (``settings.learning.layering``): the thesis's DP topology
    (Figure 12a, section 4.3.1) is the one found with interventional data *and* layering,
    with edges only into the effect. Without it, the families of the always-intervened
    object features have no data and their structure is left to the prior alone.

    ``settings.protocol``: the table must fit the CAN/socket protocol (:func:`protocol_problem`),
    else :class:`BuildError`; with ``False`` it is built for in-process use and marked so
    (``provenance.protocol = false``; ``graspaff serve`` refuses it).

    ``settings.unknown``: what an unknown object feature means, ``independent`` or ``catalog``
    (:mod:`graspaff.compiler.infer.unknowns`; default its ``DEFAULT_UNKNOWN``);
    ``settings.pea_prior``: PEA's P(a), ``design`` or ``uniform`` (default: the schema's
    ``[goal] pea_prior``, else ``DEFAULT_PEA_PRIOR``). Both are recorded in the table.

    Before any network is learned, :func:`graspaff.compiler.plan.plan_build` estimates every
    stage; the plan goes to ``progress`` and a plan beyond ``settings.max_bytes`` /
    ``settings.max_seconds`` (default 1 GiB, 60 s) or a hard limit is refused with its one
    line (:class:`BuildError`). ``plan_only``: return the
    :class:`~graspaff.compiler.plan.BuildPlan` without building. ``settings.max_parents``:
    the learners' fan-in; the DP+MCMC options come from ``settings.learning``, with
    ``settings.mcmc_max_given`` when ``max_samples`` came from the user (else the plan picks
    the bound that fits the time limit); ``settings.mcmc_budget``: DP+MCMC's wall-clock
    bound in seconds (then its sample count depends on the machine's speed).

    ``settings.interval_bootstrap``: bootstrap resamples whose structures the credible
    intervals average over (:mod:`graspaff.compiler.learn.bootstrap`; 0: off), refused if
    the plan with it does not fit; ``None``: the largest count up to its
    ``DEFAULT_BOOTSTRAP`` that fits the limits, chosen by the plan and again (never more)
    once the structures are learned, said in progress and recorded in the table's params.
    The point answers never depend on it. After learning, the whole build is planned again
    with the structures found and refused (naming the network) if it no longer fits.
    """
    networks = list(settings.networks)
    default = settings.default_network
    seed, unknown, pea_prior = settings.seed, settings.unknown, settings.pea_prior
    intervals, interval_level = settings.intervals, settings.interval_level
    protocol, built_at = settings.protocol, settings.built_at
    ess = settings.learning.param_ess
    structure_ess, layering = settings.learning.structure_ess, settings.learning.layering
    max_parents, next_trial = settings.max_parents, settings.next_trial
    interval_bootstrap = settings.interval_bootstrap
    mcmc, mcmc_max_given = settings.learning.mcmc_options(), settings.mcmc_max_given
    mcmc_budget, max_bytes, max_seconds = settings.mcmc_budget, settings.max_bytes, settings.max_seconds
    say = progress or (lambda msg: None)
    unknown = unknown or DEFAULT_UNKNOWN
    if unknown not in UNKNOWN_MEANINGS:
        raise BuildError(f"--unknown {unknown!r}: allowed: {', '.join(UNKNOWN_MEANINGS)}")
    if not networks:
        raise BuildError(f"no network to build; allowed: {', '.join(NETWORK_METHODS)}")
    if default not in networks:
        raise BuildError(f"default network {default!r} is not among the networks to build "
                         f"({', '.join(networks)}); give --default one of them, or leave it "
                         f"out (the first network is the default)")
    if len(set(networks)) != len(networks):
        raise BuildError(f"a network is listed twice: {', '.join(networks)}")
    if intervals and not 0 < interval_level < 1:
        raise BuildError(f"--interval-level {interval_level}: a credible level is a probability "
                         f"strictly between 0 and 1 (e.g. 0.9)")
    trials, schema = load_trials(data, schema)
    try:
        pea_prior = resolve_pea_prior(schema, pea_prior)
    except ValueError as exc:
        raise BuildError(f"--pea-prior: {exc}") from None
    problem = learning.protocol_problem(schema)
    if problem and protocol and not plan_only:
        raise BuildError(f"schema {schema.name!r} cannot be served over CAN or sockets: "
                         f"{problem}; build with --no-protocol for in-process use only")
    if not trials:
        raise BuildError("no trials to learn from")
    unknown_nets = [n for n in networks if n not in NETWORK_METHODS]
    if unknown_nets:
        raise BuildError(f"unknown network {unknown_nets[0]!r}; allowed: {', '.join(NETWORK_METHODS)}")
    if interval_bootstrap is not None and int(interval_bootstrap) < 0:
        raise BuildError(f"--interval-bootstrap {interval_bootstrap}: a number of resamples is >= 0")
    measured, reach = {}, None
    if schema.measured_vars:   # cut points given or learned, every raw value binned again
        try:
            res = resolve_measured(trials, schema, ess=structure_ess)
        except MeasuredError as exc:
            raise BuildError(str(exc)) from None
        trials, measured = list(res.trials), res.measured
        reach = measured_reach(schema, res.cuts)   # the top states no bin reaches: zeros
    # the held-out cut search has run: the plan prices the candidates and passes it took
    searched = {name: (e["learned_on"]["cuts_by_held_out_loss"]["candidates"],
                       1 + e["learned_on"]["cuts_by_held_out_loss"]["sweeps"])
                for name, e in measured.items()
                if "cuts_by_held_out_loss" in e.get("learned_on", {})}
    ds = Dataset.from_trials(trials, schema, reach)
    limits = dict(max_bytes=DEFAULT_MAX_MEMORY if max_bytes is None else int(max_bytes),
                  max_seconds=DEFAULT_MAX_SECONDS if max_seconds is None else float(max_seconds))
    plan = plan_build(schema, networks, ds.n_rows,
                      rows_per_node=[int(x) for x in (~ds.intervened).sum(axis=0)],
                      layering=layering, max_parents=max_parents, mcmc=mcmc,
                      mcmc_max_given=mcmc_max_given, mcmc_budget=mcmc_budget,
                      intervals=intervals, interval_bootstrap=interval_bootstrap,
                      searched=searched, **limits)
    refusal = plan.refusal()
    if problem and protocol:
        plan.notes.append(f"the schema cannot be served over CAN or sockets ({problem}): "
                          f"build with --no-protocol for in-process use only")
    if plan_only:
        return plan
    for line in plan.lines():
        say(line)
    if refusal:
        raise BuildError(refusal)
    if plan.mcmc_max_samples is not None:
        mcmc["max_samples"] = plan.mcmc_max_samples
    if mcmc_budget is not None:
        mcmc["budget"] = float(mcmc_budget)
    say(f"{ds.n_rows} trials, schema {schema.name!r}")
    n_boot = plan.interval_bootstrap
    auto_boot = interval_bootstrap is None

    def check(name, parents):
        # a learned network's intervals average over bootstrap DAGs and the saturated family
        # (with the default count, over none at worst: the count is chosen after learning)
        after = BuildPlan(plan_network(name, schema, parents, intervals=intervals,
                                       interval_bootstrap=0 if name == "en" or auto_boot
                                       else n_boot),
                          **limits, networks=tuple(networks))
        line = after.refusal()
        if line:
            raise BuildError(line.replace("refused before learning", f"refused after learning {name}"))
    models = learning.learn_models(ds, networks, seed=seed, ess=ess, structure_ess=structure_ess,
                          layering=layering, progress=say, max_parents=max_parents, mcmc=mcmc,
                          check=check)
    # The whole build again with the structures now known (the DP+MCMC run at the
    # samples it took): with the default count, the largest count up to the one
    # planned that still fits; an explicit count is refused if it does not.
    mc_run = dict(mcmc)
    if "dpmcmc" in models:
        used = models["dpmcmc"][2]["structure"].get("samples_per_chain")
        if used:
            mc_run["max_samples"] = max(int(used), int(mc_run["samples"]))
    again = plan_build(schema, networks, ds.n_rows,
                       rows_per_node=[int(x) for x in (~ds.intervened).sum(axis=0)],
                       layering=layering, max_parents=max_parents, mcmc=mc_run,
                       mcmc_max_given=True, mcmc_budget=mcmc_budget, intervals=intervals,
                       interval_bootstrap=None if auto_boot else n_boot,
                       bootstrap_cap=n_boot, learned=learned_parents(models),
                       searched=searched, **limits)
    line = again.refusal()
    if line:
        raise BuildError(line.replace("refused before learning", "refused after learning"))
    if again.interval_bootstrap != n_boot:
        plan.bootstrap_note = again.bootstrap_note.replace(
            f"({n_boot} would", f"(the structures learned: {n_boot} would")
    n_boot = again.interval_bootstrap
    if plan.bootstrap_note:
        say(plan.bootstrap_note)
    say("exact inference over the extended space")
    if intervals:
        say(f"credible intervals ({interval_level:.0%}) of P({schema.goal} = "
            f"{schema.variables[schema.goal_index].state_names[schema.goal_state]} | action, object)")
    found: dict = {}
    structures = interval_structures(ds, models, n_boot if intervals else 0, seed=seed,
                                      layering=layering, structure_ess=structure_ess, ess=ess,
                                      say=say, found=found)
    if structures:
        # The resampled DAGs are known now, and with them the intervals' axes and the CPTs
        # each draw redraws: planned once more. The default count falls back to a prefix of
        # the resamples (what a smaller count learns) until the build fits again.
        planned = sum(st.cost.seconds for st in again.stages
                      if st.name == "intervals" and st.networks[0] in structures)
        rest = again.worst_seconds - planned
        first = None                        # (count, seconds) of the first plan that broke
        while True:
            ivs = [planner.member_interval_stage(nm, schema, [(w, m.parents) for w, m in mix])
                   for nm, mix in structures.items()]
            total = rest + sum(st.cost.seconds for st in ivs)
            worst_iv = max(ivs, key=lambda st: st.cost.seconds)
            if total <= limits["max_seconds"] or n_boot == 0:
                break
            if not auto_boot:
                raise BuildError(
                    f"build refused after the structure bootstrap: network {worst_iv.networks[0]}, "
                    f"stage intervals: ~{total - rest:,.0f} s over the {n_boot} resampled DAGs' "
                    f"axes ({worst_iv.detail}) of a ~{total:,.0f} s build (limit "
                    f"{limits['max_seconds']:g} s, --max-time); to fit: a smaller "
                    f"--interval-bootstrap, or --no-intervals")
            first = first or (n_boot, total)
            n_boot -= 1
            structures = interval_structures(ds, models, n_boot, seed=seed, layering=layering,
                                              structure_ess=structure_ess, ess=ess,
                                              say=lambda m: None, found=found)
            if not structures:
                break
        if first:                           # one line for the whole step-down
            say(f"structure bootstrap for the intervals: {n_boot} resamples (the resampled "
                f"DAGs learned: {first[0]} would take ~{first[1]:,.0f} s, over the "
                f"{limits['max_seconds']:g} s limit; --interval-bootstrap sets it)")
    held_out: dict = {}          # the intervals' strength fits, shared by the networks
    arrays = [network_arrays(n, m, ds, structure=st, settings=se, unknown=unknown,
                             pea_prior=pea_prior, intervals=intervals,
                             interval_level=interval_level, seed=seed, next_trial=next_trial,
                             structures=structures.get(n), hierarchy_cache=held_out,
                             structure_ess=structure_ess)
              for n, (m, st, se) in models.items()]
    fallbacks = [f"{a.settings['unknown']['fallback']}; it answers with unknown = independent"
                 for a in arrays if "fallback" in a.settings["unknown"]]
    for line in fallbacks:
        say(line)
    params = {"networks": list(networks), "default": default, "ess": ess,
              "structure_ess": structure_ess, "layering": layering, "unknown": unknown,
              "pea_prior": pea_prior}
    if max_parents is not None:
        params["max_parents"] = int(max_parents)
    if intervals:
        params["interval_level"] = interval_level
        params["interval_bootstrap"] = n_boot
    if not protocol:
        params["protocol"] = False
    say("encoding and verifying the table")
    for name, m in measured.items():
        say(f"{name}: cut points {', '.join(f'{c:g}' for c in m['cuts']) or 'none'} "
            f"{m['unit']} ({m['origin']})")
    result = build_table(ds, arrays, default=default, seed=seed, params=params,
                         built_at=built_at_from([t.recorded_at for t in trials], built_at),
                         measured=measured)
    old, note = load_previous(out)
    lines = fallbacks + diff_summary(old, result.table, note=note, sizes=result.sizes())
    if write:
        write_table(out, result.data)
        say(f"wrote {out}")
    return result, lines

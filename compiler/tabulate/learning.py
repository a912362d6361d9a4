"""Step 1 of the build: the requested networks' structures and BDeu parameters
(:func:`learn_models`), with the checks that come before any CPT is allocated."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from graspaff.compiler.dataset import Dataset
from graspaff.compiler.infer.inference import MAX_FACTOR_CELLS
from graspaff.compiler.learn import structure as learners   # by module: a test that forbids learning replaces it
from graspaff.compiler.learn.params import fit_ensemble, fit_network
from graspaff.compiler.settings import DEFAULT_SETTINGS
from graspaff.runtime.protocol.wire import Layout
from graspaff.schema import Schema

from graspaff.compiler.tabulate.base import NETWORK_METHODS, BuildError, Progress, _plain

def _throttled(say: Progress, method: str, every: float = 2.0):
    """The learners' ``progress(stage, done, total)`` as a message at most every ``every`` s."""
    import time
    last = [time.monotonic()]

    def progress(stage: str, done: int, total: int) -> None:
        now = time.monotonic()
        if now - last[0] >= every:
            last[0] = now
            say(f"  {method}: {stage} {done}/{total}")
    return progress


def protocol_problem(schema: Schema) -> str | None:
    """Why a table of ``schema`` cannot travel over the CAN/socket protocol (PROTOCOL.md's
    limits: 4-bit codes, at most 10 object + action variables, 48 actions in a PDA answer,
    255 catalog objects, 2..6 goal states), or ``None`` if it can."""
    return Layout.problem(schema)


def check_families(name: str, schema: Schema, parents) -> None:
    """Refuse, before any CPT is allocated, a structure with a conditional table too large
    for memory (a node with many parents: Π parent cards × card float64 cells)."""
    for i, pa in enumerate(parents):
        cells = schema.cards[i]
        for p in pa:
            cells *= schema.cards[p]
        if cells > MAX_FACTOR_CELLS:
            names = ", ".join(f"{schema.names[p]} ({schema.cards[p]})" for p in pa)
            raise BuildError(
                f"network {name!r}: the CPT of {schema.names[i]} needs {cells:,} cells "
                f"(~{cells * 8 / 2**20:,.0f} MiB; the limit is {MAX_FACTOR_CELLS:,}) for its "
                f"{len(pa)} parents: {names}; give it fewer parents (the schema's "
                f"[structure.engineered], or --max-parents for a learned network) or fewer states")


def learn_models(data: Dataset, networks: Sequence[str], *, seed: int = 0,
                 ess: float | None = None, structure_ess: float = DEFAULT_SETTINGS.structure_ess,
                 layering: bool = DEFAULT_SETTINGS.layering,
                 progress: Progress | None = None, max_parents: int | None = None,
                 mcmc: dict | None = None, check=None) -> dict[str, tuple[object, dict, dict]]:
    """Learn each requested network: name → ``(model, structure, settings)``.

    ``ess`` is the parameter prior's equivalent sample size (``None``: 10 % of the trials,
    thesis 4.4); ``structure_ess`` the BDeu score's; ``layering`` as in :func:`rebuild`;
    ``max_parents`` the learners' fan-in (default: the family budget's); ``mcmc`` DP+MCMC
    options (chains, samples, max_samples, burn_in, tol, budget). ``check(name, parents)``
    is called with each learned structure before its parameters are fitted (the planner's
    second look). ``structure``/``settings`` are plain data.
    """

    say = progress or (lambda msg: None)
    unknown = [n for n in networks if n not in NETWORK_METHODS]
    if unknown:
        raise BuildError(f"unknown network {unknown[0]!r}; allowed: {', '.join(NETWORK_METHODS)}")
    results: dict[str, object] = {}
    out = {}
    for name in networks:
        method = NETWORK_METHODS[name]
        if method not in results:
            say(f"learning the {method} structure")
            opts = {}
            if method == "dpmcmc":
                opts = dict(mcmc or {})
                tol = opts.get("tol", DEFAULT_SETTINGS.mcmc_tol)

                def on_round(k, per_chain, spread, err, _tol=tol):
                    exact = "" if err is None else f", {err:.4f} from the exact marginals"
                    say(f"  dpmcmc: round {k}: {per_chain:,} samples per chain, between-chain "
                        f"spread {spread:.4f}{exact} (target < {_tol:g})")
                opts["on_round"] = on_round
            results[method] = learners.learn_structure(data, method, layering=layering, ess=structure_ess,
                                                       seed=seed, progress=_throttled(say, method),
                                                       max_parents=max_parents, **opts)
            st = results[method].settings
            if st.get("bound_hit"):  # recorded in the table's settings too
                why = ("the time budget, --mcmc-budget" if st.get("stopped_by") == "budget"
                       else "the bound, --max-samples")
                say(f"  {method}: NOT converged: between-chain edge spread {st['max_spread']:.3f} "
                    f"≥ {st['tol']} after {st['samples_per_chain']} samples per chain ({why})")
        res = results[method]
        g = data.schema.goal_index
        settings = {"structure": _plain(res.settings), "structure_ess": structure_ess,
                    "layering": layering}
        if name == "bma":
            if not res.samples:
                raise BuildError("the DP+MCMC run returned no structure samples to average")
            for member, _ in res.samples:
                check_families(name, data.schema, member)
            model = fit_ensemble(data, res.samples, ess=ess)
            if check is not None:
                n = data.schema.n
                union = [tuple(sorted({p for _, m in model.members for p in m.parents[i]}))
                         for i in range(n)]
                check(name, union)
            structure = {"kind": "ensemble", "members": [
                {"weight": float(w), "parents": [list(p) for p in m.parents]}
                for w, m in model.members]}
            settings["params"] = _plain(model.settings)
        else:
            check_families(name, data.schema, res.parents)
            if check is not None and name != "en":
                check(name, res.parents)
            model = fit_network(data, res.parents, name=name, method=method, ess=ess)
            structure = {"kind": "dag", "parents": [list(p) for p in model.parents]}
            settings["params"] = _plain(model.settings)
        # P(j -> goal) for every variable j: what the learner believed about the goal's parents.
        structure["goal_edge_probs"] = [float(x) for x in np.asarray(res.edges)[:, g]]
        out[name] = (model, structure, settings)
    return out

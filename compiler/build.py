"""Rebuilding the compiled tables: trials → networks → exact answers → verified table file.

The steps of ``graspaff build``, as functions a test or the TUI's worker can call:

1. :func:`learn_models` — structures (``dp``, ``dpmcmc``, ``k2``, ``en``) and BDeu
   parameters; ``bma`` averages the DP+MCMC sample (:func:`~graspaff.compiler.learn.params.fit_ensemble`).
2. :func:`network_arrays` — exact full-space inference for one model.
3. :func:`build_table` — the table bytes (deterministic: same trials, parameters and seed →
   the same bytes; ``built_at`` comes from the inputs, never from the clock).
4. :func:`verify_table` — the bytes load through the runtime, and every answer of every
   network equals the exact one within the fixed-point resolution.
5. :func:`write_table` — atomic replace: the old file stays until the new one is complete.

:func:`diff_summary` says what changed against the previous table (one screen); it and its
helpers live in :mod:`graspaff.compiler.emit.table_diff` and are re-exported here.
"""

from __future__ import annotations

import datetime as _dt
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from graspaff import __version__
from graspaff.atomic import atomic_write_bytes
from graspaff.compiler.dataset import Dataset
from graspaff.compiler.settings import DEFAULT_SETTINGS, BuildSettings
from graspaff.compiler.emit.table_diff import (describe_action, describe_object, diff_summary,
                                          load_previous)
from graspaff.compiler.emit.tables import NetworkArrays, network_sizes, table_payload
from graspaff.errors import GraspaffError
from graspaff.runtime.table import format as fmt
from graspaff.runtime.table.lookup import Table, loads_table
from graspaff.schema import Schema

__all__ = ["BuildError", "BuildResult", "BuildSettings", "DEFAULT_BUILD", "DEFAULT_NETWORKS", "NETWORK_METHODS", "build_table",
           "built_at_from", "describe_action", "describe_object", "diff_summary",
           "learn_models", "load_previous", "network_arrays",
           "protocol_problem", "rebuild", "verify_table", "write_table"]

# Table network name -> structure method; "bma" averages the DP+MCMC sample.
NETWORK_METHODS = {"dp": "dp", "dpmcmc": "dpmcmc", "k2": "k2", "en": "en", "bma": "dpmcmc"}
DEFAULT_NETWORKS = ("dp", "dpmcmc", "k2", "en", "bma")

Progress = Callable[[str], None]

DEFAULT_BUILD = BuildSettings(networks=DEFAULT_NETWORKS, default="dp")


class BuildError(GraspaffError):
    """A table could not be built or failed its verification (nothing was written)."""


@dataclass(frozen=True, eq=False)
class BuildResult:
    """What :func:`build_table` produced: the file bytes, the loaded table, the exact arrays
    it was verified against and the payload (for sizes)."""

    data: bytes
    table: Table | None   # None when built with verify=False
    arrays: tuple[NetworkArrays, ...]
    payload: dict

    def sizes(self) -> dict[str, int]:
        """Bytes per network (its blocks and metadata; see :func:`network_sizes`)."""
        return network_sizes(self.payload)


def _plain(obj):
    """JSON-like plain data (arrays → lists, tuples → lists, numpy scalars → numbers)."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(x) for x in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return str(obj)
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    return str(obj)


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
    from graspaff.runtime.protocol.wire import Layout
    return Layout.problem(schema)


def check_families(name: str, schema: Schema, parents) -> None:
    """Refuse, before any CPT is allocated, a structure with a conditional table too large
    for memory (a node with many parents: Π parent cards × card float64 cells)."""
    from graspaff.compiler.infer.inference import MAX_FACTOR_CELLS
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
    from graspaff.compiler.learn.params import fit_ensemble, fit_network
    from graspaff.compiler.learn.structure import learn_structure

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
            results[method] = learn_structure(data, method, layering=layering, ess=structure_ess,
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


def network_arrays(name: str, model, data: Dataset, *, structure: dict | None = None,
                   settings: dict | None = None, unknown: str | None = None,
                   pea_prior: str | None = None, intervals: bool = False,
                   interval_level: float = 0.9, interval_draws: int | None = None,
                   seed: int = 0, next_trial: bool = True, structures=None) -> NetworkArrays:
    """Exact answers of ``model``, each over the axes it depends on, ready for the writer;
    with ``intervals`` also the credible interval of the desired goal state
    (:mod:`graspaff.compiler.infer.uncertainty`; under the ``independent`` meaning of unknown).

    Cost in proportion to what is stored: every answer is computed by variable elimination
    over its own axes (:mod:`graspaff.compiler.infer.inference`), never over the whole space.
    ``unknown`` and ``pea_prior`` as in :func:`rebuild`; what was built is recorded in the
    network's settings (``unknown``: the meaning, its fallback reason if any, the PEA prior).
    With ``next_trial`` (and a model with Dirichlet posteriors) also the stored next-trial
    choice (:mod:`graspaff.compiler.infer.next_trial`, the NEXT message).
    """
    from graspaff.compiler.infer.inference import support_compact
    from graspaff.compiler.infer.unknowns import DEFAULT_UNKNOWN, answers, resolve_pea_prior

    ans = answers(model, data, unknown=unknown or DEFAULT_UNKNOWN,
                  pea_prior=resolve_pea_prior(data.schema, pea_prior))
    settings = {**(settings or {}), "unknown": _plain(ans.record)}
    interval = misfit = None
    if intervals:
        from graspaff.compiler.infer.uncertainty import DEFAULT_DRAWS, interval_compact
        answer, meaning = None, ans.record["unknown"]
        if meaning == "catalog":      # intervals of the answer the table stores
            from graspaff.compiler.infer.inference import stability_compact
            from graspaff.compiler.infer.unknowns import TrialCatalog, catalog_stability
            catalog = TrialCatalog.from_data(data)

            def answer(net):
                return catalog_stability(net, catalog, stability_compact(net))
        iv = interval_compact(model, level=interval_level, seed=seed, mean=ans.stability,
                              draws=DEFAULT_DRAWS if interval_draws is None else interval_draws,
                              structures=structures, answer=answer, unknown=meaning)
        interval = _hull(iv.compact, ans.stability, data.schema.goal_state)
        settings["interval"] = iv.settings()
        # which entries' own trials contradict the stored point (INTERVAL's misfit flag)
        from graspaff.compiler.infer.misfit import misfit_points
        misfit = misfit_points(data, ans.stability)
        settings["misfit"] = misfit.settings()
    support = support_compact(model, data)
    nxt = None
    if next_trial and _has_posteriors(model):
        from graspaff.compiler.infer.next_trial import next_compact, settings as next_settings
        # exploit must agree with BEST, which reads the stored PDA: hand over that one
        from graspaff.compiler.emit.tables import as_compact, quantize
        from graspaff.compiler.infer.inference import Compact
        pda = as_compact(ans.pda, "pda", data.schema)
        nxt = next_compact(model, Compact(pda.axes, quantize(pda.values), pda.n_axes), support)
        settings["next"] = next_settings()
    return NetworkArrays(name=name, method=getattr(model, "method", name), stability=ans.stability,
                         support=support, pda=ans.pda, pea=ans.pea,
                         structure=structure or {}, settings=settings, interval=interval,
                         misfit=misfit, next=nxt)


def _has_posteriors(model) -> bool:
    members = [m for _, m in model.members] if hasattr(model, "members") else [model]
    return all(getattr(m, "posteriors", None) is not None for m in members)


def _interval_structures(ds: Dataset, models: dict, b: int, *, seed: int, layering: bool,
                         structure_ess: float, ess: float | None, say: Progress,
                         found: dict | None = None) -> dict:
    """Per network, the (weight, network) structures its intervals average over: the DAGs
    of ``b`` bootstrap resamples learned by the network's method (``en`` has none: its
    structure is the schema's); ``bma`` mixes its posterior members and the bootstrap DAGs
    half and half; then the saturated goal family joins with weight
    :data:`~graspaff.compiler.learn.bootstrap.SATURATED_WEIGHT`. Empty when ``b`` is 0."""
    from graspaff.compiler.learn.bootstrap import (BOOTSTRAP_METHODS, SATURATED_WEIGHT,
                                                   bootstrap_parents, bootstrap_structures,
                                                   saturated_network)
    from graspaff.compiler.learn.params import Ensemble
    if b <= 0:
        return {}
    found = {} if found is None else found    # algo -> resampled DAGs (a prefix is a smaller b)
    out = {}
    for name, (model, _, _) in models.items():
        method = NETWORK_METHODS[name]
        if method not in BOOTSTRAP_METHODS:
            continue
        algo = BOOTSTRAP_METHODS[method]
        if algo not in found:
            say(f"structure bootstrap for the intervals: {b} resamples ({algo})")
            found[algo] = bootstrap_parents(ds, method, b, seed=seed, layering=layering,
                                            ess=structure_ess)
        if isinstance(model, Ensemble):
            base = model.members[0][1]
            boot = bootstrap_structures(ds, base, found[algo][:b], ess=ess)
            mix = ([(0.5 * w, m) for w, m in model.members] + [(0.5 * w, m) for w, m in boot])
        else:
            base = model
            mix = bootstrap_structures(ds, model, found[algo][:b], ess=ess)
        sat = saturated_network(ds, base, ess=ess)
        if sat is not None:
            mix = [((1 - SATURATED_WEIGHT) * w, m) for w, m in mix] + [(SATURATED_WEIGHT, sat)]
        out[name] = mix
    return out


def _learned_parents(models: dict) -> dict:
    """Name → parents of each learned network (an ensemble: the union of its members'),
    what :func:`~graspaff.compiler.plan.plan_network` plans its answers over."""
    from graspaff.compiler.learn.params import Ensemble
    out = {}
    for name, (model, _, _) in models.items():
        if name == "en":
            continue
        if isinstance(model, Ensemble):
            n = len(model.members[0][1].parents)
            out[name] = [tuple(sorted({p for _, m in model.members for p in m.parents[i]}))
                         for i in range(n)]
        else:
            out[name] = [tuple(p) for p in model.parents]
    return out


def _hull(iv, stab, s: int):
    """The interval widened to hold the point answer (the posterior mean of a skewed
    answer can lie outside its shortest credible interval, e.g. Beta(0.01, 1)): over the
    union of both compacts' axes, ``lo = min(lo, p)`` and ``hi = max(hi, p)``."""
    from graspaff.compiler.infer.inference import Compact
    axes = tuple(sorted(set(iv.axes) | set(stab.axes)))
    shape = tuple(max(a, b) for a, b in zip(iv.on_axes(axes).shape[:len(axes)],
                                            stab.on_axes(axes).shape[:len(axes)]))
    p = np.broadcast_to(stab.on_axes(axes)[..., s], shape)
    v = np.broadcast_to(iv.on_axes(axes), shape + (2,))
    out = np.stack([np.minimum(v[..., 0], p), np.maximum(v[..., 1], p)], axis=-1)
    return Compact(axes, np.ascontiguousarray(out), iv.n_axes)


def built_at_from(recorded: Sequence[str], override: int | None = None) -> int:
    """Build time from the inputs (unix seconds): ``override`` (``--built-at``), else
    ``SOURCE_DATE_EPOCH``, else the newest trial's ``recorded_at``, else 0. Never the clock,
    so that the same inputs give the same bytes."""
    if override is not None:
        return int(override)
    env = os.environ.get("SOURCE_DATE_EPOCH", "").strip()
    if env:
        try:
            return int(env)
        except ValueError:
            raise BuildError(f"SOURCE_DATE_EPOCH must be an integer, got {env!r}") from None
    newest = 0
    for text in recorded:
        if not text:
            continue
        try:
            t = _dt.datetime.fromisoformat(text.replace("Z", "+00:00"))
        except ValueError:
            continue
        if t.tzinfo is None:
            t = t.replace(tzinfo=_dt.timezone.utc)
        newest = max(newest, int(t.timestamp()))
    return newest


def build_table(data: Dataset, arrays: Sequence[NetworkArrays], *, default: str, seed: int,
                params: dict, built_at: int, verify: bool = True) -> BuildResult:
    """Encode, load back and verify; :class:`BuildError` if anything does not match.

    ``verify=False`` only encodes (``table`` is then ``None``): for ``graspaff follow``,
    whose every update is re-validated by the server's loader before it is served."""
    names = [a.name for a in arrays]
    if default not in names:
        raise BuildError(f"default network {default!r} is not among the networks built "
                         f"({', '.join(names)})")
    provenance = {"trials_sha256": data.sha256(), "n_trials": data.n_rows,
                  "compiler_version": __version__, "params": _plain(params), "seed": int(seed),
                  "built_at": int(built_at), "schema_sha256": data.schema.sha256()}
    if params.get("protocol") is False:
        provenance["protocol"] = False
    payload = table_payload(data.schema, arrays, default=default, provenance=provenance)
    blob = fmt.encode_table(payload)
    table = None
    if verify:
        table = loads_table(blob, source="<new table>")
        verify_table(table, arrays)
    return BuildResult(data=blob, table=table, arrays=tuple(arrays), payload=payload)


def _points(shape) -> np.ndarray:
    """Every index of an array of ``shape``, one row each (C order)."""
    if not shape:
        return np.zeros((1, 0), dtype=np.int64)
    return np.stack(np.unravel_index(np.arange(int(np.prod(shape))), shape), axis=-1)


def verify_table(table: Table, arrays: Sequence[NetworkArrays], *, seed: int = 0) -> dict[str, float]:
    """Every stored answer of every network against the exact one, through the runtime.

    In proportion to what is stored: each compact answer is checked at every point of its
    own axes, the other axes set to seeded random codes (unknown included), so the check
    also proves that the answer really does not move along the axes stored with stride 0.
    Returns the largest deviation per network (in probability); :class:`BuildError` if one
    exceeds the table's resolution or a support count differs.
    """
    schema = table.schema.to_schema()
    tol = table.resolution + 1e-9
    rng = np.random.default_rng(seed)
    ext = [c + 1 for c in table.schema.object_cards] + [c + 1 for c in table.schema.action_cards]
    n_obj = len(table.schema.object_cards)
    o_st = table.object_strides
    a_st = table.action_strides
    worst = {}
    for arr in arrays:
        k = table.network_index(arr.name)
        errs = {}
        kinds = ("stability", "support", "pda", "pea") + (("interval",) if arr.interval is not None else ())
        kinds += ("next",) if arr.next is not None else ()
        for kind in kinds:
            comp = arr.compact(kind, schema)
            pts = _points(comp.values.shape[:len(comp.axes)])
            full = np.stack([rng.integers(0, e, size=len(pts)) for e in ext[:comp.n_axes]], axis=-1) \
                if len(pts) else np.zeros((0, comp.n_axes), dtype=np.int64)
            for j, a in enumerate(comp.axes):
                full[:, a] = pts[:, j]
            o_idx = full[:, :n_obj] @ np.asarray(o_st, dtype=np.int64)
            if kind in ("stability", "support", "interval"):
                a_idx = full[:, n_obj:] @ np.asarray(a_st, dtype=np.int64)
            exact = comp.values.reshape(len(pts), -1)
            if kind == "support":
                got = np.array([table.support_raw(int(o), int(a), k) for o, a in zip(o_idx, a_idx)])
                if not np.array_equal(got, exact[:, 0]):
                    raise BuildError(f"network {arr.name!r}: the new table's support counts "
                                     f"differ from the exact ones")
                continue
            if kind == "next":
                got = np.asarray([table.next_raw(int(o), k) for o in o_idx], dtype=np.int64)
                if not np.array_equal(got.reshape(exact.shape), exact):
                    raise BuildError(f"network {arr.name!r}: the new table's next-trial "
                                     f"choices differ from the computed ones")
                continue
            if kind == "interval":
                got = np.asarray([table.interval_raw(int(o), int(a), k) for o, a in zip(o_idx, a_idx)],
                                 dtype=np.float64) / table.scale
                # stored outwards: lo at or below the exact one, hi at or above, within 1 unit
                bad = ((got[:, 0] > exact[:, 0] + 1e-9) | (got[:, 1] < exact[:, 1] - 1e-9)
                       | (np.abs(got - exact).max(axis=1, initial=0) > tol))
                if bad.any():
                    raise BuildError(f"network {arr.name!r}: a stored credible interval does "
                                     f"not enclose the computed one within the resolution")
                # the point answer lies inside its own interval at every stored entry (the
                # interval's axes include the answer's, so this is every entry of both)
                g = table.schema.goal_state
                p = np.asarray([table.stability_raw(int(o), int(a), k)[g]
                                for o, a in zip(o_idx, a_idx)], dtype=np.float64) / table.scale
                outside = (p < got[:, 0] - 1e-12) | (p > got[:, 1] + 1e-12) if len(p) else p > 0
                if outside.any():
                    j = int(np.flatnonzero(outside)[0])
                    raise BuildError(f"network {arr.name!r}: at {int(outside.sum())} stored "
                                     f"entries the answer lies outside its own interval (first: "
                                     f"{p[j]:.4f} outside [{got[j, 0]:.4f}, {got[j, 1]:.4f}])")
                continue
            if kind == "stability":
                got = [table.stability_raw(int(o), int(a), k) for o, a in zip(o_idx, a_idx)]
            elif kind == "pda":
                got = [table.pda_raw(int(o), k) for o in o_idx]
            else:
                got = [table.pea_raw(int(o), k) for o in o_idx]
            got = np.asarray(got, dtype=np.float64).reshape(exact.shape) / table.scale
            errs[kind] = float(np.abs(got - exact).max(initial=0.0))
        if arr.interval is not None:
            _verify_misfit(table, arr, schema, k)
        for what, e in errs.items():
            if not e <= tol:
                raise BuildError(f"network {arr.name!r}: a {what} entry of the new table is "
                                 f"{e:.3g} from the exact value (resolution {table.resolution:.3g})")
        worst[arr.name] = float(max(errs.values()))
    return worst


def _verify_misfit(table: Table, arr: NetworkArrays, schema, k: int) -> None:
    """The stored misfit flags read back exactly: every flagged point reads flagged, as many
    entries are flagged as were computed (so no other one is), and a point one code away from
    each flagged one reads as the computed set says. Cost: the flagged points."""
    from graspaff.compiler.emit.tables import misfit_keys
    keys = misfit_keys(schema, arr.misfit) if arr.misfit is not None else []
    n_a = table.n_action_points
    want = set(keys)
    probe = set(keys) | {key + 1 for key in keys if key + 1 < table.n_object_points * n_a}
    for key in sorted(probe):
        if table.misfit_raw(key // n_a, key % n_a, k) != (key in want):
            raise BuildError(f"network {arr.name!r}: the new table's misfit flag at extended "
                             f"point {key // n_a}, action {key % n_a} differs from the computed one")
    if table.misfit_count(k) != len(keys):
        raise BuildError(f"network {arr.name!r}: the new table flags {table.misfit_count(k)} "
                         f"entries misfit, {len(keys)} were computed")


def write_table(path: str | os.PathLike, data: bytes) -> None:
    """Atomically replace ``path`` with ``data`` and check what landed on disk."""
    target = Path(path)
    try:
        atomic_write_bytes(target, data)  # keeps the old file's mode; a new one gets 0666 & ~umask
        on_disk = target.read_bytes()
    except OSError as exc:
        raise BuildError(f"{path}: cannot write the table ({exc.strerror or exc}); the previous "
                         f"file, if any, is unchanged") from None
    if on_disk != data:
        raise BuildError(f"{path}: the file on disk differs from the table just written")


def load_trials(path: str | os.PathLike | None, schema: Schema | None):
    """Trials and schema from a CSV (default: the bundled trials) or a ``.sqlite`` store.

    A store brings its own schema; a schema given as well must be the same one.
    """
    from importlib import resources

    from graspaff.schema import default_schema
    from graspaff.trials import read_trials_csv
    if path is None:
        path = Path(str(resources.files("graspaff") / "data" / "trials.csv"))
    from graspaff.sources import is_store
    if is_store(path):
        from graspaff.store import TrialStore
        with TrialStore.open(path, read_only=True) as store:
            p = store.path  # a URL without its password
            if schema is not None and schema.sha256() != store.schema.sha256():
                from graspaff.errors import StoreError
                raise StoreError(f"{p}: the store's schema {store.schema.name!r} is not the "
                                 f"schema given ({schema.name!r})")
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
    from graspaff.compiler.plan import DEFAULT_MAX_MEMORY, DEFAULT_MAX_SECONDS, plan_build, plan_network
    from graspaff.compiler.infer.unknowns import DEFAULT_UNKNOWN, UNKNOWN_MEANINGS, resolve_pea_prior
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
    problem = protocol_problem(schema)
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
    ds = Dataset.from_trials(trials, schema)
    limits = dict(max_bytes=DEFAULT_MAX_MEMORY if max_bytes is None else int(max_bytes),
                  max_seconds=DEFAULT_MAX_SECONDS if max_seconds is None else float(max_seconds))
    plan = plan_build(schema, networks, ds.n_rows,
                      rows_per_node=[int(x) for x in (~ds.intervened).sum(axis=0)],
                      layering=layering, max_parents=max_parents, mcmc=mcmc,
                      mcmc_max_given=mcmc_max_given, mcmc_budget=mcmc_budget,
                      intervals=intervals, interval_bootstrap=interval_bootstrap, **limits)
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
        from graspaff.compiler.plan import BuildPlan
        # a learned network's intervals average over bootstrap DAGs and the saturated family
        # (with the default count, over none at worst: the count is chosen after learning)
        after = BuildPlan(plan_network(name, schema, parents, intervals=intervals,
                                       interval_bootstrap=0 if name == "en" or auto_boot
                                       else n_boot),
                          **limits, networks=tuple(networks))
        line = after.refusal()
        if line:
            raise BuildError(line.replace("refused before learning", f"refused after learning {name}"))
    models = learn_models(ds, networks, seed=seed, ess=ess, structure_ess=structure_ess,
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
                       bootstrap_cap=n_boot, learned=_learned_parents(models), **limits)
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
    structures = _interval_structures(ds, models, n_boot if intervals else 0, seed=seed,
                                      layering=layering, structure_ess=structure_ess, ess=ess,
                                      say=say, found=found)
    if structures:
        # The resampled DAGs are known now, and with them the intervals' axes and the CPTs
        # each draw redraws: planned once more. The default count falls back to a prefix of
        # the resamples (what a smaller count learns) until the build fits again.
        from graspaff.compiler.plan.planner import member_interval_stage
        planned = sum(st.cost.seconds for st in again.stages
                      if st.name == "intervals" and st.networks[0] in structures)
        rest = again.worst_seconds - planned
        while True:
            ivs = [member_interval_stage(nm, schema, [m.parents for _, m in mix])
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
            was = n_boot
            n_boot -= 1
            structures = _interval_structures(ds, models, n_boot, seed=seed, layering=layering,
                                              structure_ess=structure_ess, ess=ess,
                                              say=lambda m: None, found=found)
            if not structures:
                break
            lowered = (f"structure bootstrap for the intervals: {n_boot} resamples (the "
                       f"resampled DAGs learned: {was} would take ~{total:,.0f} s, over the "
                       f"{limits['max_seconds']:g} s limit; --interval-bootstrap sets it)")
            say(lowered)
    arrays = [network_arrays(n, m, ds, structure=st, settings=se, unknown=unknown,
                             pea_prior=pea_prior, intervals=intervals,
                             interval_level=interval_level, seed=seed, next_trial=next_trial,
                             structures=structures.get(n))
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
    result = build_table(ds, arrays, default=default, seed=seed, params=params,
                         built_at=built_at_from([t.recorded_at for t in trials], built_at))
    old, note = load_previous(out)
    lines = fallbacks + diff_summary(old, result.table, note=note, sizes=result.sizes())
    if write:
        write_table(out, result.data)
        say(f"wrote {out}")
    return result, lines

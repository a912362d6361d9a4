"""Rebuilding the compiled tables: trials → networks → exact answers → verified table file.

The steps of ``graspaff build``, as functions a test or the TUI's worker can call:

1. :func:`learn_models` — structures (``dp``, ``dpmcmc``, ``k2``, ``en``) and BDeu
   parameters; ``bma`` averages the DP+MCMC sample (:func:`~graspaff.compiler.params.fit_ensemble`).
2. :func:`network_arrays` — exact full-space inference for one model.
3. :func:`build_table` — the table bytes (deterministic: same trials, parameters and seed →
   the same bytes; ``built_at`` comes from the inputs, never from the clock).
4. :func:`verify_table` — the bytes load through the runtime, and every answer of every
   network equals the exact one within the fixed-point resolution.
5. :func:`write_table` — atomic replace: the old file stays until the new one is complete.

:func:`diff_summary` says what changed against the previous table (one screen); it and its
helpers live in :mod:`graspaff.compiler.table_diff` and are re-exported here.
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
from graspaff.compiler.settings import DEFAULT_SETTINGS
from graspaff.compiler.table_diff import (describe_action, describe_object, diff_summary,
                                          load_previous)
from graspaff.compiler.tables import NetworkArrays, network_sizes, table_payload
from graspaff.errors import GraspaffError
from graspaff.runtime import format as fmt
from graspaff.runtime.table import Table, loads_table
from graspaff.schema import Schema

__all__ = ["BuildError", "BuildResult", "DEFAULT_NETWORKS", "NETWORK_METHODS", "build_table",
           "built_at_from", "describe_action", "describe_object", "diff_summary",
           "learn_models", "load_previous", "network_arrays", "verify_table", "write_table"]

# Table network name -> structure method; "bma" averages the DP+MCMC sample.
NETWORK_METHODS = {"dp": "dp", "dpmcmc": "dpmcmc", "k2": "k2", "en": "en", "bma": "dpmcmc"}
DEFAULT_NETWORKS = ("dp", "dpmcmc", "k2", "en", "bma")

Progress = Callable[[str], None]


class BuildError(GraspaffError):
    """A table could not be built or failed its verification (nothing was written)."""


@dataclass(frozen=True, eq=False)
class BuildResult:
    """What :func:`build_table` produced: the file bytes, the loaded table, the exact arrays
    it was verified against and the payload (for sizes)."""

    data: bytes
    table: Table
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


def learn_models(data: Dataset, networks: Sequence[str], *, seed: int = 0,
                 ess: float | None = None, structure_ess: float = DEFAULT_SETTINGS.structure_ess,
                 layering: bool = DEFAULT_SETTINGS.layering,
                 progress: Progress | None = None) -> dict[str, tuple[object, dict, dict]]:
    """Learn each requested network: name → ``(model, structure, settings)``.

    ``ess`` is the parameter prior's equivalent sample size (``None``: 10 % of the trials,
    thesis 4.4); ``structure_ess`` the BDeu score's; ``layering`` as in :func:`rebuild`.
    ``structure``/``settings`` are plain data.
    """
    from graspaff.compiler.params import fit_ensemble, fit_network
    from graspaff.compiler.structure import learn_structure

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
            results[method] = learn_structure(data, method, layering=layering, ess=structure_ess,
                                              seed=seed, progress=_throttled(say, method))
            st = results[method].settings
            if st.get("bound_hit"):  # recorded in the table's settings too
                say(f"  {method}: NOT converged: between-chain edge spread {st['max_spread']:.3f} "
                    f"≥ {st['tol']} after {st['samples_per_chain']} samples per chain (the bound)")
        res = results[method]
        g = data.schema.goal_index
        settings = {"structure": _plain(res.settings), "structure_ess": structure_ess,
                    "layering": layering}
        if name == "bma":
            if not res.samples:
                raise BuildError("the DP+MCMC run returned no structure samples to average")
            model = fit_ensemble(data, res.samples, ess=ess)
            structure = {"kind": "ensemble", "members": [
                {"weight": float(w), "parents": [list(p) for p in m.parents]}
                for w, m in model.members]}
            settings["params"] = _plain(model.settings)
        else:
            model = fit_network(data, res.parents, name=name, method=method, ess=ess)
            structure = {"kind": "dag", "parents": [list(p) for p in model.parents]}
            settings["params"] = _plain(model.settings)
        # P(j -> goal) for every variable j: what the learner believed about the goal's parents.
        structure["goal_edge_probs"] = [float(x) for x in np.asarray(res.edges)[:, g]]
        out[name] = (model, structure, settings)
    return out


def network_arrays(name: str, model, data: Dataset, *, structure: dict | None = None,
                   settings: dict | None = None) -> NetworkArrays:
    """Exact answers of ``model`` over the extended space, ready for the writer."""
    from graspaff.compiler.affordances import known_slice, pda
    from graspaff.compiler.inference import pea_table, stability_table, support_table

    schema = data.schema
    stab = stability_table(model)
    n_obj = len(schema.object_vars)
    known = stab[(slice(None),) * n_obj + known_slice(schema)[n_obj:]]
    known = known.reshape(known.shape[:n_obj] + (-1, known.shape[-1]))
    return NetworkArrays(name=name, method=getattr(model, "method", name), stability=stab,
                         support=support_table(model, data), pda=pda(known, schema.weights),
                         pea=pea_table(model), structure=structure or {},
                         settings=settings or {})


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
                params: dict, built_at: int) -> BuildResult:
    """Encode, load back and verify; :class:`BuildError` if anything does not match."""
    names = [a.name for a in arrays]
    if default not in names:
        raise BuildError(f"default network {default!r} is not among the networks built "
                         f"({', '.join(names)})")
    provenance = {"trials_sha256": data.sha256(), "n_trials": data.n_rows,
                  "compiler_version": __version__, "params": _plain(params), "seed": int(seed),
                  "built_at": int(built_at), "schema_sha256": data.schema.sha256()}
    payload = table_payload(data.schema, arrays, default=default, provenance=provenance)
    blob = fmt.encode_table(payload)
    table = loads_table(blob, source="<new table>")
    verify_table(table, arrays)
    return BuildResult(data=blob, table=table, arrays=tuple(arrays), payload=payload)


def verify_table(table: Table, arrays: Sequence[NetworkArrays]) -> dict[str, float]:
    """Every runtime answer against the exact arrays, over the whole extended space.

    Returns the largest deviation per network (in probability); :class:`BuildError` if one
    exceeds the table's resolution or a support count differs.
    """
    tol = table.resolution + 1e-9
    worst = {}
    for arr in arrays:
        k = table.network_index(arr.name)
        no, na = table.n_object_points, table.n_action_points
        stab = np.array([[table.stability_raw(o, a, k) for a in range(na)] for o in range(no)],
                        dtype=np.float64) / table.scale
        sup = np.array([[table.support_raw(o, a, k) for a in range(na)] for o in range(no)])
        pda = np.array([table.pda_raw(o, k) for o in range(no)], dtype=np.float64) / table.scale
        pea = np.array([table.pea_raw(o, k) for o in range(no)], dtype=np.float64) / table.scale
        errs = {"stability": np.abs(stab - arr.stability.reshape(no, na, -1)).max(),
                "pda": np.abs(pda - arr.pda.reshape(no, -1)).max(),
                "pea": np.abs(pea - arr.pea.reshape(no, -1)).max()}
        for what, e in errs.items():
            if not e <= tol:
                raise BuildError(f"network {arr.name!r}: a {what} entry of the new table is "
                                 f"{e:.3g} from the exact value (resolution {table.resolution:.3g})")
        if not np.array_equal(sup, np.asarray(arr.support).reshape(no, na)):
            raise BuildError(f"network {arr.name!r}: the new table's support counts differ from the exact ones")
        worst[arr.name] = float(max(errs.values()))
    return worst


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
    p = Path(path)
    if p.suffix.lower() in (".sqlite", ".sqlite3", ".db"):
        from graspaff.store import TrialStore
        with TrialStore.open(p) as store:
            if schema is not None and schema.sha256() != store.schema.sha256():
                from graspaff.errors import StoreError
                raise StoreError(f"{p}: the store's schema {store.schema.name!r} is not the "
                                 f"schema given ({schema.name!r})")
            return store.effective_trials(), store.schema
    schema = schema or default_schema()
    return read_trials_csv(p, schema), schema


def rebuild(out: str | os.PathLike, *, data: str | os.PathLike | None = None,
            schema: Schema | None = None, networks: Sequence[str] = DEFAULT_NETWORKS,
            default: str = "dp", seed: int = 0, ess: float | None = None,
            structure_ess: float = DEFAULT_SETTINGS.structure_ess,
            layering: bool = DEFAULT_SETTINGS.layering, built_at: int | None = None,
            write: bool = True, progress: Progress | None = None) -> tuple[BuildResult, list[str]]:
    """The whole of ``graspaff build``: returns the result and the change summary.

    ``layering`` defaults to on: the thesis's DP topology (Figure 12a, section 4.3.1) is the
    one found with interventional data *and* layering, with edges only into the effect.
    Without it, the families of the always-intervened object features have no data and
    their structure is left to the prior alone.
    """
    say = progress or (lambda msg: None)
    if default not in networks:
        raise BuildError(f"default network {default!r} is not among the networks to build "
                         f"({', '.join(networks)})")
    if len(set(networks)) != len(networks):
        raise BuildError(f"a network is listed twice: {', '.join(networks)}")
    trials, schema = load_trials(data, schema)
    if not trials:
        raise BuildError("no trials to learn from")
    ds = Dataset.from_trials(trials, schema)
    say(f"{ds.n_rows} trials, schema {schema.name!r}")
    models = learn_models(ds, networks, seed=seed, ess=ess, structure_ess=structure_ess,
                          layering=layering, progress=say)
    say("exact inference over the extended space")
    arrays = [network_arrays(n, m, ds, structure=st, settings=se)
              for n, (m, st, se) in models.items()]
    params = {"networks": list(networks), "default": default, "ess": ess,
              "structure_ess": structure_ess, "layering": layering}
    say("encoding and verifying the table")
    result = build_table(ds, arrays, default=default, seed=seed, params=params,
                         built_at=built_at_from([t.recorded_at for t in trials], built_at))
    old, note = load_previous(out)
    lines = diff_summary(old, result.table, note=note, sizes=result.sizes())
    if write:
        write_table(out, result.data)
        say(f"wrote {out}")
    return result, lines

"""Answers that follow the labels: a compiler-side process that keeps a served table current.

``graspaff follow --store S --table T`` (or ``graspaff serve --store S --follow``, which runs
it as a child process) watches the trial store. Each new label (or retraction, correction)
re-estimates the **parameters** of every served network with its structure kept — the BDeu
posterior counts are a pass over the trials, the answers variable elimination over the
stored axes — and writes the new table atomically (:func:`~graspaff.compiler.tabulate.write_table`):
a rename, so a reader sees the old file or the new one. The server's hot reload
(:class:`~graspaff.runtime.table.reload.TableHolder`) swaps the table in with one attribute
assignment between two requests; every answer reads ``holder.table`` once, so no answer
ever mixes two tables.

The **structure** is re-learned in a background thread every ``structure_every`` labels
and on request (:meth:`Follower.request_structure`, SIGUSR1 to ``graspaff follow``); until
it finishes, parameter updates go on with the old structures. The table it produces says
what changed: ``provenance.update`` = ``{"kind": "parameters" | "structure", "labels": n,
"structure_changed": [network names]}``, and ``graspaff serve`` logs it on the swap.

Why a separate process: the runtime serves with the standard library and msgpack only
(never numpy); the update needs numpy and scipy (``[compiler]``), so it runs here and hands
over a file, the interface the two already share.

Staleness bound (docs/follow.md): a label committed at time t is in the answers by
``t + poll + update + reload_interval + load``; measured by ``tests/bench/serve/bench_follow.py``.
The structure may lag by up to ``structure_every`` labels plus one structure learning.

The store is a SQLite file or a PostgreSQL URL (several stations). On PostgreSQL two
transactions can commit their trial ids out of order (id 105 visible before 104), so each
look re-reads the ids of the last ``RECHECK`` seconds too and keeps those it had not seen:
a late commit is never skipped. While the database is away the follower keeps the last
table, says so once, and goes on when it is back.

A restarted follower does not learn the structures again: with every structure it writes
``TABLE.follow-structures.json`` (:data:`STRUCTURES_SUFFIX`: each network's DAG, or an
ensemble's weighted DAGs, for this schema and these networks) and :meth:`Follower.start`
refits the parameters on those when they match — its first table comes in the time of one
parameter update, not of a structure learning, so a follower killed and restarted by
``serve --follow`` keeps labels reaching the answers within about a second.

Next to the table the follower keeps ``TABLE.follow.json`` (:data:`STATUS_SUFFIX`), written at
every look: the store's newest label against the last label in the table written, and
whether the store was reachable. ``graspaff serve`` puts it, with the served table's own
last label and the follower's supervision, into its INFO answer; ``graspaff query --info``
prints it (docs/follow.md).
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

from graspaff.compiler.tabulate import (BuildError, build_table, built_at_from,
                                     learn_models, network_arrays, write_table)
from graspaff.compiler.dataset import Dataset
from graspaff.store import TrialStore, is_url, shown
from graspaff.compiler.learn.params import refit
from graspaff.compiler.measure import MeasuredError, resolve_measured
from graspaff.compiler.measure import reach as measured_reach
from graspaff.runtime.table.bins import bin_value
from graspaff.trials import outside_range
from graspaff.compiler.learn.params import Ensemble, fit_network
from graspaff.errors import StoreUnavailable

__all__ = ["Follower", "FollowSettings", "RECHECK", "STATUS_SUFFIX", "Update", "status_path"]

_LOG = logging.getLogger("graspaff.follow")

RECHECK = 30.0               # seconds of trial ids re-read for late commits (PostgreSQL)
STATUS_SUFFIX = ".follow.json"
STRUCTURES_SUFFIX = ".follow-structures.json"


def status_path(table: str | Path) -> Path:
    """The follower's status file next to ``table`` (``TABLE.follow.json``)."""
    return Path(str(table) + STATUS_SUFFIX)


@dataclass(frozen=True)
class FollowSettings:
    """What the follower builds (the subset of ``graspaff build``'s options it keeps).

    ``intervals`` is off by default: the Monte Carlo intervals cost most of an update
    (tests/bench/serve/bench_follow.py); a table without them answers INTERVAL as unknown."""

    # dp, k2, en: dpmcmc and bma add ~45 % to every update (their ensembles refit per member)
    networks: Sequence[str] = ("dp", "k2", "en")
    default: str = "dp"
    seed: int = 0
    structure_every: int = 100
    intervals: bool = False
    poll: float = 0.02
    built_at: int | None = None
    # Load every new table back and check each answer against the exact one, as ``graspaff
    # build`` does (~40 % of an update). Off by default: the server's loader validates every
    # table before serving it and keeps the old one if it is bad; the answers' code is the
    # build's, which verifies.
    verify: bool = False


@dataclass
class Update:
    """One table written: what kind, for how many labels, which structures changed, how long."""

    kind: str
    labels: int
    structure_changed: list[str] = field(default_factory=list)
    seconds: float = 0.0


class Follower:
    """Keeps ``table`` the compiled answer of ``store``'s trials (see the module docstring).

    :meth:`start` learns the structures once and writes the first table; :meth:`step`
    updates when the store changed (call it in a loop, or :meth:`run` does); ``on_update``
    is called with each :class:`Update`."""

    def __init__(self, store: str | Path, table: str | Path, settings: FollowSettings = FollowSettings(),
                 *, on_update: Callable[[Update], None] | None = None,
                 logger: logging.Logger | None = None, structures: str | Path | None = None):
        # a URL stays a string (Path would fold its '//'); messages name it masked
        self.store_path = str(store) if is_url(str(store)) else Path(store)
        self.store_shown = shown(store)
        self.table_path = Path(table)
        # where the structures are kept for a successor (default: beside the table)
        self.structures_path = Path(structures) if structures else Path(str(table) + STRUCTURES_SUFFIX)
        self.settings = settings
        self.on_update = on_update
        self.log = logger or _LOG
        self._store = TrialStore.open(self.store_path)
        self.schema = self._store.schema
        self._models: dict = {}
        self._version = None
        # the trials read so far, by id (the store is append-only; retractions are a set):
        # a step reads only the rows added since, so its cost does not grow with the store
        self._rows: list = []
        self._ids: list[int] = []
        self._names: list[str] = []
        self._last_id = 0
        self._last_at: str | None = None             # the newest label's recorded_at read
        self._table_last: tuple = (0, None)          # (last id, its time) in the table written
        self._seen: set[int] = set()
        self._marks: list[tuple[float, int]] = []   # (monotonic time, last id then)
        self._offline: str | None = None             # why the store is unreachable now
        self._status_at = 0.0
        self._built_at = 0
        self._labels_at_structure = 0
        self._structure_job: threading.Thread | None = None
        self._new_models: dict | None = None
        # a plain flag, not an Event: SIGUSR1's handler sets it, and an Event's lock may be
        # held by the very thread the handler interrupts
        self._want_structure = False
        self.updates: list[Update] = []
        # measured features: the cut points of the start (given, or learned then from the
        # store's trials) bin every later label's raw value; a `graspaff build` learns anew
        self._cuts: dict[int, tuple] = {}
        self._measured: dict = {}
        self._reach: tuple[int, ...] | None = None    # the states the cut points reach

    def _init_measured(self) -> None:
        if not self.schema.measured_vars:
            return
        try:
            res = resolve_measured(self._store.effective_trials(), self.schema)
        except MeasuredError as exc:
            raise BuildError(str(exc)) from None
        self._measured = res.measured
        self._cuts = {i: res.cuts[self.schema.names[i]] for i in self.schema.measured_vars}
        self._reach = measured_reach(self.schema, res.cuts)

    def _codes(self, trial) -> tuple:
        """The trial's codes, its measured columns binned with the start's cut points (a
        column with a raw value; one that gave a state keeps its code). The cut points do
        not change while following, so each trial is binned once, when it is read."""
        row = trial.values
        if not self._cuts or not row:
            return trial.codes
        codes = list(trial.codes)
        for i, cuts in self._cuts.items():
            if row[i] is not None:
                m = self.schema.variables[i].measure
                code = bin_value(float(row[i]), cuts, m.lo, m.hi)
                if code is None:
                    raise BuildError(outside_range(trial, self.schema, i, float(row[i])))
                codes[i] = code
        return tuple(codes)

    def close(self) -> None:
        self._store.close()

    # --- the data ---------------------------------------------------------------------------
    def _dataset(self) -> tuple[Dataset, list[str]]:
        import numpy as np
        new = [t for t in self._store.trials_after(self._floor()) if t.trial_id not in self._seen]
        if new:
            self._rows.extend(self._codes(t) for t in new)
            self._ids.extend(t.trial_id for t in new)
            self._names.extend(t.object for t in new)
            self._seen.update(t.trial_id for t in new)
            self._last_id = max(self._last_id, max(t.trial_id for t in new))
            self._last_at = max([self._last_at or "", *(t.recorded_at or "" for t in new)])
            self._built_at = max(self._built_at,
                                 built_at_from([t.recorded_at for t in new], self.settings.built_at))
        gone = self._store.retracted_ids()
        keep = [k for k, i in enumerate(self._ids) if i not in gone] if gone else None
        if not (self._rows if keep is None else keep):
            raise BuildError(f"{self.store_shown}: no trials to learn from")
        vals = np.asarray(self._rows, dtype=np.int64).reshape(-1, self.schema.n)
        names = tuple(self._names)
        if keep is not None:
            vals, names = vals[keep], tuple(names[k] for k in keep)
        flags = np.array([v.intervened for v in self.schema.variables], dtype=bool)
        return Dataset(self.schema, vals, np.broadcast_to(flags, vals.shape).copy(), names,
                       Dataset.reach_of(vals, self._reach, self.schema.cards)), []

    def _floor(self) -> int:
        """The id to read after: the last one read (SQLite commits ids in order), or on
        PostgreSQL the last one read :data:`RECHECK` seconds ago (a late commit of a lower
        id is still read; ids already read are skipped)."""
        if not self._store.multi_station:
            return self._last_id
        now = time.monotonic()
        self._marks.append((now, self._last_id))
        while len(self._marks) > 1 and self._marks[1][0] < now - RECHECK:
            self._marks.pop(0)
        return self._marks[0][1]

    # --- the status file: how stale the table is -------------------------------------------
    def _status(self, *, force: bool = False) -> None:
        """Write ``TABLE.follow.json`` (at most every 0.2 s unless ``force``): the store's
        newest label as last seen, the last label in the table written, reachability."""
        now = time.monotonic()
        if not force and now - self._status_at < 0.2:
            return
        self._status_at = now
        d = {"pid": os.getpid(), "store": self.store_shown, "checked_at": time.time(),
             "store_reachable": self._offline is None, "store_error": self._offline,
             "store_newest_trial": self._last_id, "store_newest_at": self._last_at,
             "table_last_trial": self._table_last[0], "table_last_at": self._table_last[1],
             "updates": len(self.updates)}
        path = status_path(self.table_path)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        try:
            tmp.write_text(json.dumps(d, sort_keys=True))
            os.replace(tmp, path)
        except OSError as exc:   # a status file is advice: never stop following for it
            self.log.debug("status file %s not written: %s", path, exc)

    def _learn(self, ds: Dataset) -> dict:
        s = self.settings
        return {n: m for n, (m, _, _) in learn_models(ds, s.networks, seed=s.seed).items()}

    # --- one table ---------------------------------------------------------------------------
    def _write(self, ds: Dataset, recorded, kind: str, changed: list[str], t0: float) -> Update:
        s = self.settings
        arrays = [network_arrays(n, m, ds, intervals=s.intervals, seed=s.seed)
                  for n, m in self._models.items()]
        update = Update(kind, ds.n_rows, changed)
        last = (self._last_id, self._last_at)
        params = {"networks": list(s.networks), "default": s.default, "follow": True,
                  "update": {"kind": kind, "labels": ds.n_rows, "structure_changed": changed,
                             "last_trial": last[0], "last_recorded_at": last[1]}}
        result = build_table(ds, arrays, default=s.default, seed=s.seed, params=params,
                             built_at=self._built_at, verify=s.verify,
                             measured=self._measured or None)
        write_table(self.table_path, result.data)
        self._table_last = last
        self._status(force=True)
        update.seconds = time.perf_counter() - t0
        self.updates.append(update)
        self.log.info("%s update: %d trials%s, %.0f ms", kind, ds.n_rows,
                      f"; structure changed: {', '.join(changed)}" if changed
                      else ("; structure unchanged" if kind == "structure" else ""),
                      update.seconds * 1e3)
        if self.on_update is not None:
            self.on_update(update)
        return update

    def start(self) -> Update:
        """Learn the structures (or take those a previous follower of this table saved)
        and write the first table."""
        t0 = time.perf_counter()
        self._version = self._store.data_version()
        self._init_measured()
        ds, recorded = self._dataset()
        kept = self._saved_structures(ds)
        if kept is not None:
            self._models = kept
            # labels committed while this process started (a restarted server's follower
            # takes seconds on a busy PC): refitted in too, so that its first table is not
            # older than the one a predecessor still following wrote meanwhile
            seen = len(self._ids)
            ds, recorded = self._dataset()
            if len(self._ids) != seen:
                self._models = {n: refit(m, ds) for n, m in self._models.items()}
            self._labels_at_structure = ds.n_rows
            self.log.info("structures of the previous follower kept (%s): parameters refitted",
                          ", ".join(kept))
            return self._write(ds, recorded, "parameters", [], t0)
        self._models = self._learn(ds)
        self._labels_at_structure = ds.n_rows
        self._save_structures()
        return self._write(ds, recorded, "structure", list(self._models), t0)

    # --- the structures a restarted follower takes over -------------------------------------
    def _save_structures(self) -> None:
        """Write the current structures beside the table (atomically; advice only)."""
        def one(m):
            return {"name": m.name, "method": m.method, "parents": [list(p) for p in m.parents],
                    "counts": (m.settings or {}).get("counts", "design")}
        nets = {}
        for n, m in self._models.items():
            if hasattr(m, "members"):
                nets[n] = {"name": m.name, "method": m.method, "settings": m.settings,
                           "members": [[w, one(x)] for w, x in m.members]}
            else:
                nets[n] = one(m)
        d = {"schema_sha256": self.schema.sha256(), "networks": list(self.settings.networks),
             "seed": self.settings.seed, "models": nets}
        path = self.structures_path
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        try:
            tmp.write_text(json.dumps(d, sort_keys=True, default=str))
            os.replace(tmp, path)
        except (OSError, TypeError, ValueError) as exc:
            self.log.debug("structures not saved beside the table: %s", exc)

    def _saved_structures(self, ds: Dataset) -> dict | None:
        """The saved structures refitted on ``ds``, or ``None`` (none saved, another schema,
        other networks or seed, unreadable)."""
        try:
            d = json.loads(self.structures_path.read_text())
            if (d.get("schema_sha256") != self.schema.sha256() or d.get("seed") != self.settings.seed
                    or d.get("networks") != list(self.settings.networks)):
                return None

            def fit(x):
                return fit_network(ds, [tuple(int(i) for i in p) for p in x["parents"]],
                                   name=x["name"], method=x["method"], counts=x["counts"])
            out = {}
            for n in self.settings.networks:
                x = d["models"][n]
                if "members" in x:
                    out[n] = Ensemble(name=x["name"], method=x["method"], schema=self.schema,
                                      members=tuple((float(w), fit(m)) for w, m in x["members"]),
                                      settings=dict(x["settings"]))
                else:
                    out[n] = fit(x)
            return out
        except (OSError, ValueError, KeyError, TypeError, IndexError):
            return None

    def request_structure(self) -> None:
        """Re-learn the structures in the background now (the next :meth:`step` starts it)."""
        self._want_structure = True

    def _structure_in_background(self, ds: Dataset) -> None:
        def job():
            try:
                self._new_models = self._learn(ds)
            except Exception:
                self.log.exception("structure learning failed; the old structures stay")
        self._structure_job = threading.Thread(target=job, name="graspaff-structure", daemon=True)
        self._structure_job.start()

    def step(self) -> Update | None:
        """One look at the store: a parameter update if it changed, a structure swap if the
        background learning finished. ``None`` if nothing was written."""
        t0 = time.perf_counter()
        version = self._store.data_version()
        job_done = self._structure_job is not None and not self._structure_job.is_alive()
        if version == self._version and not job_done and not self._want_structure:
            return None
        self._version = version
        ds, recorded = self._dataset()
        self._status(force=True)   # the store's newest, before the update that brings it
        changed: list[str] = []
        kind = "parameters"
        if job_done:
            self._structure_job = None
            new, self._new_models = self._new_models, None
            if new is not None:
                changed = [n for n in new if _structure(new[n]) != _structure(self._models[n])]
                self._models = new
                kind = "structure"
                self._save_structures()
        busy = self._structure_job is not None
        if not busy and (self._want_structure
                         or ds.n_rows - self._labels_at_structure >= self.settings.structure_every):
            self._want_structure = False
            self._labels_at_structure = ds.n_rows
            self._structure_in_background(ds)
        self._models = {n: refit(m, ds) for n, m in self._models.items()}
        return self._write(ds, recorded, kind, changed, t0)

    def take_over(self, table: str | Path) -> Update:
        """A warm standby (started on a scratch table) becomes the follower of ``table``:
        it reads only the trials committed since it warmed up, takes the structures saved
        beside ``table`` now (its predecessor may have re-learned them meanwhile; else it
        keeps its own) and writes the table — one parameter update, not a start that reads
        every trial again (seconds over a busy database)."""
        t0 = time.perf_counter()
        self.table_path = Path(table)
        self.structures_path = Path(str(table) + STRUCTURES_SUFFIX)
        self._version = self._store.data_version()
        ds, recorded = self._dataset()
        kept = self._saved_structures(ds)
        self._models = kept if kept is not None else {n: refit(m, ds) for n, m in self._models.items()}
        self._labels_at_structure = ds.n_rows
        return self._write(ds, recorded, "parameters", [], t0)

    def run(self, stop, duration: float | None = None, *, started: bool = False) -> None:
        """:meth:`start` (unless ``started``: :meth:`take_over` wrote the first table), then
        :meth:`step` every ``poll`` seconds until ``stop`` is set (anything with ``is_set()``
        and ``wait(timeout)``: a :class:`threading.Event`, or the command's
        :class:`~graspaff.runtime.commands.stopping.StopSignals`)."""
        end = None if duration is None else time.monotonic() + duration
        if not started:
            self.start()
        while not stop.is_set() and (end is None or time.monotonic() < end):
            try:
                self.step()
                if self._offline is not None:
                    self.log.info("the store is reachable again: following on")
                    self._offline = None
                    self._status(force=True)
            except BuildError as exc:   # e.g. every trial retracted: keep the old table
                self.log.warning("not updated: %s; the previous table keeps serving", exc)
            except StoreUnavailable as exc:   # the database is away: keep the table, wait
                if self._offline is None:
                    self.log.warning("the store is unreachable (%s); the previous table keeps "
                                     "serving until it is back", exc)
                    self._offline = str(exc)
                    self._status(force=True)
                stop.wait(max(self.settings.poll, 0.25))
            self._status()
            stop.wait(self.settings.poll)


def _structure(model) -> tuple:
    if hasattr(model, "members"):
        return tuple((round(w, 12), m.parents) for w, m in model.members)
    return model.parents

"""Trials as numpy arrays: the one shape every learner in the compiler takes.

A :class:`Dataset` holds ``values`` (N × n, int, 0-based codes in schema order) and
``intervened`` (N × n, bool: True where the experimenter set that variable in that row, so
the row is left out of the variable's family counts — perfect interventions, Cooper & Yoo).
By default the schema's ``intervened`` flags apply to every row; ``observational()`` gives
the same data with no interventions (thesis 4.3.4).

``reach`` (optional) says, per variable, how many of its states the data *can* hold: a
measured feature whose cut points make fewer bins than it has states
(:func:`graspaff.compiler.measure.reach`) never takes its top states, so the parameter fit
gives them probability 0 (structural zeros) instead of a share of the prior.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from graspaff.errors import StoreError
from graspaff.schema import Schema
from graspaff.schema.compare import mismatch
from graspaff.sources import is_store
from graspaff.store import TrialStore
from graspaff.trials import Trial, read_trials_csv

__all__ = ["Dataset", "load_dataset"]


@dataclass(frozen=True, eq=False)
class Dataset:
    """Trials of one schema as arrays.

    Attributes:
        schema: the schema the codes refer to.
        values: ``(N, n)`` int64, 0-based codes, columns in schema order.
        intervened: ``(N, n)`` bool, True where the variable was set by the experimenter.
        objects: ``(N,)`` object names ('' when the trial named none).
        reach: per variable, the number of its states (the first ones) a row can take;
            ``None``: every state. The states past it are structural zeros of the
            variable's own CPT (:func:`graspaff.compiler.learn.params.fit_network`).
    """

    schema: Schema
    values: np.ndarray
    intervened: np.ndarray
    objects: tuple[str, ...]
    reach: tuple[int, ...] | None = None

    def __post_init__(self):
        n = self.schema.n
        if self.values.ndim != 2 or self.values.shape[1] != n:
            raise ValueError(f"values must be (N, {n}), got {self.values.shape}")
        if self.intervened.shape != self.values.shape:
            raise ValueError("intervened must have the shape of values")
        if len(self.objects) != self.values.shape[0]:
            raise ValueError("one object name per row")
        cards = np.asarray(self.schema.cards)
        if self.values.size and ((self.values < 0) | (self.values >= cards)).any():
            raise ValueError("a code is out of range for its variable")
        if self.reach is not None:
            if len(self.reach) != n or any(not 1 <= k <= c for k, c in zip(self.reach, cards)):
                raise ValueError(f"reach must give 1..card states for each of {n} variables")
            if self.values.size and (self.values >= np.asarray(self.reach)).any():
                raise ValueError("a code lies past its variable's reach")

    @staticmethod
    def reach_of(values: np.ndarray, reach: Sequence[int] | None,
                 cards: Sequence[int]) -> tuple[int, ...] | None:
        """``reach`` widened to every state ``values`` holds (a trial that gave a state by
        name rather than a number is data, not a structural zero); ``None`` when it leaves
        no state out."""
        if reach is None:
            return None
        seen = (values.max(axis=0) + 1).tolist() if values.size else [0] * len(cards)
        out = tuple(max(int(k), int(s)) for k, s in zip(reach, seen))
        return None if out == tuple(cards) else out

    @classmethod
    def from_trials(cls, trials: Sequence[Trial], schema: Schema,
                    reach: Sequence[int] | None = None) -> "Dataset":
        """The trials' codes, the schema's intervention flags on every row; ``reach``: the
        states a row can take per variable (:attr:`reach`; widened to the states the
        trials hold)."""
        vals = np.array([t.codes for t in trials], dtype=np.int64).reshape(len(trials), schema.n)
        flags = np.array([v.intervened for v in schema.variables], dtype=bool)
        inter = np.broadcast_to(flags, vals.shape).copy()
        return cls(schema, vals, inter, tuple(t.object for t in trials),
                   cls.reach_of(vals, reach, schema.cards))

    @property
    def n_rows(self) -> int:
        return int(self.values.shape[0])

    @property
    def cards(self) -> tuple[int, ...]:
        return self.schema.cards

    @property
    def names(self) -> tuple[str, ...]:
        return self.schema.names

    def observational(self) -> "Dataset":
        """The same rows with every variable treated as observed (no interventions)."""
        return Dataset(self.schema, self.values, np.zeros_like(self.intervened), self.objects,
                       self.reach)

    def subset(self, rows: np.ndarray) -> "Dataset":
        """Rows selected by a boolean mask or index array (e.g. leave one object out)."""
        return Dataset(self.schema, self.values[rows], self.intervened[rows],
                       tuple(np.asarray(self.objects, dtype=object)[rows]), self.reach)

    def sha256(self) -> str:
        """Digest of the rows and their interventions (table provenance)."""
        h = hashlib.sha256()
        h.update(self.schema.sha256().encode())
        h.update(np.ascontiguousarray(self.values, dtype="<i8").tobytes())
        h.update(np.ascontiguousarray(self.intervened, dtype=np.uint8).tobytes())
        h.update("\x00".join(self.objects).encode())
        return h.hexdigest()


def load_dataset(path: str | Path, schema: Schema, *, transform=None) -> Dataset:
    """A trial CSV or a trial store (``.sqlite`` / ``.db`` / ``postgresql://``) as a :class:`Dataset`.

    A store yields its effective trials (retracted ones removed). ``transform``: trials →
    trials before they become arrays, or trials → the :class:`Dataset` itself (the commands
    bin measured features with :func:`graspaff.compiler.measure.resolve.binning`, as the
    build does, its reach included).
    """
    p = str(path) if is_store(path) else Path(path)
    if is_store(path):
        with TrialStore.open(p, read_only=True) as store:
            if store.schema.sha256() != schema.sha256():
                raise StoreError(mismatch(str(store.path), store.schema, schema))   # no password
            trials = store.effective_trials()
    else:
        trials = read_trials_csv(p, schema)
    if transform is not None:
        trials = transform(trials)
        if isinstance(trials, Dataset):
            return trials
    return Dataset.from_trials(trials, schema)

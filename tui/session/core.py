"""The labelling session without any UI: what to run next, recording labels, undo, notes.

The screens call these methods and show what they return; the pilot tests and the plain
tests drive the same object, so the behaviour the operator sees is tested without Textual.

Rules this module keeps:

* A label is written with :meth:`TrialStore.add_label`, which commits (WAL, synchronous
  FULL) the trial *and the plan state it leads to* before it returns; :meth:`Session.label`
  returns the trial id only after that, and the UI says "recorded #id" only with that id.
* Resume is exact: mode, the trial on screen, skips and deferrals are the store's plan state
  (:meth:`state`), written with every change, so a restart shows the trial that was shown.
* Undo writes a retraction (never a delete): this session's newest label first, then the
  newest label of an earlier session by the same operator; the undone trial becomes the
  current one again. Redo records an undone label again (a new row, same codes and note).
* A pending note belongs to the trial on screen when it was typed; when the trial changes
  it is dropped (and :attr:`dropped_note` says so), never carried to another trial. A note
  for a label already recorded is a correction (retraction + new row, one transaction).
* "Not executed" (robot fault) writes no label; the plan item stays pending and is deferred.
* An announced trial replaced by the next announcement before it was labelled is kept in
  :attr:`left_unlabelled` (the screen and the session summary show it).
* Every store change and change of trial tells the guard (:meth:`KeyGuard.changed`): the
  next store key waits until the new state has been on screen for the window.
* Per-label work does not grow with the store: counts, done items and the latest labels
  are read once at start and then updated with each write (the latest labels are a
  ``LIMIT n`` read by primary key).
"""

from __future__ import annotations

from typing import Any, Sequence

from graspaff.errors import StoreError, StoreUnavailable
from graspaff.store import LabelRecord, TrialStore
from graspaff.tui.guard import KeyGuard
from graspaff.tui.plan import Plan, PlanItem, Progress, action_codes
from graspaff.tui.session.counts import LabelCounts
from graspaff.tui.session.history import History
from graspaff.tui.session.predict import Predictions
from graspaff.tui.session.records import LabelRow, Recorded, TrialSpec
from graspaff.tui.session.resume import Resume
from graspaff.tui.session.shared import SharedStore
from graspaff.tui.session.summary import Tally, Unlabelled
from graspaff.tui.session.words import Words
from graspaff.tui.suggest import Candidate, Suggestion, suggest, suggest_from_table

__all__ = ["MODES", "Session"]

MODES = ("plan", "suggest")


class Session(Words, Predictions, Resume, History, SharedStore):
    """One operator's labelling session on a store and its active plan.

    ``table`` is anything with ``stability(obj, action, network)`` returning an object with
    ``probs``, ``support`` and ``novel`` (a :class:`graspaff.runtime` table); ``None`` means
    no predictions; ``network`` names the table's network to ask (``None``: its default).
    A label contradicts the table when the table gave the labelled outcome less than ``low``
    while another outcome had at least ``high``. ``mode=None`` resumes the stored mode
    (plan when there is none); ``blind`` hides predictions until the label is recorded;
    ``guard`` holds the debounce (see :mod:`graspaff.tui.guard`).
    """

    def __init__(self, store: TrialStore, plan: Plan, *, operator: str = "",
                 table: Any = None, mode: str | None = None, low: float = 0.1,
                 high: float = 0.7, alpha: float = 1.0, latest: int = 8,
                 pool: Sequence[int] | None = None, network: str | None = None,
                 guard: KeyGuard | None = None, blind: bool = False, resume: bool = True,
                 station: Any = None):
        if mode is not None and mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        self.store, self.plan, self.schema = store, plan, store.schema
        self.operator, self.blind = operator, blind
        self.low, self.high, self.alpha, self.n_latest = low, high, alpha, latest
        self.table, self.pool, self.network = table, pool, network
        self.guard = guard or KeyGuard()
        self.station = station      # graspaff.tui.station.Station: lease, heartbeat, journal
        self.stations: list = []    # other stations of a shared store (refreshed by tick)
        self._beats = -1
        self._synced: tuple | None = None   # (reconnects, uploaded) at the last re-read
        self.goal = self.schema.variables[self.schema.goal_index]
        self.pending_note = ""
        self._note_for: tuple | None = None
        self.dropped_note = ""   # a pending note dropped by the last change of trial
        self.current: TrialSpec | None = None
        self.suggestion: Suggestion | None = None
        self._undo: list[int] = []
        self._redo: list[LabelRecord] = []
        self._deferrals: dict[int, int] = {}
        self._skipped: set[tuple[str, int]] = set()  # suggestion mode: skipped since last label
        self.left_unlabelled: list[Unlabelled] = []   # announced, replaced before a label
        self.tally = Tally()                          # what this session did (the summary)
        # Catalog features win over what a store row once recorded under the same name.
        self._features = dict(store.objects())
        self._features.update({o.name: o.features for o in self.schema.catalog})
        self.counts = LabelCounts(self.schema)
        self._load_counts()
        saved = store.load_plan_state(plan.id, station=self._state_key) if resume else None
        self.mode = mode or (saved or {}).get("mode", "plan")
        if self.mode not in MODES:
            self.mode = "plan"
        self.resumed = bool(saved) and self._restore(saved)
        if not self.resumed:
            self._set_current(self._choose(), "start")
        self.guard.changed("resumed" if self.resumed else "start")

    # --- reading the store (once) and keeping it current ----------------------------------
    def _load_counts(self) -> None:
        """Done items, counts and the latest labels: one pass over the store at start-up."""
        self.done = self.plan.done_items(self.store)
        self.counts.load(self.store)
        self.refresh_latest()

    def refresh_latest(self) -> None:
        """Re-read the newest :attr:`n_latest` labels (a ``LIMIT`` read, not the whole store)."""
        if self.station is not None and self.station.offline:
            return  # the database is away: the list waits for it
        g = self.schema.goal_index
        try:
            rows = self.store.latest_labels(self.n_latest)
        except StoreUnavailable:
            return
        self.latest = [LabelRow(r.trial.trial_id, r.trial.object, self.action_of(r.trial.codes),
                                r.trial.codes[g], r.trial.note, r.trial.operator, r.warning)
                       for r in rows]

    def refresh(self) -> None:
        """Re-read everything from the store (another tool wrote to it; not per label)."""
        self._load_counts()

    def action_of(self, codes: Sequence[int]) -> int:
        """Action index of a trial's 0-based codes."""
        return self.counts.action_of(codes)

    @property
    def progress(self) -> Progress:
        return self.plan.progress(self.done)

    def count_matrix(self) -> tuple[list[str], list[list[int]]]:
        """Objects (plan order, then others in the store) × actions: effective label counts."""
        objs, m = self.outcome_matrix()
        return objs, [[sum(cell) for cell in row] for row in m]

    def outcome_matrix(self) -> tuple[list[str], list[list[tuple[int, ...]]]]:
        """Objects × actions × goal states: effective label counts split by outcome."""
        return self.counts.outcome_matrix([it.object for it in self.plan.items])

    def outcome_counts(self, obj: str, action: int) -> tuple[int, ...]:
        """Effective labels of (object, action) per goal state."""
        return self.counts.outcome_counts(obj, action)

    def outcome_totals(self) -> tuple[int, ...]:
        """Effective labels per goal state, over the whole store."""
        return self.counts.outcome_totals()

    # --- choosing the trial (pure) and making it current --------------------------------------
    def _spec_for(self, item: PlanItem, source: str = "plan", reason: str = "") -> TrialSpec:
        return TrialSpec(item.object, self._features[item.object], item.action_index, item.id,
                         source, reason or f"plan item {item.position + 1} of {len(self.plan.items)}")

    def candidates(self) -> list[Candidate]:
        """Plan objects × all actions (suggestion mode picks among these)."""
        objs = dict.fromkeys(it.object for it in self.plan.items)
        return [Candidate(o, self._features[o], a) for o in objs
                for a in range(self.schema.n_actions())]

    def _choose(self) -> TrialSpec | None:
        """The trial the mode asks for next; changes nothing but :attr:`suggestion`."""
        if self.mode == "suggest":
            cands = [c for c in self.candidates() if (c.object, c.action) not in self._skipped]
            describe = lambda c: self.action_text(c.action)   # noqa: E731
            # the table's stored choice (the same as NEXT and follow) when it has one
            self.suggestion = suggest_from_table(self.schema, self.table, self.network,
                                                 self.candidates(), counts=self.counts.cells,
                                                 skip=self._skipped, describe=describe)
            if self.suggestion is None:
                ranked = suggest(self.schema, (), cands or self.candidates(),
                                 counts=self.counts.cells, alpha=self.alpha, pool=self.pool,
                                 describe=describe)
                self.suggestion = ranked[0] if ranked else None
            if self.suggestion is None:
                return None
            c = self.suggestion.candidate
            item = self.plan.pending_item_for(c.object, c.action, self.done)
            return TrialSpec(c.object, c.features, c.action, item.id if item else None,
                             "suggest", self.suggestion.reason)
        cur = self.current.object if self.current else None
        item = self.plan.next_item(self.done, deferrals=self._deferrals, current_object=cur)
        if item is not None and self._shared:  # the first item no other station holds
            iid = None
            for fresh in (False, True):
                if fresh:  # maybe the others labelled all we knew of: look again
                    self._refresh_done()
                prefs = self.plan.preference(self.done, deferrals=self._deferrals,
                                             current_object=cur)
                iid = self.station.take_item(self.plan.id, [p.id for p in prefs])
                if iid is not None or self.station.offline or not prefs:
                    break
            item = None if iid is None else self.plan.item(iid)
        return None if item is None else self._spec_for(item)

    def _set_current(self, spec: TrialSpec | None, why: str, at: float | None = None) -> None:
        """Make ``spec`` current; a different trial starts the debounce and drops a note."""
        old = self.current
        self.current = spec
        if (old.key if old else None) != (spec.key if spec else None):
            self.guard.changed(why, at)
            if self.pending_note and self._note_for != (spec.key if spec else None):
                self.dropped_note = self.pending_note
                self.pending_note, self._note_for = "", None

    def advance(self) -> TrialSpec | None:
        """Choose the current trial from the plan or the suggestion, by mode."""
        self._set_current(self._choose(), "next trial")
        return self.current

    # --- plan state (the resume point) ---------------------------------------------------------
    def set_mode(self, mode: str) -> TrialSpec | None:
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        self.mode = mode
        self._set_current(self._choose(), f"mode: {mode}")
        self._save()
        self.guard.changed(f"mode: {mode}")
        return self.current

    def toggle_mode(self) -> TrialSpec | None:
        return self.set_mode("suggest" if self.mode == "plan" else "plan")

    def follow(self, obj: str | None, features: Sequence[int | None] | None, action: int,
               reason: str = "announced by the robot") -> TrialSpec:
        """Make (object, action) the current trial (the robot said it is running it).

        ``obj`` is a catalog name or ``None``; ``features`` (0-based) identify the object when
        no name is given — a catalog object with exactly these features lends its name.
        Raises :class:`StoreError` saying why an announcement cannot be followed.
        """
        if obj is not None and obj not in self._features:
            raise StoreError(f"announced object {obj!r} is not in the catalog")
        if obj is None:
            feats = tuple(features or ())
            if len(feats) != len(self.schema.object_vars) or any(c is None for c in feats):
                raise StoreError(f"announced features {feats} do not name one object (every "
                                 f"feature must be known to label a trial)")
            match = [o for o, f in self._features.items() if tuple(f) == feats]
            if not match:
                raise StoreError(f"announced features {feats} match no catalog object")
            obj = match[0]
        feats = tuple(self._features[obj])
        if not 0 <= action < self.schema.n_actions():
            raise StoreError(f"announced action {action} out of range 0..{self.schema.n_actions() - 1}")
        item = self.plan.pending_item_for(obj, action, self.done)
        new = TrialSpec(obj, feats, action, item.id if item else None, "robot", reason)
        old = self.current
        if old is not None and old.source == "robot" and old.key != new.key:
            # The robot moved on before anyone labelled what it announced: say so, keep it.
            self.left_unlabelled.append(Unlabelled(old, self.trial_text(old), self.trial_text(new),
                                                    new.key))
        self._set_current(new, "robot announcement")
        self._save()
        return self.current

    # --- predictions -------------------------------------------------------------------------
    # --- writing -------------------------------------------------------------------------------
    def _codes(self, spec: TrialSpec, state: int) -> tuple[int, ...]:
        codes = [0] * self.schema.n
        for i, f in zip(self.schema.object_vars, spec.features):
            codes[i] = f
        for i, a in zip(self.schema.action_vars, action_codes(self.schema, spec.action)):
            codes[i] = a
        codes[self.schema.goal_index] = state
        return tuple(codes)

    def _write_label(self, spec: TrialSpec, codes: tuple[int, ...], note: str,
                     warning: str | None) -> tuple[int, int | None]:
        """Record a label and the plan state after it in one transaction; (id, plan item)."""
        item = spec.plan_item if spec.plan_item is not None and spec.plan_item not in self.done \
            else None
        if item is None:
            found = self.plan.pending_item_for(spec.object, spec.action, self.done)
            item = found.id if found else None
        if (item is not None and self._shared and self.station.offline
                and item not in self.station.held):
            # offline, a label links only an item this station holds (a suggestion or an
            # announced trial may name one another station holds): recorded, not linked
            item = None
        # The state after the label is chosen first, so that both commit together; on a
        # failed write the in-memory bookkeeping is put back as it was.
        saved = (dict(self._deferrals), set(self._skipped), self.suggestion)
        if item is not None:
            self.done[item] = 0
            self._deferrals.pop(item, None)
        self._skipped.clear()
        self.counts.add(spec.object, codes, +1)
        try:
            # A shared store leases the next item only once this label holds its own.
            nxt = None if self._shared else self._choose()
            state = None if self._shared else (self.plan.id, self.state(nxt, use_current=False))
            if self.station is not None:
                tid, linked = self.station.record(codes, object=spec.object,
                                                  operator=self.operator, note=note,
                                                  plan_item=item, warning=warning,
                                                  plan_state=state)
            else:
                tid = self.store.add_label(codes, object=spec.object, operator=self.operator,
                                           note=note, plan_item=item, warning=warning,
                                           plan_state=state)
                linked = item
        except BaseException:
            self.counts.add(spec.object, codes, -1)
            if item is not None:
                del self.done[item]
            self._deferrals, self._skipped, self.suggestion = saved
            raise
        if linked != item:  # another station labelled the item first: recorded, unlinked
            self.done.pop(item, None)
            item = linked
        if item is not None:
            self.done[item] = tid
        if self._shared:
            nxt = self._choose()
        self.current = nxt  # the label's own debounce covers the change
        if self._shared:
            self._save()
        self.refresh_latest()
        return tid, item

    def label(self, state: int, *, at: float | None = None) -> Recorded:
        """Record the current trial with goal state ``state`` (0-based); committed on return.

        No debounce here (:meth:`refuse_key` is the screen's check before calling this)."""
        spec = self.current
        if spec is None:
            raise StoreError("nothing to label: " + self.idle_text().split(". Press")[0].lower())
        if not 0 <= state < self.goal.card:
            raise StoreError(f"{self.goal.name}: state {state} out of range 0..{self.goal.card - 1}")
        pred = self.prediction(spec)
        warning = self.contradiction(spec, state, pred)
        note = self.pending_note if self._note_for in (None, spec.key) else ""
        tid, item = self._write_label(spec, self._codes(spec, state), note, warning)
        self.pending_note, self._note_for = "", None
        self._undo.append(tid)
        self._redo.clear()
        self.tally.recorded.append(tid)
        self.guard.changed(f"recorded #{tid}", at)
        return Recorded(tid, spec.object, spec.action, state, note, item, warning, pred)

    def refuse_key(self, at: float | None = None, key: str = "1") -> str | None:
        """Why label key ``key`` pressed at monotonic time ``at`` is not recorded, or ``None``
        (the guard's rules: :meth:`KeyGuard.check`)."""
        if self.current is None:
            if self.station is not None and (self.station.waiting or (
                    self._shared and not self.progress.complete)):
                return "nothing to label: " + self.idle_text()
            return "nothing to label: the plan is complete (m: suggestions)"
        return self.guard.check(key, at)

    def not_executed(self) -> TrialSpec | None:
        """The robot could not run the current trial: no label; defer it and move on."""
        spec = self.current
        if spec is None:
            return None
        if spec.plan_item is not None:
            self._deferrals[spec.plan_item] = self._deferrals.get(spec.plan_item, 0) + 1
        self._skipped.add((spec.object, spec.action))
        self._set_current(self._choose(), f"not executed: {self.trial_text(spec)}")
        self._save()
        self.tally.skipped += 1
        self.guard.changed(f"not executed: {self.trial_text(spec)}")
        return self.current

    # --- undo / redo -----------------------------------------------------------------------------

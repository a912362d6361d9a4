"""The trial plan: which object and action the operator should try next, and how far along we are.

A plan covers the chosen objects × every action of the schema, each (object, action) pair
repeated between ``reps_min`` and ``reps_max`` times (drawn per pair, seeded). Items are
grouped by object so the operator swaps objects rarely; within an object the repetitions
come in *rounds* — every action once, shuffled, then every action still owed a repetition,
shuffled again — so a session cut short still has every action tried on every object it
reached (a plain shuffle of all repetitions could leave an action untried for 20 trials).

The plan lives in the trial store (tables ``plans`` and ``plan_items``), so it survives
restarts; opening the store again resumes the active plan. An item is *done* when an
effective trial (not retracted) references it through ``trials.plan_item``; undoing a label
therefore makes its item pending again without any bookkeeping of its own.

"Not executed" (a robot fault) writes no label: the session counts deferrals, keeps them in
the store's plan state (with the mode and the trial on screen, see
:meth:`graspaff.tui.session.Session.state`) and :meth:`Plan.next_item` orders by them.
Plain Python, no Textual.
"""

from __future__ import annotations

import json
import random
from dataclasses import dataclass, field
from typing import Mapping, Sequence

from graspaff.schema import Schema, iter_points
from graspaff.store import TrialStore
from graspaff.tui.errors import PlanError

__all__ = ["Plan", "PlanItem", "PlanSettings", "Progress", "action_codes", "action_index",
           "generate_items"]

#: An item skipped this many times stops holding its object's group; it waits until the
#: rest of the plan is done (so a persistent robot fault does not block the session).
MAX_DEFERRALS_IN_GROUP = 1


def action_index(schema: Schema, codes: Sequence[int]) -> int:
    """Mixed-radix index of 0-based action codes (action variables in schema order)."""
    idx = 0
    for i, c in zip(schema.action_vars, codes):
        idx = idx * schema.variables[i].card + int(c)
    return idx


def action_codes(schema: Schema, index: int) -> tuple[int, ...]:
    """Inverse of :func:`action_index`."""
    out = []
    for i in reversed(schema.action_vars):
        card = schema.variables[i].card
        out.append(index % card)
        index //= card
    return tuple(reversed(out))


@dataclass(frozen=True)
class PlanSettings:
    """What a plan is made of. ``objects`` are catalog names, in the order they are visited."""

    objects: tuple[str, ...]
    reps_min: int = 3
    reps_max: int = 10
    seed: int = 0

    def validate(self, schema: Schema) -> None:
        """Raise :class:`PlanError` naming the bad setting and what is allowed."""
        names = [o.name for o in schema.catalog]
        if not self.objects:
            raise PlanError("a plan needs at least one object; allowed: " + ", ".join(names))
        for o in self.objects:
            if o not in names:
                import difflib
                hit = difflib.get_close_matches(o, names, n=1, cutoff=0.6)
                raise PlanError(f"--objects: unknown object {o!r}"
                                + (f"; did you mean {hit[0]!r}?" if hit else "")
                                + f"; allowed: the catalog of schema {schema.name!r}: "
                                f"{', '.join(names)}")
        if len(set(self.objects)) != len(self.objects):
            dup = next(o for o in self.objects if self.objects.count(o) > 1)
            raise PlanError(f"--objects: {dup!r} is listed twice; list each object once")
        if not (1 <= self.reps_min <= self.reps_max):
            raise PlanError(f"repetitions: --reps-min {self.reps_min} / --reps-max "
                            f"{self.reps_max}; allowed: 1 <= reps-min <= reps-max")
        if self.reps_max > 1000:
            raise PlanError(f"--reps-max {self.reps_max} is too large; allowed: up to 1000")

    def to_json(self) -> str:
        return json.dumps({"objects": list(self.objects), "reps_min": self.reps_min,
                           "reps_max": self.reps_max, "seed": self.seed}, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "PlanSettings":
        d = json.loads(text)
        return cls(objects=tuple(d["objects"]), reps_min=int(d["reps_min"]),
                   reps_max=int(d["reps_max"]), seed=int(d["seed"]))


def generate_items(schema: Schema, settings: PlanSettings) -> list[tuple[str, tuple[int, ...]]]:
    """The plan's (object, action codes) sequence. Deterministic in ``settings`` (seeded).

    Draw order (part of the contract: same settings → same plan): for each object in
    order, one ``randint`` per action in index order, then one ``shuffle`` per round.
    """
    settings.validate(schema)
    rng = random.Random(settings.seed)
    actions = list(iter_points(schema.variables[i].card for i in schema.action_vars))
    out: list[tuple[str, tuple[int, ...]]] = []
    for obj in settings.objects:
        reps = [rng.randint(settings.reps_min, settings.reps_max) for _ in actions]
        for r in range(max(reps)):
            rnd = [a for a, n in zip(actions, reps) if n > r]
            rng.shuffle(rnd)
            out.extend((obj, a) for a in rnd)
    return out


@dataclass(frozen=True)
class PlanItem:
    """One planned trial: ``action`` holds 0-based codes of the action variables."""

    id: int
    position: int
    object: str
    action: tuple[int, ...]
    action_index: int


@dataclass(frozen=True)
class Progress:
    """Done / planned overall and per object (objects in plan order)."""

    done: int
    planned: int
    per_object: Mapping[str, tuple[int, int]] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        return self.done >= self.planned


class Plan:
    """A plan stored in a trial store. Build with :meth:`create`, :meth:`active` or :meth:`load`."""

    def __init__(self, plan_id: int, created_at: str, settings: PlanSettings,
                 items: Sequence[PlanItem], schema: Schema):
        self.id = plan_id
        self.created_at = created_at
        self.settings = settings
        self.items = tuple(items)
        self.schema = schema
        self._by_id = {it.id: it for it in self.items}
        first: dict[str, int] = {}
        for it in self.items:
            first.setdefault(it.object, it.position)
        self._group_rank = first  # object → position of its first item (plan order of groups)

    # --- persistence -----------------------------------------------------------------------
    @classmethod
    def create(cls, store: TrialStore, settings: PlanSettings) -> "Plan":
        """Generate a plan, store it as the active one (older plans become inactive)."""
        items = generate_items(store.schema, settings)
        names = [store.schema.names[i] for i in store.schema.action_vars]
        pid = store.create_plan(settings.seed, settings.to_json(),
                                [(obj, json.dumps({n: c + 1 for n, c in zip(names, a)}))
                                 for obj, a in items])
        return cls.load(store, pid)

    @classmethod
    def active(cls, store: TrialStore) -> "Plan | None":
        """The store's active plan (the newest if several are flagged), or ``None``."""
        pid = store.active_plan_id()
        return None if pid is None else cls.load(store, pid)

    @classmethod
    def load(cls, store: TrialStore, plan_id: int) -> "Plan":
        """Read plan ``plan_id`` and its items back from the store."""
        schema = store.schema
        row = store.plan_row(plan_id)
        if row is None:
            raise PlanError(f"{store.path}: no plan with id {plan_id}")
        settings = PlanSettings.from_json(row[1])
        names = [schema.names[i] for i in schema.action_vars]
        items = []
        for iid, pos, obj, action in store.plan_items(plan_id):
            d = json.loads(action)
            try:
                codes = tuple(int(d[n]) - 1 for n in names)
            except KeyError as exc:
                raise PlanError(f"{store.path}: plan item {iid} lacks action variable "
                                f"{exc.args[0]!r}") from None
            items.append(PlanItem(int(iid), int(pos), obj, codes, action_index(schema, codes)))
        return cls(plan_id, row[0], settings, items, schema)

    # --- state derived from the store -------------------------------------------------------
    def done_items(self, store: TrialStore) -> dict[int, int]:
        """Done items: item id → id of the effective trial that labels it (the latest)."""
        return store.done_items(self.id)

    def progress(self, done: Mapping[int, int] | set[int]) -> Progress:
        """Counts of done and planned items, overall and per object."""
        per: dict[str, list[int]] = {}
        for it in self.items:
            c = per.setdefault(it.object, [0, 0])
            c[1] += 1
            c[0] += it.id in done
        return Progress(done=sum(c[0] for c in per.values()), planned=len(self.items),
                        per_object={o: (c[0], c[1]) for o, c in per.items()})

    def item(self, item_id: int) -> PlanItem:
        return self._by_id[item_id]

    def has_item(self, item_id: int | None) -> bool:
        """Whether ``item_id`` is an item of this plan (a label may link an older plan's)."""
        return item_id in self._by_id

    def pending_item_for(self, obj: str, action: int, done: Mapping[int, int] | set[int]
                         ) -> PlanItem | None:
        """The first pending item for (object, action index), to link a label made off-plan."""
        for it in self.items:
            if it.object == obj and it.action_index == action and it.id not in done:
                return it
        return None

    def next_item(self, done: Mapping[int, int] | set[int], *,
                  deferrals: Mapping[int, int] | None = None,
                  current_object: str | None = None) -> PlanItem | None:
        """The next pending item, or ``None`` when the plan is complete.

        The current object's group keeps going while it has pending items skipped at most
        :data:`MAX_DEFERRALS_IN_GROUP` times; inside it, never-skipped items come first and a
        skipped ("not executed") item comes back after them. Then the next group in plan
        order. Items skipped more often wait until nothing else is pending.
        """
        deferrals = deferrals or {}
        pending = [it for it in self.items if it.id not in done]
        if not pending:
            return None

        def key(it: PlanItem) -> tuple[int, int]:
            return (deferrals.get(it.id, 0), it.position)

        live = [it for it in pending if deferrals.get(it.id, 0) <= MAX_DEFERRALS_IN_GROUP]
        if not live:
            return min(pending, key=key)
        objects_live = {it.object for it in live}
        if current_object not in objects_live:
            current_object = min(objects_live, key=lambda o: self._group_rank[o])
        return min((it for it in live if it.object == current_object), key=key)

    def preference(self, done: Mapping[int, int] | set[int], *,
                   deferrals: Mapping[int, int] | None = None,
                   current_object: str | None = None, limit: int = 64) -> list[PlanItem]:
        """Pending items best first: :meth:`next_item`'s choice, then the current object's
        group, then the other groups in plan order (fewest deferrals, then position).

        A station leases the first of these that no other station holds, so stations
        sharing a plan spread over it in the order one station would have followed."""
        deferrals = deferrals or {}
        first = self.next_item(done, deferrals=deferrals, current_object=current_object)
        if first is None:
            return []
        cur = first.object

        def key(it: PlanItem) -> tuple:
            d = deferrals.get(it.id, 0)
            return (d > MAX_DEFERRALS_IN_GROUP, it.object != cur, self._group_rank[it.object],
                    d, it.position)

        rest = sorted((it for it in self.items if it.id not in done and it.id != first.id), key=key)
        return [first, *rest[:max(0, limit - 1)]]

"""The store's side of trial plans: the rows of ``plans`` and ``plan_items`` and which
items are done. The plan's logic (generation, order) is :mod:`graspaff.tui.plan`."""

from __future__ import annotations

from typing import Sequence

from graspaff.store.records import EFFECTIVE, utc_now

__all__ = ["PlansMixin"]


class PlansMixin:
    """Plan rows: create, find the active one, read items, done items."""

    def create_plan(self, seed: int, settings_json: str,
                    items: Sequence[tuple[str, str]]) -> int:
        """Store a plan of ``items`` (object, action JSON) as the active one (older plans
        become inactive), in one transaction; returns its id."""
        with self._tx():
            self._db.execute("UPDATE plans SET active = 0 WHERE active != 0")
            pid = self._db.insert("INSERT INTO plans (created_at, seed, settings, active) "
                                  "VALUES (?, ?, ?, 1)", (utc_now(), int(seed), settings_json))
            self._db.executemany(
                "INSERT INTO plan_items (plan, position, object, action) VALUES (?, ?, ?, ?)",
                [(pid, k, obj, action) for k, (obj, action) in enumerate(items)])
        return int(pid)

    def active_plan_id(self) -> int | None:
        """The active plan (the newest if several are flagged), or ``None``."""
        row = self._db.execute(
            "SELECT id FROM plans WHERE active != 0 ORDER BY id DESC LIMIT 1").fetchone()
        return None if row is None else int(row[0])

    def plan_row(self, plan_id: int) -> tuple[str, str] | None:
        """(created_at, settings JSON) of plan ``plan_id``, or ``None``."""
        row = self._db.execute("SELECT created_at, settings FROM plans WHERE id = ?",
                               (plan_id,)).fetchone()
        return None if row is None else (row[0], row[1])

    def plan_items(self, plan_id: int) -> list[tuple[int, int, str, str]]:
        """(id, position, object, action JSON) of the plan's items, in position order."""
        return [(int(i), int(p), o, a) for i, p, o, a in self._db.execute(
            "SELECT id, position, object, action FROM plan_items WHERE plan = ? "
            "ORDER BY position", (plan_id,))]

    def done_items(self, plan_id: int) -> dict[int, int]:
        """Done items of a plan: item id → id of the effective trial that labels it (the latest)."""
        rows = self._db.execute(
            "SELECT t.plan_item, MAX(t.id) FROM trials t JOIN plan_items p ON t.plan_item = p.id "
            f"WHERE p.plan = ? AND {EFFECTIVE} GROUP BY t.plan_item", (plan_id,))
        return {int(i): int(t) for i, t in rows}

    def plan_item_labels(self, plan_id: int) -> dict[int, int]:
        """Item id → number of effective labels linking it (more than 1 is a double label)."""
        rows = self._db.execute(
            "SELECT t.plan_item, COUNT(*) FROM trials t JOIN plan_items p ON t.plan_item = p.id "
            f"WHERE p.plan = ? AND {EFFECTIVE} GROUP BY t.plan_item", (plan_id,))
        return {int(i): int(n) for i, n in rows}

"""The raw lookups of a loaded table (private; :class:`~graspaff.runtime.table.lookup.Table`
inherits these methods): the protocol's hot path, arguments are extended indices.

Why apart from ``lookup``: these methods document the raw API, but what gets called is a
function generated per table (``_locate.raw_lookup``) that the table binds on the instance,
so a call is a plain function call. What runs here is their shared refusal (``_range``) and,
where some networks lack an optional block, ``interval_raw`` and ``next_raw``.

Standard library only.
"""

from __future__ import annotations

from graspaff.runtime.errors import QueryError, UnknownNetwork, ValueOutOfRange

__all__ = ["RawLookups"]


class RawLookups:
    """The raw methods of a table. The table sets ``networks``, the point counts,
    ``_has_interval`` / ``_has_next`` and, where some network lacks the block, the
    ``_interval`` / ``_next`` locators (one per network that has it)."""

    networks: tuple
    n_object_points: int
    n_action_points: int
    _has_interval: tuple
    _has_next: tuple

    def _range(self, obj_ext: int, action_ext: int | None, net: int) -> QueryError:
        if not (isinstance(net, int) and 0 <= net < len(self.networks)):
            return UnknownNetwork("no such network", field="network", value=net,
                                  allowed=f"0..{len(self.networks) - 1}")
        if not (isinstance(obj_ext, int) and 0 <= obj_ext < self.n_object_points):
            return ValueOutOfRange("object index out of range", field="object", value=obj_ext,
                                   allowed=f"0..{self.n_object_points - 1}")
        return ValueOutOfRange("action index out of range", field="action", value=action_ext,
                               allowed=f"0..{self.n_action_points - 1}")

    # The six methods below document the raw API; __init__ replaces each on the instance by
    # a function generated for this table (runtime/table/_locate.py), which is what gets called.
    def stability_raw(self, obj_ext: int, action_ext: int, net: int) -> tuple[int, ...]:
        """Fixed-point ``P(goal | o, a)`` row (sums to ``scale``)."""
        return self.__dict__["stability_raw"](obj_ext, action_ext, net)

    def support_raw(self, obj_ext: int, action_ext: int, net: int) -> int:
        """Training trials behind the answer at ``(obj_ext, action_ext)``."""
        return self.__dict__["support_raw"](obj_ext, action_ext, net)

    def pda_raw(self, obj_ext: int, net: int) -> tuple[int, ...]:
        """Fixed-point PDA over the known actions (sums to ``scale``)."""
        return self.__dict__["pda_raw"](obj_ext, net)

    def pea_raw(self, obj_ext: int, net: int) -> tuple[int, ...]:
        """Fixed-point ``P(a | o, goal state)`` over the known actions."""
        return self.__dict__["pea_raw"](obj_ext, net)

    def best_raw(self, obj_ext: int, net: int) -> tuple[int, int]:
        """``(action index, fixed-point PDA)`` of the best action (lowest index on ties)."""
        return self.__dict__["best_raw"](obj_ext, net)

    def pea_best_raw(self, obj_ext: int, net: int) -> tuple[int, int]:
        """``(action index, fixed-point P(a | o, goal))`` of PEA's action."""
        return self.__dict__["pea_best_raw"](obj_ext, net)

    def interval_raw(self, obj_ext: int, action_ext: int, net: int) -> tuple[int, int]:
        """Fixed-point ``(lo, hi)`` credible interval of ``P(goal state | o, a)``; replaced on
        the instance when every network stores intervals."""
        net_ok = isinstance(net, int) and 0 <= net < len(self.networks)
        if net_ok and not self._has_interval[net]:
            raise QueryError("this network stores no credible intervals (built before format 2 "
                             "or with --no-intervals)", field="network", value=net,
                             allowed=", ".join(n for n, h in zip(self.networks, self._has_interval) if h)
                             or "none in this table")
        k = sum(self._has_interval[:net]) if net_ok else net
        if (net_ok and type(obj_ext) is int and type(action_ext) is int
                and 0 <= obj_ext < self.n_object_points and 0 <= action_ext < self.n_action_points):
            return self._interval[k](obj_ext, action_ext)
        raise self._range(obj_ext, action_ext, net)

    def next_raw(self, obj_ext: int, net: int) -> tuple[int, ...]:
        """The stored next-trial row at ``obj_ext``: per mode (exploit, explore, mix)
        ``action, score, gain, reason`` (:data:`~graspaff.runtime.table.format.NEXT_ROW`
        values); replaced on the instance when every network stores one."""
        net_ok = isinstance(net, int) and 0 <= net < len(self.networks)
        if net_ok and not self._has_next[net]:
            raise QueryError("this network stores no next-trial choice (built with "
                             "--no-next-trial or before it existed)", field="network", value=net,
                             allowed=", ".join(n for n, h in zip(self.networks, self._has_next) if h)
                             or "none in this table")
        if net_ok and type(obj_ext) is int and 0 <= obj_ext < self.n_object_points:
            return self._next[sum(self._has_next[:net])](obj_ext)
        raise self._range(obj_ext, None, net)

    @property
    def has_next(self) -> bool:
        """True when every network stores the next-trial choice (the NEXT message)."""
        return all(self._has_next)

    @property
    def has_intervals(self) -> bool:
        """True when every network stores credible intervals."""
        return all(self._has_interval)

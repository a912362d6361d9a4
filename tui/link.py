"""Following the robot: the controller announces the trial it executes, the UI moves to it.

The controller sends the protocol's ANNOUNCE message (in ``grasp.dbc``; a catalog id or
feature codes, and the action's codes) on the CAN bus or as a UDP datagram
``[0x05][8-byte payload]``, or writes ``OBJECT ACTION`` Bottles to a YARP port
(``--follow-yarp``, docs/yarp.md). :func:`make_follower` opens the link *before* the UI starts —
so a port in use or a missing CAN interface is a one-line error, not a dead worker — and
returns the callable the app runs in a thread worker. Plain Python, no Textual; python-can
is imported only for ``--follow-can``.
"""

from __future__ import annotations

from typing import Callable

from graspaff.schema import Schema
from graspaff.tui.errors import LinkError
from graspaff.runtime.protocol.codec import (ANNOUNCE, DEFAULT_BASE_ID, Layout, ProtocolError,
                                             decode_request)
from graspaff.runtime.transport.announce import AnnounceListener, object_of

__all__ = ["Follower", "announced_reason", "make_follower", "parse_can", "parse_udp"]

POLL = 0.2  # seconds between checks of the stop flag


def parse_udp(text: str) -> tuple[str, int]:
    """``PORT`` or ``HOST:PORT`` (host default 127.0.0.1: the link stays on loopback)."""
    host, _, port = text.rpartition(":")
    host = host.strip("[]") or "127.0.0.1"
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise LinkError(f"--follow-udp {text!r}: allowed PORT or HOST:PORT with PORT 0..65535")
    return host, int(port)


def parse_can(text: str) -> tuple[str, str]:
    """``INTERFACE:CHANNEL`` as python-can names them (``socketcan:can0``, ``virtual:0``)."""
    iface, sep, channel = text.partition(":")
    if not sep or not iface or not channel:
        raise LinkError(f"--follow-can {text!r}: allowed INTERFACE:CHANNEL, e.g. socketcan:can0")
    return iface, channel


def _reporting(listener_cls):
    """The runtime's listener, plus a note of every announcement frame it cannot decode
    (what arrived, why refused): the operator must see those, not lose them silently."""

    class ReportingListener(listener_cls):
        def __init__(self, *args, **kw):
            super().__init__(*args, **kw)
            self.rejections: list[str] = []

        def _decode(self, payload: bytes):
            try:
                return decode_request(ANNOUNCE, payload, self.layout)
            except ProtocolError as exc:
                self.rejections.append(f"frame {payload.hex(' ')}: {exc}")
            return super()._decode(payload)  # counts it as invalid, as before
    return ReportingListener


_WHY = {"never_tried": "never tried yet", "best_known": "its best known action",
        "uncertain": "its labels so far leave the most to learn",
        "learned": "little left to learn, so its best action"}


def announced_reason(ann) -> str:
    """The trial panel's line for an announcement: whether the robot chose the trial itself
    (by NEXT: mode and reason) or was told to run it."""
    choice = getattr(ann, "next_choice", None)
    if choice is None:
        return f"announced by the robot (seq {ann.seq})"
    mode, reason = choice
    return f"the robot chose it (NEXT, {mode}): {_WHY.get(reason, reason)} (seq {ann.seq})"


class Follower:
    """Runs an announcement listener until told to stop; ``address`` is the UDP address."""

    def __init__(self, listener, layout, bus=None):
        self.listener, self.layout, self._bus = listener, layout, bus
        self.address = listener.address

    def __call__(self, deliver: Callable[..., None], stopped: Callable[[], bool],
                 rejected: Callable[[str], None] | None = None) -> None:
        pending = getattr(self.listener, "rejections", [])
        try:
            while not stopped():
                ann = self.listener.receive(timeout=POLL)
                while pending:
                    text = pending.pop(0)
                    if rejected is not None:
                        rejected(text)
                if ann is None:
                    continue
                try:
                    name, feats = object_of(ann, self.layout)
                except (IndexError, KeyError, ValueError) as exc:
                    if rejected is not None:
                        rejected(f"announcement seq {ann.seq}: no such object ({exc})")
                    continue
                deliver(name, tuple(feats), self.layout.action_index(ann.action),
                        announced_reason(ann))
        finally:
            self.close()

    def close(self) -> None:
        self.listener.close()
        if self._bus is not None:
            self._bus.shutdown()
            self._bus = None


def make_follower(schema: Schema, *, udp: str | None = None, can: str | None = None,
                  base_id: int | None = None, yarp: str | None = None) -> Follower | None:
    """Open the robot link asked for on the command line; ``None`` when none is asked."""
    asked = [flag for flag, v in (("--follow-udp", udp), ("--follow-can", can),
                                  ("--follow-yarp", yarp)) if v is not None]
    if not asked:
        return None
    if len(asked) > 1:
        raise LinkError(f"give one of --follow-udp, --follow-can, --follow-yarp, not {' and '.join(asked)}")
    try:
        layout = Layout.from_schema(schema)
    except ValueError as exc:
        raise LinkError(f"schema {schema.name!r} does not fit the protocol's frames: {exc}") from None
    if yarp is not None:
        return _yarp_follower(yarp, layout)
    if udp is not None:
        host, port = parse_udp(udp)
        try:
            return Follower(_reporting(AnnounceListener).udp(port, host, layout=layout), layout)
        except OSError as exc:
            raise LinkError(f"--follow-udp {udp}: cannot listen on {host}:{port} "
                            f"({exc.strerror or exc})") from None
    iface, channel = parse_can(can)
    try:
        import can as pycan
    except ImportError:
        raise LinkError("--follow-can needs python-can: pip install 'graspaff[can]'") from None
    try:
        bus = pycan.Bus(interface=iface, channel=channel)
    except Exception as exc:  # noqa: BLE001 — python-can raises many kinds
        raise LinkError(f"--follow-can {can}: cannot open the bus ({exc})") from None
    listener = _reporting(AnnounceListener).can(bus, base_id=DEFAULT_BASE_ID if base_id is None else base_id,
                                    layout=layout)
    return Follower(listener, layout, bus)


def _yarp_follower(name: str, layout) -> Follower:
    """``--follow-yarp PORT``: a YARP input port registered with the name server (found as
    YARP finds it); the controller writes ``OBJECT ACTION`` Bottles to it."""
    from graspaff.runtime.transport.yarp.listener import YarpAnnounceListener   # lazy (start-up): only with --follow-yarp
    try:
        return Follower(YarpAnnounceListener(name, layout=layout), layout)
    except ValueError as exc:
        raise LinkError(str(exc).replace("--yarp", "--follow-yarp")) from None
    except OSError as exc:
        raise LinkError(f"--follow-yarp {name}: {exc.strerror or exc}") from None

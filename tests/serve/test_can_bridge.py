"""The CAN bridge on python-can's virtual bus: answers, filtering, errors, reconnects, reload."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import pytest

can = pytest.importorskip("can")

from graspaff.runtime.protocol import codec as P  # noqa: E402
from graspaff.runtime.transport.announce import AnnounceListener  # noqa: E402
from graspaff.runtime.transport.can_bridge import (  # noqa: E402
    BridgeCore, BridgeThread, BusFailed, CanBridge, CanClient, serve_bus)
from graspaff.runtime.protocol.codec import ErrorCode, Layout  # noqa: E402
from graspaff.schema import default_schema  # noqa: E402
from graspaff.runtime.protocol.responder import Responder  # noqa: E402

from proto_support import (  # noqa: E402
    replace_synthetic_table, synthetic_holder, synthetic_table, unique_channel, write_synthetic_table)

L = Layout.default()
BASE = 0x600


@pytest.fixture(scope="module")
def table():
    return synthetic_table(seed=1)


class Running:
    """serve_bus in a thread on a fresh virtual channel; a client bus on the same channel."""

    def __init__(self, source, *, base_id=BASE, **kw):
        self.channel = unique_channel()
        self.server_bus = can.Bus(interface="virtual", channel=self.channel)
        self.client_bus = can.Bus(interface="virtual", channel=self.channel)
        self.core = BridgeCore(Responder(source, **kw), base_id)
        self.serving = BridgeThread(self.server_bus, core=self.core, poll_interval=0.02).start()
        self.client = CanClient(self.client_bus, L, base_id=base_id, timeout=2.0)

    def close(self):
        assert self.serving.stop(5)
        self.server_bus.shutdown()
        self.client_bus.shutdown()


@pytest.fixture
def bridge(table):
    r = Running(table)
    yield r
    r.close()


def test_answers_equal_the_runtime_in_process(bridge, table):
    for name, feats in L.catalog:
        ans = bridge.client.ask(P.PdaRequest(seq=0, object_id=L.catalog_id(name)))
        assert ans.pda_values == table.pda_raw(table.object_index(name), table.default_network)
        for a in range(L.n_actions):
            s = bridge.client.ask(P.StabilityRequest(seq=0, features=feats, action=L.action_codes(a)))
            want = table.stability(name, a)
            assert s.responses[0].probs == want.raw
            assert bool(s.responses[0].flags & P.Status.NOVEL) == want.novel
        pea = bridge.client.ask(P.PeaRequest(seq=0, object_id=L.catalog_id(name), network=0)).responses[0]
        act, p = table.pea(name, network=0)
        assert pea.action == act and abs(pea.p - p) <= 0.5 / 65535
        best = bridge.client.ask(P.BestActionRequest(seq=0, features=feats)).responses[0]
        act, p = table.best_action(name)
        assert best.action == act and abs(best.p - p) <= 0.5 / 65535
    answer = bridge.client.ask(P.InfoRequest(seq=0))
    info, ident = answer.responses
    assert (info.format_version, info.n_networks, info.default_network, info.built_at) == (
        2, 2, 1, 1_750_000_000)
    assert ident.table_hex == table.checksum.hex()[:4]
    assert ident.schema_hex == default_schema().sha256()[:8] and ident.flags == 0


def test_unknown_features_marginalise(bridge, table):
    s = bridge.client.ask(P.StabilityRequest(seq=0, features=(None, 1, None, 2, None), action=(3, None)))
    r = s.responses[0]
    assert r.probs == table.stability([None, 1, None, 2, None], [3, None]).raw
    assert r.flags & P.Status.MARGINAL


def _recv_all(bus, seconds=0.3, *, expect: int | None = None):
    """Frames received within ``seconds`` (or until ``expect`` frames, waiting up to 10 s)."""
    out, end = [], time.monotonic() + (10 if expect else seconds)
    while (left := end - time.monotonic()) > 0 and (expect is None or len(out) < expect):
        m = bus.recv(timeout=left)
        if m is not None:
            out.append(m)
    return out


def _wait_for(cond, seconds=10.0):
    end = time.monotonic() + seconds
    while not cond() and time.monotonic() < end:
        time.sleep(0.01)
    return cond()


def test_frames_that_are_not_ours_get_no_answer(bridge):
    cb = bridge.client_bus
    for msg in [can.Message(arbitration_id=BASE - 1, data=bytes(8), is_extended_id=False),
                can.Message(arbitration_id=BASE + 0x10, data=bytes(8), is_extended_id=False),
                can.Message(arbitration_id=BASE + 0x1F, data=bytes(8), is_extended_id=False),
                can.Message(arbitration_id=BASE + 0x20, data=bytes(8), is_extended_id=False),
                can.Message(arbitration_id=BASE, data=bytes(8), is_extended_id=True),
                can.Message(arbitration_id=BASE + 4, is_remote_frame=True, dlc=8, is_extended_id=False)]:
        cb.send(msg)
    assert _wait_for(lambda: bridge.core.stats.received == 6)
    assert _recv_all(cb) == []
    assert bridge.core.stats.ignored == 6 and bridge.core.stats.answered == 0


def test_malformed_requests_in_range_are_refused_with_their_code(bridge):
    cb = bridge.client_bus
    cases = [(BASE + 0x00, bytes([9, 0xFF, 8])), (BASE + 0x09, bytes([10] + [0] * 7)),
             (BASE + 0x00, bytes.fromhex("0bffff0101020200")), (BASE + 0x01, bytes.fromhex("0c09ffffff0f0000")),
             (BASE + 0x02, bytes.fromhex("0dff40ffff0f0000")), (BASE + 0x04, b"")]
    want = [ErrorCode.BAD_LENGTH, ErrorCode.UNKNOWN_MESSAGE, ErrorCode.VALUE_OUT_OF_RANGE,
            ErrorCode.UNKNOWN_NETWORK, ErrorCode.UNKNOWN_OBJECT, ErrorCode.BAD_LENGTH]
    for cid, data in cases:
        cb.send(can.Message(arbitration_id=cid, data=data, is_extended_id=False))
    got = _recv_all(cb, expect=len(cases))
    assert [m.arbitration_id for m in got] == [BASE + 0x1F] * len(cases)
    assert _recv_all(cb, 0.1) == []
    errs = [P.decode_response(0x1F, bytes(m.data), L) for m in got]
    assert [e.code for e in errs] == want
    assert [e.seq for e in errs] == [9, 10, 11, 12, 13, 0]


def test_no_table_loaded_is_an_error_but_announcements_are_acknowledged():
    r = Running(None)
    try:
        a = r.client.ask(P.StabilityRequest(seq=0, object_id=1, action=(0, 0)))
        assert a.error.code is ErrorCode.NO_TABLE
        assert r.client.ask(P.InfoRequest(seq=0)).error.code is ErrorCode.NO_TABLE
        ack = r.client.ask(P.Announce(seq=0, object_id=1, action=(0, 0)))
        assert isinstance(ack.responses[0], P.AnnounceAck)
    finally:
        r.close()


def test_other_base_id_and_announcements_reach_listeners(table):
    seen = []
    r = Running(table, base_id=0x100, on_announce=seen.append)
    listen_bus = can.Bus(interface="virtual", channel=r.channel)
    try:
        listener = AnnounceListener.can(listen_bus, base_id=0x100)
        ack = r.client.ask(P.Announce(seq=0, object_id=L.catalog_id("dvd"), action=(0, 1)))
        assert isinstance(ack.responses[0], P.AnnounceAck)
        got = listener.receive(timeout=2.0)
        assert got is not None and listener.describe(got) == "dvd: large-power/up-down"
        assert seen and seen[0].object_id == L.catalog_id("dvd")
        # a default-base request is not ours any more
        r.client_bus.send(can.Message(arbitration_id=0x600, data=bytes(8), is_extended_id=False))
        assert all(m.arbitration_id != 0x61F for m in _recv_all(r.client_bus, 0.2))
    finally:
        listen_bus.shutdown()
        r.close()


class FlakyBus(can.BusABC):
    """A bus whose receive fails on the first ``fail`` calls (then delegates to a virtual bus)."""

    def __init__(self, channel, fail: int, **kw):
        self.inner = can.Bus(interface="virtual", channel=channel)
        self.fail = fail
        self.calls = 0
        super().__init__(channel=channel, **kw)

    def _recv_internal(self, timeout):
        self.calls += 1
        if self.calls <= self.fail:
            raise can.CanOperationError("simulated bus-off")
        return self.inner._recv_internal(timeout)

    def send(self, msg, timeout=None):
        self.inner.send(msg, timeout)

    def shutdown(self):
        self.inner.shutdown()
        super().shutdown()


def test_serve_bus_survives_receive_errors(table):
    ch = unique_channel()
    bus = FlakyBus(ch, fail=5)
    client_bus = can.Bus(interface="virtual", channel=ch)
    serving = BridgeThread(bus, table, poll_interval=0.02)
    try:
        with serving:
            a = CanClient(client_bus, L, timeout=3.0).ask(P.InfoRequest(seq=0))
            assert isinstance(a.responses[0], P.InfoResponse)
    finally:
        bus.shutdown()
        client_bus.shutdown()
    assert serving.stats.bus_errors == 5


def test_serve_bus_gives_up_after_consecutive_errors_when_asked(table):
    bus = FlakyBus(unique_channel(), fail=10**6)
    try:
        with pytest.raises(BusFailed):
            serve_bus(bus, table, poll_interval=0.01, max_consecutive_errors=3)
    finally:
        bus.shutdown()


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_bridge_thread_keeps_what_serve_bus_raised(table):
    bus = FlakyBus(unique_channel(), fail=10**6)
    try:
        serving = BridgeThread(bus, table, poll_interval=0.01, max_consecutive_errors=3).start()
        serving.thread.join(5)
        assert serving.stop(0) and serving.stop_event.is_set()
        assert isinstance(serving.error, BusFailed) and serving.stats is None
    finally:
        bus.shutdown()


def test_can_bridge_reconnects_after_a_failing_bus(table):
    ch = unique_channel()
    opened = []

    def factory():
        if not opened:
            opened.append("bad")
            return FlakyBus(ch, fail=10**6)
        if len(opened) == 1:
            opened.append("refused")
            raise can.CanInitializationError("device busy")
        opened.append("good")
        return can.Bus(interface="virtual", channel=ch)

    bridge = CanBridge(table, bus_factory=factory, backoff=(0.01, 0.05), max_consecutive_errors=3).start()
    client_bus = can.Bus(interface="virtual", channel=ch)
    try:
        deadline = time.monotonic() + 10
        while opened[-1:] != ["good"] and time.monotonic() < deadline:
            time.sleep(0.01)
        assert bridge.ready.wait(5)
        a = CanClient(client_bus, L, timeout=3.0).ask(P.PdaRequest(seq=0, object_id=0))
        assert len(a.responses) == 3
        assert bridge.stats.reconnects == 1 and opened == ["bad", "refused", "good"]
    finally:
        bridge.stop()
        client_bus.shutdown()


def test_hot_reload_changes_answers_and_generation(tmp_path):
    path = tmp_path / "t.msgpack"
    holder = synthetic_holder(path, seed=1)
    r = Running(holder)
    try:
        req = P.StabilityRequest(seq=0, object_id=3, action=(1, 0))
        first = r.client.ask(req).responses[0]
        assert replace_synthetic_table(holder, seed=2)
        second = r.client.ask(req).responses[0]
        assert second.generation == (first.generation + 1) % 16
        assert second.probs == holder.table.stability("bubbles", (1, 0)).raw != first.probs
        # a corrupt file is refused, the table keeps serving
        path.write_bytes(b"\x00garbage")
        assert not holder.maybe_reload()
        assert r.client.ask(req).responses[0].probs == second.probs
    finally:
        r.close()


def test_python_can_is_imported_lazily():
    code = ("import sys; import graspaff.runtime.transport.can_bridge, graspaff.runtime.transport.server, "
            "graspaff.runtime.transport.announce, graspaff.runtime.commands.cmd_serve, graspaff.runtime.commands.cmd_client; "
            "print('can' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "False", out.stderr


def test_serve_and_client_commands_on_the_virtual_bus(tmp_path, capsys):
    from graspaff.cli import main
    path = write_synthetic_table(tmp_path / "t.msgpack", seed=1)
    ch = unique_channel()
    rc = {}
    t = threading.Thread(target=lambda: rc.setdefault("serve", main(
        ["serve", "--table", str(path), "--can-interface", "virtual", "--can-channel", ch,
         "--tcp", "127.0.0.1:0", "--udp", "127.0.0.1:0",
         "--duration", "2", "--log-level", "WARNING", "--reload-interval", "0.2"])), daemon=True)
    t.start()
    try:
        deadline, printed = time.monotonic() + 5, ""
        while "CAN bridge" not in printed and time.monotonic() < deadline:
            printed += capsys.readouterr().out
            time.sleep(0.02)
        assert "virtual bus reaches this process only" in printed   # a client elsewhere: TCP/UDP
        import re
        udp = re.search(r"udp ([\d.]+):(\d+)", printed)
        assert main(["client", "--udp", f"{udp.group(1)}:{udp.group(2)}", "info"]) == 0
        assert "2 network(s)" in capsys.readouterr().out
        assert main(["client", "--can-interface", "virtual", "--can-channel", ch, "pda", "cube"]) == 0
        out = capsys.readouterr().out
        assert out.startswith("pda cube: large-power/rotate ")
        assert main(["client", "--can-interface", "virtual", "--can-channel", ch, "info"]) == 0
        assert "2 network(s)" in capsys.readouterr().out
    finally:
        t.join(10)
    assert rc["serve"] == 0


class BrokenTable:
    """A table whose stability lookup fails: the runtime's own failure, not the client's."""

    def __init__(self, table):
        self._t = table

    def __getattr__(self, name):
        return getattr(self._t, name)

    def stability_raw(self, *a):
        raise RuntimeError("disk on fire")


def test_runtime_failures_are_internal_errors_and_the_bridge_keeps_serving(table, monkeypatch, caplog):
    r = Running(BrokenTable(table))
    r.client.check_schema = False  # its INFO would be cached: the one below must be encoded
    try:
        a = r.client.ask(P.StabilityRequest(seq=0, object_id=1, action=(0, 0)))
        assert a.error.code is ErrorCode.INTERNAL
        assert "disk on fire" in caplog.text
        assert len(r.client.ask(P.PdaRequest(seq=0, object_id=1)).responses) == 3
        import graspaff.runtime.protocol.responder as R
        monkeypatch.setattr(R, "encode_response", lambda *a: 1 / 0)   # the responder itself fails
        a = r.client.ask(P.InfoRequest(seq=0))
        assert a.error.code is ErrorCode.INTERNAL and a.request.seq == a.error.seq
    finally:
        r.close()


def test_a_bus_that_cannot_be_configured_stops_the_bridge_with_the_reason(table):
    def factory():
        raise can.CanInterfaceNotImplementedError('Unknown interface type "nosuch"')

    bridge = CanBridge(table, bus_factory=factory, backoff=(0.01, 0.02)).start()
    bridge._thread.join(5)
    assert not bridge._thread.is_alive()
    assert "nosuch" in str(bridge.config_error) and not bridge.ready.is_set()


def test_serve_refuses_an_unknown_interface(capsys):
    from graspaff.cli import main
    assert main(["serve", "--can-interface", "nosuchthing", "--can-channel", "x", "--duration", "1",
                 "--log-level", "ERROR"]) == 2
    assert "cannot open the CAN bus" in capsys.readouterr().err

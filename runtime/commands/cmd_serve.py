"""``graspaff serve`` — serve a table over CAN and/or sockets, reloading it when it changes.

::

    graspaff serve --tcp 127.0.0.1:7600 --udp 127.0.0.1:7600
    graspaff serve --table my.msgpack --can-interface socketcan --can-channel can0 --can-bitrate 1000000
    graspaff serve --can        # python-can's own config file / environment picks the bus
    graspaff serve --yarp /graspaff   # YARP ports, registered with the YARP name server

Without a transport option it serves TCP on 127.0.0.1:7600. The table file is watched
(``--reload-interval``): a new, valid file is swapped in between two requests, a bad one is
refused and the old table keeps serving. Stops on Ctrl-C (exit 130), SIGTERM or after
``--duration`` seconds (exit 0).
"""

from __future__ import annotations

import argparse
import logging
import time

from graspaff.argtypes import CAN_BASE_ID, Number, Whole
from graspaff.runtime.commands.stopping import StopSignals


def configure(p: argparse.ArgumentParser) -> None:
    from graspaff.runtime.table.location import RULE
    p.add_argument("--table", metavar="FILE", help=f"compiled table (default: {RULE})")
    c = p.add_argument_group("CAN bridge")
    c.add_argument("--can-interface", help="python-can interface (virtual, socketcan, pcan, ...; "
                                           "default: none, no CAN bridge)")
    c.add_argument("--can-channel", help="python-can channel (can0, PCAN_USBBUS1, a virtual name; "
                                         "default: the interface's own)")
    c.add_argument("--can-bitrate", type=Whole(1), help="bit/s, e.g. 500000 (default: the bus's own)")
    c.add_argument("--can", action="store_true", help="bridge a bus from python-can's config/env")
    c.add_argument("--base-id", type=CAN_BASE_ID, default=0x600,
                   help="first of the 32 ids the protocol uses (default 0x600)")
    s = p.add_argument_group("socket server")
    s.add_argument("--tcp", metavar="HOST:PORT", help="TCP (binary frames; JSON lines too; "
                                                     "default 127.0.0.1:7600 when no transport is given)")
    s.add_argument("--udp", metavar="HOST:PORT", help="UDP, one frame per datagram (default: none)")
    s.add_argument("--max-connections", type=Whole(1), default=256,
                   help="TCP connections served at once (default 256)")
    s.add_argument("--max-per-peer", type=Whole(1), default=64,
                   help="TCP connections per client address (default 64)")
    s.add_argument("--connect-rate", type=Number(0), default=50.0,
                   help="new TCP connections per second per client address, in bursts of up to "
                        "64; beyond that they are reset at once (default 50; 0: no limit)")
    s.add_argument("--idle-timeout", type=Number(0, lo_open=True), default=60.0,
                   help="seconds without a complete frame before a connection is closed (default 60)")
    s.add_argument("--frame-timeout", type=Number(0, lo_open=True), default=2.0,
                   help="seconds a frame may take from its first byte to its last (default 2)")
    s.add_argument("--no-json", action="store_true", help="refuse JSON-lines connections")
    from graspaff.runtime.transport.yarp.launch import add_options as add_yarp_options
    add_yarp_options(p)
    f = p.add_argument_group("following a trial store (answers that improve with every label)")
    f.add_argument("--store", help="the trial store (.sqlite or postgresql:// URL) the table is kept current with (default: none; needed with --follow)")
    f.add_argument("--follow", action="store_true",
                   help="run 'graspaff follow' as a child process (needs the [compiler] extra; "
                        "this process stays numpy-free): each label refits the parameters and "
                        "the table is hot-reloaded; --table defaults to STORE with .msgpack (a "
                        "URL: the table location rule's user table); the follower is "
                        "supervised: restarted with backoff when it exits")
    f.add_argument("--structure-every", type=Whole(1), default=100, metavar="N",
                   help="with --follow: re-learn the structures every N labels (default 100)")
    p.add_argument("--reload-interval", type=Number(0), default=1.0,
                   help="seconds between checks of the table file (0: never reload; default 1)")
    p.add_argument("--allow-schema-change", action="store_true",
                   help="reload a table of another schema too (default: refuse it: clients "
                        "encode with the schema they checked at start-up)")
    p.add_argument("--duration", type=Number(0), help="stop after this many seconds (default: run until "
                                                  "Ctrl-C or SIGTERM)")
    # SUPPRESS: without it the subcommand's default would override the global --log-level.
    p.add_argument("--log-level", default=argparse.SUPPRESS, type=str.upper,
                   choices=("DEBUG", "INFO", "WARNING", "ERROR"),
                   help="log level (default INFO; same as the global --log-level)")


def run(args: argparse.Namespace) -> int:
    from graspaff.errors import InputError
    from graspaff.runtime.transport.client import parse_hostport
    from graspaff.runtime.protocol.dbc import check_base_id
    from graspaff.runtime.protocol.identity import protocol_problem
    from graspaff.runtime.table.reload import TableHolder
    from graspaff.runtime.transport.server import ServerConfig, ServerThread, SocketServer

    verbose = getattr(args, "verbose", 0) + getattr(args, "sub_verbose", 0)
    level = getattr(args, "log_level", None) or ("DEBUG" if verbose >= 2 else
                                                 "WARNING" if getattr(args, "quiet", False) else "INFO")
    logging.basicConfig(level=getattr(logging, level),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    logging.getLogger().setLevel(getattr(logging, level))  # also when the CLI set up logging
    log = logging.getLogger("graspaff.serve")
    try:
        check_base_id(args.base_id)
        tcp = parse_hostport(args.tcp) if args.tcp else None
        udp = parse_hostport(args.udp) if args.udp else None
    except ValueError as exc:
        raise InputError(str(exc)) from None
    use_can = bool(args.can or args.can_interface or args.can_channel)
    if not (use_can or tcp or udp or args.yarp):
        tcp = ("127.0.0.1", 7600)
    if tcp and udp and tcp[0] != udp[0]:
        raise InputError("--tcp and --udp must use the same host", value=f"{tcp[0]} / {udp[0]}")
    follower, later, listener, holder = None, False, None, None
    if args.follow or args.store:
        if tcp:   # bound first: every follower inherits it (supervise.py, cmd_follow)
            listener = _listen_early(tcp)
        follower, args.table, later, holder = _start_follower(args, listener)
        args.reload_interval = min(args.reload_interval, 0.02) if args.reload_interval > 0 else 0.02
    from graspaff.runtime.table.location import table_for_reading
    where = table_for_reading(args.table)
    path = str(where.path)
    if holder is None:   # a restarted server's table was loaded once, when it was checked
        holder = TableHolder(path)
    holder.log = logging.getLogger("graspaff.reload")
    holder.accept = None if args.allow_schema_change else _same_schema
    t = holder.table
    problem = protocol_problem(t)
    if problem:
        raise InputError(f"{where}: cannot serve this table over CAN or sockets: {problem}")
    log.info("serving %s: %s; schema %s", where, t, schema_of(t))
    if follower is not None:   # INFO says how stale the served table is (supervise.py)
        holder.follow_status = lambda: follower.status(holder.table)
    holder.on_swap = lambda new: log.info("reloaded %s: %s; schema %s%s", path, new, schema_of(new),
                                          _update_note(new))
    stop = StopSignals().install()
    bridge = server = yarp = None
    rc = 0
    try:
        if use_can:
            from graspaff.cli import require_extra
            require_extra("serve --can", "can")
            from graspaff.runtime.transport.can_bridge import CanBridge
            bridge = CanBridge(holder, interface=args.can_interface, channel=args.can_channel,
                               bitrate=args.can_bitrate, base_id=args.base_id).start()
            deadline = time.monotonic() + 5  # a bus that cannot be configured fails the command
            while not bridge.ready.is_set() and bridge.config_error is None and time.monotonic() < deadline:
                time.sleep(0.01)
            if bridge.config_error is not None:
                raise InputError(f"cannot open the CAN bus: {bridge.config_error}",
                                 value=bridge.kwargs or "python-can config")
        if tcp or udp:
            host = (tcp or udp)[0]
            cfg = ServerConfig(host=host, tcp_port=tcp[1] if tcp else None,
                               udp_port=udp[1] if udp else None,
                               max_connections=args.max_connections,
                               max_per_peer=args.max_per_peer, idle_timeout=args.idle_timeout,
                               connect_rate=args.connect_rate or None,
                               frame_timeout=args.frame_timeout, json_lines=not args.no_json)
            try:
                server = ServerThread(SocketServer(holder, cfg, logger=logging.getLogger("graspaff.server"),
                                                   listener=listener)).start()
            except OSError as exc:
                raise InputError(f"cannot listen: {exc.strerror or exc}", value=f"{tcp or udp}") from None
            s = server.server
            heard = [f"{kind} {a[0]}:{a[1]}" for kind, a in (("tcp", s.tcp_address), ("udp", s.udp_address))
                     if a is not None]      # only the transports asked for: never "udp None"
            print(f"listening: {', '.join(heard)}", flush=True)
        from graspaff.runtime.transport.yarp.launch import start as start_yarp
        yarp = start_yarp(args, holder, log)
        if bridge:
            print(f"CAN bridge: {bridge.kwargs or 'python-can config'}, ids 0x{args.base_id:03X}.."
                  f"0x{args.base_id + 0x1F:03X}"
                  + ("; python-can's virtual bus reaches this process only: clients elsewhere "
                     "ask over --tcp/--udp" if (args.can_interface or "").lower() == "virtual"
                     else ""), flush=True)
        print(f"table: {where}", flush=True)  # after the addresses: scripts read those first
        if later:   # serving the table that is there: now the follower may have the CPU
            follower.start_first(wait=False)
        _reload_loop(holder, stop, args.reload_interval, args.duration)
        rc = stop.exit_status()
    except KeyboardInterrupt:   # off the main thread, where no handler could be installed
        rc = 130
    finally:
        stop.set()
        stop.restore()
        if yarp:
            yarp.stop()
        if server:
            server.stop()
        if bridge:
            bridge.stop()
        if follower is not None:   # our own child, by its handle
            follower.stop()
    return rc


def _listen_early(tcp):
    """The TCP listener of ``serve --follow``, bound before the follower starts so that
    every follower inherits it: when this server dies (a SIGKILL) its follower answers on
    it from the table it keeps current until a successor server's follower takes over —
    the answers do not wait for the new server's Python start (cmd_follow). SO_REUSEPORT:
    the successor binds the same port while the old socket is still open."""
    from graspaff.errors import InputError
    from graspaff.runtime.transport.server import ServerConfig
    from graspaff.runtime.transport.slots import listen_socket
    cfg = ServerConfig()
    try:
        return listen_socket(tcp[0], tcp[1], backlog=cfg.listen_backlog,
                             recv_buffer=cfg.kernel_recv_buffer, reuse_port=True)
    except OSError as exc:
        raise InputError(f"cannot listen: {exc.strerror or exc}", value=f"{tcp}") from None


def _start_follower(args, listener=None):
    """``graspaff follow`` as a supervised child process (:mod:`.supervise`); returns the
    supervisor, the table path, whether the follower is still to be started, and the
    holder of the table already there (``None`` when there was none to serve).

    Without a servable table the follower is started and its first table awaited (the
    structures are learned first: seconds). With one (a restarted server) nothing is
    started yet: the server serves that table and listens first, then starts the follower
    (``start_first(wait=False)``) — a follower's start (numpy, scipy, the store's trials)
    costs a second or more of CPU that would otherwise delay the first answer on a busy
    controller PC, and meanwhile the previous server's follower, if it is still there,
    keeps the table current (cmd_follow's parent watch)."""
    import sys
    from pathlib import Path
    from graspaff.cli import require_extra
    from graspaff.errors import InputError
    from graspaff.runtime.commands.supervise import Supervisor
    from graspaff.store.url import check_location, is_url, shown
    if not (args.follow and args.store):
        raise InputError("--store and --follow go together: serve --store S --follow")
    require_extra("serve --follow", "compiler")
    check_location(args.store)   # a misspelt URL: one line, its password masked
    url = is_url(args.store)
    if not url and not Path(args.store).is_file():
        raise InputError("--store: no such trial store", value=shown(args.store))
    if url:   # a database has no file name to put the table beside: the location rule's
        from graspaff.runtime.table.location import table_for_writing
        table = Path(table_for_writing(args.table).path)
    else:
        table = Path(args.table) if args.table else Path(args.store).with_suffix(".msgpack")
    cmd = [sys.executable, "-m", "graspaff", "follow", "--store", str(args.store),
           "--table", str(table), "--structure-every", str(args.structure_every)]
    sup = Supervisor(cmd, table, shown=f"follow --store {shown(args.store)} --table {table}",
                     logger=logging.getLogger("graspaff.serve"),
                     listener=None if listener is None else listener.fileno())
    # A table already there (a restarted server) is served at once, the follower's first
    # table swapped in when it comes; a first start waits for the follower's first table.
    holder = _servable(table)
    if holder is not None:
        return sup, str(table), True, holder
    try:
        sup.start_first(timeout=600)
    except (RuntimeError, TimeoutError) as exc:
        raise InputError(str(exc), value=sup.shown) from None
    return sup, str(table), False, None


def _servable(path):
    """A holder of the table at ``path`` if it loads, else ``None`` (a corrupt one: wait for
    the follower's). The holder is the server's: the table is loaded once."""
    from graspaff.runtime.table.reload import TableHolder
    try:
        return TableHolder(path)
    except Exception:  # noqa: BLE001 — any refusal: not servable, the follower writes one
        return None


def _update_note(table) -> str:
    """What a followed table's swap changed: parameters, or which structures."""
    update = table.provenance.get("params", {}).get("update")
    if not isinstance(update, dict):
        return ""
    changed = update.get("structure_changed") or []
    if update.get("kind") == "structure":
        return f"; structure re-learned ({', '.join(changed) or 'none'} changed)"
    return f"; parameters updated ({update.get('labels')} trials)"


def schema_of(table) -> str:
    """``'grasp' (sha256 407a76889c55…)``: what ``serve`` logs for every table it serves."""
    from graspaff.runtime.protocol.identity import table_schema_sha256
    digest = table_schema_sha256(table)
    return f"{table.schema.name!r} (sha256 {digest[:12] or 'unknown'}…)"


def _same_schema(current, new) -> str | None:
    """Refuse a reload to a table of another schema: clients checked the schema once."""
    from graspaff.runtime.protocol.identity import table_schema_sha256
    if table_schema_sha256(current) == table_schema_sha256(new):
        return None
    return (f"its schema {schema_of(new)} is not the served schema {schema_of(current)}; "
            f"clients encode with the schema they checked at start-up (restart the server, or "
            f"serve with --allow-schema-change)")


def _reload_loop(holder, stop: StopSignals, interval: float, duration: float | None) -> None:
    """Until stopped (a signal, :meth:`StopSignals.set`) or ``duration`` seconds: the table
    file checked every ``interval`` seconds (never when 0)."""
    end = None if duration is None else time.monotonic() + duration
    step = interval if interval > 0 else 0.5
    while not stop.is_set():
        left = None if end is None else end - time.monotonic()
        if left is not None and left <= 0:
            return
        stop.wait(step if left is None else min(step, left))
        if interval > 0 and not stop.is_set():
            holder.maybe_reload()

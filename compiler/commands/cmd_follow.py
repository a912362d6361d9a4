"""``graspaff follow`` — keep a table current with a trial store, label by label.

::

    graspaff follow --store trials.sqlite --table live.msgpack
    graspaff follow --store postgresql://station@db-host/lab --table live.msgpack
    graspaff serve --store trials.sqlite --follow --tcp 127.0.0.1:7600   # runs this as a child

Each new label (retraction, correction) refits the parameters of every network with its
structure kept and replaces the table atomically; ``graspaff serve`` hot-reloads it. The
structures are re-learned in the background every ``--structure-every`` labels and on
SIGUSR1. Stops on Ctrl-C (exit 130), SIGTERM or after ``--duration`` seconds (exit 0).
See docs/follow.md for the staleness bound.
"""

from __future__ import annotations

import argparse
import json
import logging
import threading

from graspaff.argtypes import Number, Whole


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--store", required=True,
                   help="the trial store to follow: a .sqlite file or a postgresql:// URL")
    p.add_argument("--table", required=True, help="the table file to keep current (written atomically)")
    p.add_argument("--networks", default="dp,k2,en",
                   help="comma-separated networks (default %(default)s)")
    p.add_argument("--default", default=None, metavar="NETWORK",
                   help="the network queries use by default: a name or a 1-based index into "
                        "--networks (default: the first of --networks, as build's)")
    p.add_argument("--structure-every", type=Whole(1), default=100, metavar="N",
                   help="re-learn the structures in the background every N labels (default %(default)s)")
    p.add_argument("--intervals", action="store_true",
                   help="also store credible intervals (slower updates: seconds, not tenths)")
    p.add_argument("--verify", action="store_true",
                   help="check every update's answers against the exact ones before writing it, "
                        "as 'graspaff build' does (slower updates)")
    p.add_argument("--poll", type=Number(0, lo_open=True), default=0.02,
                   help="seconds between looks at the store (default %(default)s)")
    p.add_argument("--seed", type=Whole(0), default=0, help="structure learning seed (default %(default)s)")
    p.add_argument("--duration", type=Number(0), help="stop after this many seconds (default: run until SIGTERM or Ctrl-C)")
    p.add_argument("--standby", action="store_true",
                   help="load everything, then wait for a line on stdin before following (how "
                        "'serve --follow' keeps a warm follower ready to replace one that died); "
                        "end of input stops it")


def run(args: argparse.Namespace) -> int:
    import signal
    from pathlib import Path

    from graspaff.compiler.follow import Follower, FollowSettings
    from graspaff.runtime.commands.stopping import StopSignals
    from graspaff.errors import InputError
    from graspaff.store.url import check_location, is_url, shown
    check_location(args.store)   # a misspelt URL: one line, its password masked
    if not is_url(args.store) and not Path(args.store).is_file():
        raise InputError("--store: no such trial store", value=shown(args.store))
    from graspaff.compiler.commands.cmd_build import parse_networks
    nets = tuple(parse_networks(args))     # build's rules: names checked, --default resolved
    # the update lines are what a follower is watched by: INFO at least (also when the CLI
    # set up logging first), more with -v; -q or --log-level sets it as for every command
    level = logging.getLogger().getEffectiveLevel()
    if not (getattr(args, "quiet", False) or getattr(args, "log_level", None)):
        level = min(level, logging.INFO)
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    logging.getLogger().setLevel(level)
    settings = FollowSettings(networks=nets, default=args.default, seed=args.seed,
                              structure_every=args.structure_every, intervals=args.intervals,
                              poll=args.poll, verify=args.verify)
    follower = None
    if args.standby:
        go, warm = _wait_for_turn(args, settings)
        if not go:
            return 0
        if warm is not None:   # the warm standby's trials and models carry on: no start
            try:
                warm.log = logging.getLogger("graspaff.follow")
                warm.take_over(args.table)
                follower = warm
            except Exception as exc:  # noqa: BLE001 — the database away, say: start afresh
                logging.getLogger("graspaff.follow").info("the standby starts afresh (%s)", exc)
                warm.close()
    started = follower is not None
    if follower is None:
        follower = Follower(args.store, args.table, settings)
    stop = StopSignals().install(sigint=False)   # Ctrl-C interrupts learning at once
    _watch_parent(stop, args.table)
    if threading.current_thread() is threading.main_thread() and hasattr(signal, "SIGUSR1"):
        signal.signal(signal.SIGUSR1, lambda *_: follower.request_structure())
    try:
        follower.run(stop, args.duration, started=started)
    except KeyboardInterrupt:
        return 130
    finally:
        stop.restore()
        follower.close()
    return stop.exit_status()


ORPHAN_GRACE = 60.0   # seconds a follower whose server died keeps the table current


def _watch_parent(stop, table) -> None:
    """Under ``serve --follow`` (``GRASPAFF_FOLLOW_PARENT`` = the server's pid): when the
    server is gone (a SIGKILL), keep the table current until a successor's follower writes
    its first look at the store (the status file names another pid) — a restarted server
    serves the table that is there at once, so its answers keep following meanwhile — and
    stop then, or after :data:`ORPHAN_GRACE` seconds: never two followers for long.

    Meanwhile this process also *answers* on the server's TCP listener, which it inherited
    (``GRASPAFF_FOLLOW_LISTEN``, :func:`_answer_meanwhile`): the clients' questions are
    not left waiting for the successor server's start (a Python start, a second or more on
    a busy PC); the successor binds the same port (SO_REUSEPORT), both answer from the same
    file until this one stops."""
    import os
    import time

    from graspaff.compiler.follow import status_path
    parent = os.environ.get("GRASPAFF_FOLLOW_PARENT", "")
    if not parent.isdigit():
        return
    log = logging.getLogger("graspaff.follow")
    from graspaff.runtime.commands.supervise import LISTEN_ENV
    if os.environ.get(LISTEN_ENV):   # imported now, not when the server has just died
        import graspaff.runtime.table.reload  # noqa: F401
        import graspaff.runtime.transport.server  # noqa: F401

    def successor() -> bool:
        try:
            pid = json.loads(status_path(table).read_text()).get("pid")
        except (OSError, ValueError, AttributeError):
            return False
        return pid is not None and pid != os.getpid()

    def watch():
        while not stop.is_set() and os.getppid() == int(parent):
            time.sleep(0.05)
        if stop.is_set():
            return
        answering = _answer_meanwhile(table, log)
        log.warning("the server (pid %s) is gone: the follower keeps the table current%s until "
                    "a successor's follower takes over (at most %.0f s)", parent,
                    " and answers on its socket" if answering else "", ORPHAN_GRACE)
        end = time.monotonic() + ORPHAN_GRACE
        took = False
        while not stop.is_set() and time.monotonic() < end:
            # seen once is enough: this process's own follow loop may rewrite the status
            # file (its own pid) right after the successor's, so it is not read again
            took = successor()
            if took:
                break
            if answering:
                answering[1].maybe_reload()
            time.sleep(0.02)
        if answering:
            answering[0].stop()
        log.warning("the follower stops (%s)", "a successor took over" if took
                    else "asked to stop" if stop.is_set() else "no successor came")
        stop.set()
    threading.Thread(target=watch, name="graspaff-parent-watch", daemon=True).start()


def _answer_meanwhile(table, log):
    """Answer on the dead server's inherited TCP listener from ``table`` (TCP only: a CAN
    bus, UDP or YARP port waits for the new server); ``(server thread, holder)`` or
    ``None`` (no listener inherited, or it cannot be used)."""
    import os
    import socket

    from graspaff.runtime.commands.supervise import LISTEN_ENV, staleness
    from graspaff.runtime.table.reload import TableHolder
    from graspaff.runtime.transport.server import ServerThread, SocketServer
    fd = os.environ.get(LISTEN_ENV, "")
    if not fd.isdigit():
        return None
    try:
        sock = socket.socket(fileno=int(fd))
        holder = TableHolder(table, logger=logging.getLogger("graspaff.follow.reload"))
        holder.follow_status = lambda: {"follower": "running", "server": "gone", "restarts": None,
                                        "last_exit": None, "pid": os.getpid(),
                                        **staleness(table, holder.table)}
        server = ServerThread(SocketServer(holder, logger=logging.getLogger("graspaff.server"),
                                           listener=sock)).start()
    except Exception as exc:  # noqa: BLE001 — answering meanwhile is a bonus, never a failure
        log.warning("cannot answer on the server's socket: %s", exc)
        return None
    return server, holder


def _wait_for_turn(args, settings):
    """A standby follower: warm up, then wait for the supervisor's line on stdin.
    ``(go, warm)``: ``go`` is ``False`` at end of input (the server is gone or does not
    need it); ``warm`` the warmed-up :class:`Follower` or ``None``.

    Warming up is one parameter update of the store's trials on the structures the active
    follower saved, written to a scratch file beside the table and removed: every module
    and first-call cost of an update is paid now, and the trials read and the models fitted
    are kept — told to go, the standby takes over (:meth:`Follower.take_over`: the trials
    committed since, one update). Without saved structures (the first follower is still
    learning them), or with the database away, only the modules are imported: the standby
    must never fail for its warm-up."""
    import os
    import sys
    from pathlib import Path

    from graspaff.compiler.follow import STRUCTURES_SUFFIX, Follower, status_path
    import graspaff.compiler.tabulate  # noqa: F401
    import graspaff.compiler.learn.params  # noqa: F401
    saved = Path(str(args.table) + STRUCTURES_SUFFIX)
    scratch = Path(args.table).with_name(f".{Path(args.table).name}.standby-{os.getpid()}")
    warm = None
    if saved.exists():
        try:
            f = Follower(args.store, scratch, settings, structures=saved,
                         logger=logging.getLogger("graspaff.follow.standby"))
            try:
                logging.getLogger("graspaff.follow.standby").setLevel(logging.WARNING)
                f.start()
                warm, f = f, None
            finally:
                if f is not None:
                    f.close()
        except Exception:  # noqa: BLE001 — a warm-up that fails costs only time later
            pass
        finally:
            for p in (scratch, status_path(scratch)):
                try:
                    p.unlink()
                except OSError:
                    pass
    line = sys.stdin.readline()
    if not line.strip() and warm is not None:
        warm.close()
        warm = None
    return bool(line.strip()), warm

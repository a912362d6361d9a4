"""``graspaff tui`` — the operator's terminal UI for labelling trials.

Opens (or creates) the trial store, resumes its active plan or makes one, loads the table
for predictions, and runs the Textual app. Textual, the compiler and the CAN library are
imported inside :func:`run` and the workers only, so ``graspaff --help`` stays fast.
"""

from __future__ import annotations

import argparse
import getpass
from pathlib import Path

from graspaff.argtypes import Number, Whole

__all__ = ["configure", "run"]


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--store", default="trials.sqlite",
                   help="trial store: a SQLite file (created if missing; default %(default)s) or "
                   "a postgresql:// URL shared by several stations (docs/stations.md)")
    g = p.add_argument_group("stations (one writer per store; several on PostgreSQL)")
    g.add_argument("--station", help="this station's name on a shared store (default: the "
                   "host name); recorded with every label")
    g.add_argument("--take-over", action="store_true",
                   help="take the store (SQLite) or the station (PostgreSQL) over from the "
                   "terminal that holds it; that one then stops taking labels")
    g.add_argument("--journal", metavar="FILE",
                   help="shared store: local journal for labels taken while the database is "
                   "unreachable (default: $XDG_STATE_HOME/graspaff/journal-STATION.sqlite)")
    p.add_argument("--schema", help="schema TOML for a new store (default: the bundled grasp "
                   "schema); an existing store must have been made with it")
    p.add_argument("--operator", help="name recorded with every label (default: the login "
                   "name, shown with a warning)")
    p.add_argument("--debounce", type=Number(0, 10), default=0.4, metavar="SECONDS",
                   help="a key that changes the store (label, x, z, Z, m) acts only once the "
                   "trial has been on screen this long (default %(default)s; allowed 0..10)")
    p.add_argument("--repeat", type=Number(0, 5), default=0.7, metavar="SECONDS",
                   help="the same key again within this time is auto-repeat and counts once: "
                   "above the keyboard's repeat delay (default %(default)s; allowed 0..5)")
    p.add_argument("--blind", action="store_true",
                   help="hide the table's prediction until the label is recorded")
    g = p.add_argument_group("plan (used when the store has no active plan, or with --new-plan)")
    g.add_argument("--objects", help="comma-separated catalog objects (default: the whole catalog)")
    g.add_argument("--reps-min", type=Whole(1), help="fewest repetitions per object × action (default 3)")
    g.add_argument("--reps-max", type=Whole(1), help="most repetitions per object × action (default 10)")
    g.add_argument("--seed", type=Whole(0), help="seed of the plan's draws and shuffles (default 0)")
    g.add_argument("--new-plan", action="store_true",
                   help="make a new plan even if the store has an active one")
    p.add_argument("--mode", choices=("plan", "suggest"),
                   help="start with the fixed plan or with suggestions (key m toggles; "
                   "default: the mode the store's plan was left in, else plan)")
    p.add_argument("--table", help="compiled table for predictions; rebuilds write here "
                   "(default: $GRASPAFF_TABLE, else $XDG_DATA_HOME/graspaff/table.msgpack as "
                   "'graspaff build' writes, else the shipped table)")
    p.add_argument("--network", help="the table's network to show predictions from "
                   "(default: the table's default network)")
    p.add_argument("--warn-below", type=Number(0, 1), default=0.1,
                   help="contradiction: the label had less than this probability (default %(default)s) ...")
    p.add_argument("--warn-above", type=Number(0, 1), default=0.7,
                   help="... while another outcome had at least this (default %(default)s)")
    p.add_argument("--alpha", type=Number(0, lo_open=True), default=1.0,
                   help="suggestion: symmetric Dirichlet prior per outcome (default %(default)s)")
    p.add_argument("--pool-by-parents", action="store_true",
                   help="suggestion: pool cells by the goal's parents in the table's network "
                   "(default: one cell per object configuration × action)")
    p.add_argument("--networks", default="dp,en,k2",
                   help="networks a rebuild (key r) learns, the first is the default "
                   "(default %(default)s; allowed: dp, dpmcmc, k2, en, bma)")
    p.add_argument("--follow-udp", metavar="[HOST:]PORT",
                   help="follow the robot: listen for Announce frames on this UDP port (default: off)")
    p.add_argument("--follow-yarp", metavar="PORT",
                   help="follow the robot: a YARP input port (e.g. /graspaff/tui:i) registered "
                   "with the YARP name server; the controller writes OBJECT ACTION Bottles to "
                   "it (docs/yarp.md; default: off)")
    p.add_argument("--follow-can", metavar="INTERFACE:CHANNEL",
                   help="follow the robot: listen for Announce frames on this CAN bus "
                   "(python-can, e.g. socketcan:can0 or virtual:0; default: off)")


def open_session(args: argparse.Namespace):
    """Store, plan, table and session from the command line (no Textual involved).

    The store is checked first (SQLite quick check, a rolled-back write): a damaged or
    read-only store is one line and exit 2 before any screen appears."""
    import sqlite3
    try:
        return _open_session(args)
    except sqlite3.DatabaseError as exc:  # anything the checks did not foresee
        from graspaff.tui.errors import TuiError
        from graspaff.store import shown
        raise TuiError(f"{shown(args.store)}: the trial store cannot be used ({exc})") from None


def _open_session(args: argparse.Namespace):
    from graspaff.schema import default_schema, load_schema
    from graspaff.store import TrialStore
    from graspaff.tui.errors import TuiError
    from graspaff.tui.plan import Plan, PlanSettings
    from graspaff.tui.session import Session
    from graspaff.tui.tables import goal_pool, initial_table_path, try_load_table

    for name in ("warn_below", "warn_above"):
        v = getattr(args, name)
        if not 0.0 <= v <= 1.0:
            raise TuiError(f"--{name.replace('_', '-')} {v}: allowed 0..1")
    if args.alpha <= 0:
        raise TuiError(f"--alpha {args.alpha}: allowed > 0")
    debounce = getattr(args, "debounce", 0.4)
    if not 0 <= debounce <= 10:
        raise TuiError(f"--debounce {debounce}: allowed 0..10 seconds")
    repeat = getattr(args, "repeat", 0.7)
    if not 0 <= repeat <= 5:
        raise TuiError(f"--repeat {repeat}: allowed 0..5 seconds")
    if args.operator is not None:
        if not args.operator.strip():
            raise TuiError(f"--operator {args.operator!r}: a name is needed, not only blanks "
                           f"(leave the option out to use the login name)")
        args.operator = args.operator.strip()
    store_path = _where(args.store)
    schema = load_schema(args.schema) if args.schema else None
    if not _exists(store_path):
        schema = schema or default_schema()
    store = TrialStore(store_path, schema)
    station = None
    try:
        store.check_usable()
        station = _station(store, args)
        plan = None if args.new_plan else Plan.active(store)
        objects = tuple(o.strip() for o in args.objects.split(",") if o.strip()) \
            if args.objects else tuple(o.name for o in store.schema.catalog)
        given = (args.objects, args.reps_min, args.reps_max, args.seed)
        settings = PlanSettings(objects, 3 if args.reps_min is None else args.reps_min,
                                10 if args.reps_max is None else args.reps_max,
                                0 if args.seed is None else args.seed)
        settings.validate(store.schema)
        if plan is None:
            plan = Plan.create(store, settings)
            note = f"new plan #{plan.id}"
        elif plan.settings != settings and any(v is not None for v in given):
            # Resuming is the safe default; the operator's options would otherwise silently
            # throw away the plan's progress.
            note = f"resumed plan #{plan.id} with its own settings (--new-plan to replace it)"
        else:
            note = f"resumed plan #{plan.id}"
        table_path = initial_table_path(store_path, args.table)
        table, table_note = try_load_table(table_path, store.schema)
        if args.network and table is not None:
            from graspaff.errors import GraspaffError
            from graspaff.runtime.commands.humane import network_from_arg
            try:  # a name or a 1-based index, as on every command line
                args.network = table.networks[network_from_arg(args.network, table.networks)]
            except GraspaffError:
                raise TuiError(f"--network {args.network!r}: the table {table_path} has "
                               f"{', '.join(table.networks)} (or 1..{len(table.networks)})") from None
        from graspaff.tui.guard import KeyGuard
        session = Session(store, plan, operator=args.operator or _login(), table=table,
                          guard=KeyGuard(debounce=debounce, repeat=repeat),
                          blind=getattr(args, "blind", False),
                          mode=args.mode, low=args.warn_below, high=args.warn_above,
                          alpha=args.alpha, network=args.network,
                          pool=goal_pool(table, store.schema, args.network)
                          if args.pool_by_parents else None, station=station)
    except BaseException:
        if station is not None:
            station.close()
        store.close()
        raise
    return session, f"{note}; {table_note}"


def _where(store: str):
    """A store argument as TrialStore takes it (a URL stays a string: Path would mangle it)."""
    from graspaff.store import is_url
    from graspaff.store.url import check_location
    check_location(store)   # before Path() folds a misspelt URL's '//' (and prints it whole)
    return store if is_url(store) else Path(store)


def _exists(where) -> bool:
    if isinstance(where, Path):
        return where.exists()
    from graspaff.store import TrialStore
    return TrialStore.recorded_schema(where) is not None


def _station(store, args):
    """This terminal's writer lease (refused in one line if another terminal holds it)."""
    import os
    import socket
    from graspaff.tui.station import Station
    host = socket.gethostname() or "host"
    name = (getattr(args, "station", None) or (host if store.multi_station else "")).strip()
    holder = f"{args.operator or _login() or '?'}@{host} pid {os.getpid()}" + \
        (f" (station {name})" if name else "")
    journal = getattr(args, "journal", None)
    if store.multi_station and not journal:
        state = Path(os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state")
        journal = str(state / "graspaff" / f"journal-{name}.sqlite")
    return Station(store, name=name, holder=holder, take_over=getattr(args, "take_over", False),
                   journal=journal if store.multi_station else None, host=host, pid=os.getpid())


def _login() -> str:
    try:
        return getpass.getuser()
    except Exception:  # noqa: BLE001 — no login name in some containers
        return ""


def run(args: argparse.Namespace) -> int:
    from graspaff.tui.app import GraspaffApp
    from graspaff.tui.link import make_follower
    from graspaff.tui.tables import make_rebuilder, rebuild_target

    networks = tuple(n.strip() for n in args.networks.split(",") if n.strip())
    allowed = ("dp", "dpmcmc", "k2", "en", "bma")
    bad = [n for n in networks if n not in allowed] or ([] if networks else ["(none)"])
    if bad:
        from graspaff.tui.errors import TuiError
        raise TuiError(f"--networks: {bad[0]!r} is not a network; allowed: {', '.join(allowed)}")
    session, note = open_session(args)
    try:
        follow = make_follower(session.schema, udp=args.follow_udp, can=args.follow_can,
                               yarp=args.follow_yarp)
        target = rebuild_target(_where(args.store), args.table)
        if args.network and args.network not in networks:
            networks = (*networks, args.network)  # a rebuild must keep the network shown
        rebuild = make_rebuilder(_where(args.store), target, session.schema, networks=networks,
                                 pool=args.pool_by_parents, network=args.network)
        operator_note = "" if args.operator else "login name: --operator NAME"
        # shutil.get_terminal_size (which Textual asks) prefers COLUMNS/LINES over the
        # terminal itself; exported by a shell or a parent they are stale, and the screen
        # would be laid out for a size it does not have (and never notice it is too small).
        import os
        for name in ("COLUMNS", "LINES"):
            os.environ.pop(name, None)
        from graspaff.store import shown
        app = GraspaffApp(session, rebuild=rebuild, follow=follow, subtitle=shown(args.store),
                          notice=note, operator_note=operator_note)
        app.run()
        from graspaff.tui.session.summary import summary_lines
        print("\n".join(summary_lines(session)))
    finally:
        if session.station is not None:
            session.station.close()
        session.store.close()
    return 0

"""``graspaff demo`` — the main job on the embedded defaults, end to end, in one command.

1. The bundled simulated trials go into a fresh SQLite trial store and are read back.
2. The compiled table: ``--table FILE`` if given, else the shipped table — never
   ``GRASPAFF_TABLE`` or the table ``graspaff build`` wrote for the user (the demo shows the
   shipped data; :func:`graspaff.runtime.table.location.table_for_demo`). It is used when it
   was built from exactly these trials (its provenance records their digest); otherwise — or
   with ``--rebuild`` — a table is built from the store into the work folder, and the demo
   says so (needs the ``[compiler]`` extra). The demo writes nothing outside its work folder.
3. The table is served in-process: the CAN bridge on python-can's virtual bus and the
   socket server on loopback (TCP and UDP).
4. A handful of real questions go through each transport, exactly as a robot controller
   would ask them; the answers are printed next to the object names and checked against
   the runtime's in-process answers.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import tempfile
import time
from pathlib import Path

DEMO_OBJECTS = ("dvd", "cube", "pump", "marker", "softball", "spindle")


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workdir", metavar="DIR",
                   help="the demo's own work folder, for its store and any table it builds "
                        "(default: a temporary folder, removed afterwards)")
    p.add_argument("--table", metavar="FILE",
                   help="table to use (default: the shipped table; the demo never reads "
                        "$GRASPAFF_TABLE or the table 'graspaff build' wrote)")
    p.add_argument("--rebuild", action="store_true", help="rebuild the table even if the found one matches")
    p.add_argument("--store", metavar="STORE",
                   help="put the trials into this store instead of a fresh SQLite file in the "
                        "workdir: a .sqlite path or a postgresql:// URL (imported idempotently "
                        "by trial id; default: a fresh SQLite file in the work folder)")
    p.add_argument("--objects", default=",".join(DEMO_OBJECTS),
                   help="comma-separated catalog objects to ask about (default %(default)s)")


def _table_for(store_path: Path, work: Path, rebuild: bool, say, table_arg: str | None = None) -> Path:
    """The located table if it was built from these trials, else a fresh build in ``work``."""
    from graspaff.runtime.table.location import table_for_demo
    from graspaff.runtime.table.lookup import load_table
    where = table_for_demo(table_arg)
    say(f"    table: {where}")
    shipped = where.path
    have_compiler = all(importlib.util.find_spec(m) for m in ("numpy", "scipy", "pgmpy"))
    if shipped.exists() and not rebuild:
        table = load_table(shipped)
        if not have_compiler:
            say(f"    using {shipped.name} (cannot check its trials: the [compiler] extra is "
                f"not installed)")
            return shipped
        from graspaff.compiler.tabulate import load_trials
        from graspaff.compiler.dataset import Dataset
        trials, schema = load_trials(store_path, None)
        digest = Dataset.from_trials(trials, schema).sha256()
        if table.provenance.get("trials_sha256") == digest:
            say(f"    reusing {shipped} — built from exactly these {len(trials)} trials "
                f"(sha256 {digest[:12]}), networks {', '.join(table.networks)}")
            return shipped
        say(f"    {shipped.name} was built from other trials: building one from these trials "
            f"into the work folder")
    if not have_compiler:
        from graspaff.errors import MissingExtraError
        raise MissingExtraError("demo --rebuild", "compiler", "numpy, scipy, pgmpy")
    from graspaff.compiler.tabulate import DEFAULT_BUILD, rebuild as build
    out = work / "grasp.msgpack"
    t0 = time.monotonic()
    result, _ = build(out, DEFAULT_BUILD, data=store_path, progress=lambda m: say(f"      {m}"))
    say(f"    built {out} in {time.monotonic() - t0:.1f} s: {result.table}")
    return out


def run(args: argparse.Namespace) -> int:
    from importlib import resources

    from graspaff.commands.cmd_store import summary
    from graspaff.schema import default_schema
    from graspaff.store import TrialStore

    schema = default_schema()
    csv_path = Path(str(resources.files("graspaff") / "data" / "trials.csv"))
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.workdir or tmp)
        work.mkdir(parents=True, exist_ok=True)
        print(f"demo: work folder {work}" + ("" if args.workdir else " (temporary, removed afterwards)")
              + "; nothing is written elsewhere")
        if getattr(args, "store", None):
            store_path = args.store
            from graspaff.trials import read_trials_csv
            with TrialStore(store_path, schema) as store:
                print(f"[1] trials: {csv_path} -> {store.path}")
                res = store.import_trials(read_trials_csv(csv_path, schema))
                print(f"    imported into the {store.kind} store: {res}")
        else:
            store_path = work / "demo-trials.sqlite"
            for suffix in ("", "-wal", "-shm"):
                Path(f"{store_path}{suffix}").unlink(missing_ok=True)
            print(f"[1] trials: {csv_path} -> {store_path}")
            with TrialStore(store_path, schema) as store:
                n = store.import_csv(csv_path, keep_ids=True)
            print(f"    imported {n} trials into SQLite (WAL)")
        print(summary(str(store_path)))
        print("[2] compiled table")
        table_path = _table_for(store_path, work, args.rebuild, print, getattr(args, "table", None))
        objects = [o.strip() for o in args.objects.split(",") if o.strip()]
        return _serve_and_ask(table_path, objects)


def _serve_and_ask(table_path: Path, objects: list[str]) -> int:
    from graspaff.errors import InputError
    from graspaff.runtime.protocol import codec as P
    from graspaff.runtime.commands.answer_text import describe_answer
    from graspaff.runtime.transport.client import TcpClient, UdpClient
    from graspaff.runtime.table.reload import TableHolder
    from graspaff.runtime.transport.server import ServerConfig, ServerThread, SocketServer

    holder = TableHolder(table_path)
    table = holder.table
    from graspaff.runtime.protocol.responder import layout_of_table
    layout = layout_of_table(table)       # INTERVAL is a request when the table stores them
    unknown = [o for o in objects if o not in table.schema.catalog]
    if unknown:
        from graspaff.runtime.commands.humane import did_you_mean
        hint = did_you_mean(unknown[0], list(table.schema.catalog))
        raise InputError("not a catalog object" + (f"; {hint}" if hint else ""), column="--objects",
                         value=unknown[0], allowed=", ".join(table.schema.catalog))
    announced: list = []
    server = ServerThread(SocketServer(holder, ServerConfig(tcp_port=0, udp_port=0),
                                       on_announce=announced.append)).start()
    bus_parts, checks, failures = None, 0, 0
    try:
        print("[3] serving", table_path.name)
        tcp, udp = server.server.tcp_address, server.server.udp_address
        print(f"    socket server: TCP {tcp[0]}:{tcp[1]}, UDP {udp[0]}:{udp[1]} (loopback)")
        have_can = importlib.util.find_spec("can") is not None
        if have_can:
            bus_parts = _start_bridge(holder)
            print(f"    CAN bridge: python-can virtual bus {bus_parts['channel']!r}, "
                  f"request ids 0x600..0x60F, answers 0x610..0x61F")
        else:
            print("    CAN bridge: skipped (python-can is not installed: pip install 'graspaff[can]')")

        print(f"    {_tie_note(table)}")

        def check(ok: bool) -> str:
            nonlocal checks, failures
            checks += 1
            failures += not ok
            return "= in-process" if ok else "!= in-process (MISMATCH)"

        W = 38

        def row(name, question, answer, ok):
            print(f"    {name:<10} {question:<{W}} {answer}  {check(ok)}")

        def ask_pda_info(ask):
            name = objects[0]
            pda = ask(P.PdaRequest(seq=0, object_id=layout.catalog_id(name)))
            ok = pda.pda_values == table.pda_raw(table.object_index(name), table.default_network)
            print(f"    {name:<10} {'PDA over all actions (3 frames)':<{W}} {check(ok)}\n"
                  f"      {describe_answer(pda, layout)}")
            info = ask(P.InfoRequest(seq=0))
            row("", "table info", describe_answer(info, layout),
                info.identity is not None and info.identity.table_hex == table.checksum.hex()[:4])

        def best_then_stability(label, ask):
            print(f"[4] over {label}: the best action by PDA, then P(stability) under it")
            for name in objects:
                oid = layout.catalog_id(name)
                best = ask(P.BestActionRequest(seq=0, object_id=oid))
                b, want = best.responses[0], table.best_action(name)
                row(name, "best action", describe_answer(best, layout),
                    b.action == want[0] and abs(b.p - want[1]) <= 1 / 65535)
                st = ask(P.StabilityRequest(seq=0, features=layout.catalog[oid][1],
                                            action=layout.action_codes(b.action)))
                row("", f"P(stability | {layout.action_name(b.action)})", describe_answer(st, layout),
                    st.responses[0].probs == table.stability(name, b.action).raw)
            ask_pda_info(ask)

        def pea_and_unknowns(label, ask):
            print(f"[4] over {label}: PEA (argmax over actions of P(a | o, stable), eq. 5), and a question "
                  f"with an unknown feature")
            for name in objects:
                a = ask(P.PeaRequest(seq=0, object_id=layout.catalog_id(name)))
                row(name, "PEA", describe_answer(a, layout), a.responses[0].action == table.pea(name)[0])
            name = objects[0]
            feats = list(layout.catalog[layout.catalog_id(name)][1])
            feats[-1] = None
            st = ask(P.StabilityRequest(seq=0, features=tuple(feats), action=(0, 0)))
            row(name, f"{layout.object_names[-1]} unknown, {layout.action_name(0)}",
                describe_answer(st, layout), st.responses[0].probs == table.stability(feats, 0).raw)
            if table.has_intervals:    # how sure the answer is: credible interval and support
                iv = ask(P.IntervalRequest(seq=0, object_id=layout.catalog_id(name), action=(0, 0)))
                r, want = iv.responses[0], table.interval_raw(
                    table.object_index(name), table.action_index(0), table.default_network)
                row(name, f"interval of P({layout.goal_states[table.schema.goal_state]} | "
                          f"{layout.action_name(0)})", describe_answer(iv, layout),
                    (r.lo, r.hi, r.support, r.misfit)
                    == (*want, table.support(name, 0), table.misfit(name, 0)))
            ask_pda_info(ask)

        if bus_parts:
            best_then_stability("CAN (virtual bus, through the bridge)", bus_parts["client"].ask)
        with TcpClient(*tcp, layout) as c:
            pea_and_unknowns("TCP (length-prefixed frames)", c.ask)
            ann = c.ask(P.Announce(seq=0, object_id=layout.catalog_id(objects[0]), action=(0, 0)))
            print(f"    announce '{objects[0]}: {layout.action_name(0)}' -> {describe_answer(ann, layout)}; "
                  f"the server's listener saw {len(announced)} announcement(s)")
        with UdpClient(*udp, layout) as c:
            name = objects[-1]
            a = c.ask(P.BestActionRequest(seq=0, object_id=layout.catalog_id(name)))
            print("[4] over UDP (one frame per datagram)")
            row(name, "best action", describe_answer(a, layout), a.responses[0].action == table.best_action(name)[0])
        line = _json_question(tcp, objects[0])
        print(f"[4] JSON lines (for scripts): {line}")
        print(f"[5] {checks} answers over the wire, {checks - failures} equal to the runtime's in-process answers")
    finally:
        if bus_parts:
            bus_parts["bridge"].stop(5)
            bus_parts["server_bus"].shutdown()
            bus_parts["client_bus"].shutdown()
        server.stop()
    return 0 if failures == 0 else 1


def _tie_note(table) -> str:
    """What "(tied with another action)" means in the answers below, for this table."""
    s = table.schema
    net = table.networks[table.default_network]
    axes = set(table.block_axes("stability"))
    n_obj = len(s.object_vars)
    ignored = [s.names[v] for k, v in enumerate(s.action_vars) if n_obj + k not in axes]
    if ignored:
        what = " and ".join(ignored)
        return (f"'(tied with another action)' below: network {net}'s P({s.goal}) does not "
                f"depend on {what}, so actions that differ only in {what} score exactly the same")
    return ("'(tied with another action)' below: another action scores exactly the same "
            "for that object (the answer names the first)")


def _json_question(addr, name: str) -> str:
    import socket
    with socket.create_connection(addr, timeout=5) as sock:
        sock.sendall(b'{"q":"stability","object":"%s","grasp":"large-power","probe":"rotate"}\n'
                     % name.encode())
        buf = b""
        while not buf.endswith(b"\n"):
            chunk = sock.recv(4096)
            if not chunk:
                break
            buf += chunk
    return buf.decode().strip()


def _start_bridge(holder) -> dict:
    import can

    from graspaff.runtime.transport.can_bridge import BridgeThread, CanClient
    from graspaff.runtime.protocol.codec import Layout
    channel = f"graspaff-demo-{os.getpid()}"
    server_bus = can.Bus(interface="virtual", channel=channel)
    client_bus = can.Bus(interface="virtual", channel=channel)
    bridge = BridgeThread(server_bus, holder, poll_interval=0.05).start()
    client = CanClient(client_bus, Layout.from_schema(holder.table.schema), timeout=2.0)
    return {"channel": channel, "server_bus": server_bus, "client_bus": client_bus, "bridge": bridge,
            "client": client}

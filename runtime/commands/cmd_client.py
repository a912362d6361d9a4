"""``graspaff client`` — reference client for the CAN and socket protocol.

Ask one question and read the answer::

    graspaff client --tcp 127.0.0.1:7600 stability dvd large-power rotate
    graspaff client --can-interface socketcan --can-channel vcan0 pda cube
    graspaff client --udp 127.0.0.1:7600 best "shape=short-narrow,height=short,rigidity=?"
    graspaff client --tcp 127.0.0.1:7600 --mode explore next cube
    graspaff client --tcp 127.0.0.1:7600 --mode explore next-set cube dvd softball
    graspaff client --tcp 127.0.0.1:7600 next-set            # the whole catalog

(python-can's ``virtual`` bus reaches only the process that opened it: a client in another
process than ``graspaff serve`` needs a real or ``vcan`` bus, or TCP/UDP), or ask it many
times and print the rate and latency (``--count N``, ``--pipeline K`` over
TCP). Before the first question it checks, with one INFO, that the server's table is for the
schema it encodes with (``--schema``, default the bundled grasp schema) and refuses to ask
otherwise (exit 2) unless ``--no-check``. ``next OBJECT`` asks what to try next with one
object (NEXT), ``next-set [OBJECT ...]`` which of several catalog objects, with which action
(NEXT_SET; none named: the whole catalog, asked 32 ids at a time and the answers' scores
compared as runtime/PROTOCOL.md says). OBJECT is a catalog name, 1-based codes (``2,1,2,1,3``, ``?`` = unknown) or
``feature=state`` pairs; action variables are state names, 1-based codes or ``?``.

A measured feature (a table with cut points, FORMAT.md "Measured features") takes a number
instead, with or without its unit (``61.5,smooth`` or ``height=61.5mm``), as ``graspaff
query`` does: the client bins it before it sends the frame (frames carry codes), with the
runtime's own rule (:mod:`graspaff.runtime.table.bins`: a value on a cut point is the state
above it; NaN, ±inf or outside the declared range is unknown) and the cut points of the
served table: ``--table FILE`` (the file the server serves; its digest is checked against
the server's INFO), else the server's JSON-lines INFO (TCP/UDP), else — cut points the
schema itself gives — the schema's (the INFO check has shown it is the server's). For a
measured feature any number is a measurement; its states are given by name.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from graspaff.argtypes import CAN_BASE_ID, Number, Whole

_QUERIES = ("stability", "interval", "pda", "pea", "best", "next", "next-set", "info", "announce")


def configure(p: argparse.ArgumentParser) -> None:
    t = p.add_argument_group("transport (one of)")
    t.add_argument("--tcp", metavar="HOST:PORT", help="the socket server over TCP (default: none)")
    t.add_argument("--udp", metavar="HOST:PORT", help="the socket server over UDP (default: none)")
    t.add_argument("--can-interface", help="python-can interface (virtual, socketcan, ...; default: none)")
    t.add_argument("--can-channel", help="python-can channel (default: the interface's own)")
    t.add_argument("--can-bitrate", type=Whole(1), help="CAN bitrate in bit/s (default: the bus's own)")
    t.add_argument("--can", action="store_true", help="CAN with python-can's own config file/env")
    p.add_argument("--base-id", type=CAN_BASE_ID, default=0x600,
                   help="CAN base id (default 0x600)")
    p.add_argument("--schema", metavar="FILE",
                   help="schema TOML the server's table uses (default: the bundled grasp schema; "
                        "the client says so when the server's is another)")
    p.add_argument("--table", metavar="FILE",
                   help="the compiled table the server serves: its measured features' cut "
                        "points bin a number given for one (default: the server's JSON-lines "
                        "INFO over TCP/UDP; no location rule: the served table is the server's); "
                        "also its schema when --schema is not given")
    p.add_argument("--network", help="1-based network index, as 'graspaff query --info' lists "
                                     "them (default: the table's default)")
    p.add_argument("--by-id", action="store_true", help="send catalog objects by catalog id")
    p.add_argument("--timeout", type=Number(0, lo_open=True), default=2.0,
                   help="seconds to wait for an answer (default %(default)s)")
    p.add_argument("--count", type=Whole(1), default=1,
                   help="ask N times; print rate and latency (default %(default)s)")
    p.add_argument("--pipeline", type=Whole(1, 255), default=1,
                   help="TCP: requests in flight, 1..255 (default %(default)s)")
    from graspaff.runtime.protocol.wire import NEXT_MODES
    p.add_argument("--mode", choices=NEXT_MODES, default=NEXT_MODES[0],
                   help="next, next-set: " + ", ".join(NEXT_MODES) + " (default %(default)s)")
    p.add_argument("--json", action="store_true", help="print answers as JSON")
    p.add_argument("--no-check", action="store_true",
                   help="skip the check that the server's table is for --schema's schema")
    p.add_argument("query", choices=_QUERIES, help="what to ask: " + ", ".join(_QUERIES))
    p.add_argument("object", nargs="?", help="catalog name, codes or feature=state pairs "
                                             "(next-set: catalog names; none = the catalog)")
    p.add_argument("action", nargs="*", help="one state per action variable (stability, "
                                             "interval, announce); next-set: more catalog names")


class Measured:
    """The measured object features the client bins a number for: name → the table's
    :class:`~graspaff.runtime.table.bins.Bins`, and name → unit for those whose cut points
    it could not have (a number for one is refused with what to pass); ``binned`` records
    name → (value, code) of what it binned, for the output."""

    def __init__(self, bins=None, unknown_cuts=None, source: str = ""):
        self.bins = dict(bins or {})
        self.unknown_cuts = dict(unknown_cuts or {})
        self.source = source
        self.binned: dict = {}

    def __bool__(self) -> bool:
        return bool(self.bins or self.unknown_cuts)


def _code(token: str, var: str, states, *, field: str, measured: Measured | None = None):
    from graspaff.errors import InputError
    t = token.strip()
    if t in ("?", "", "unknown"):
        return None
    b = measured.bins.get(var) if measured else None
    unit = b.unit if b is not None else (measured.unknown_cuts.get(var) if measured else None)
    if unit is not None:   # a measured feature: a number is a measurement (unit optional)
        from graspaff.runtime.table.bins import parse_measurement
        value = parse_measurement(t, unit)
        if value is not None:
            if b is None:
                raise InputError(f"{var} is measured, and this client has no cut points to bin "
                                 f"the number with", column=field, value=token,
                                 allowed="--table FILE (the table the server serves), a server "
                                 "with JSON lines on over --tcp/--udp, or a state name: "
                                 + ", ".join(states) + " or ?")
            code = b.code(value)   # NaN, ±inf, outside the range: unknown (bins.py)
            measured.binned[var] = (value, code)
            return code
    if t.isdigit() and 1 <= int(t) <= len(states):
        return int(t) - 1
    for i, s in enumerate(states):
        if s.lower() == t.lower():
            return i
    if b is not None:
        allowed = f"a number in {b.unit} ({b.lo:g}..{b.hi:g}), {', '.join(states)} or ?"
    else:
        allowed = f"1..{len(states)}, {', '.join(states)} or ?"
    raise InputError(f"not a state of {var}", column=field, value=token, allowed=allowed)


def parse_object(text: str | None, layout, *, by_id: bool = False,
                 measured: Measured | None = None) -> dict:
    """``{"object_id": k}`` or ``{"features": codes}`` from the command line's OBJECT; a
    number for a feature of ``measured`` is binned with its cut points."""
    from graspaff.errors import InputError
    if not text:
        raise InputError("this query needs an OBJECT", allowed="a catalog name, codes or feature=state pairs")
    names = [n for n, _ in layout.catalog]
    if text in names:
        k = names.index(text)
        return {"object_id": k} if by_id else {"features": tuple(layout.catalog[k][1])}
    if "=" in text:
        feats: list = [None] * len(layout.object_names)
        for pair in text.split(","):
            var, _, val = pair.partition("=")
            var = var.strip()
            if var not in layout.object_names:
                raise InputError("unknown object feature", column="object", value=var,
                                 allowed=", ".join(layout.object_names))
            i = layout.object_names.index(var)
            feats[i] = _code(val, var, layout.object_states[i], field=f"object.{var}",
                             measured=measured)
        return {"features": tuple(feats)}
    parts = text.split(",")
    if len(parts) != len(layout.object_names):
        from graspaff.runtime.commands.humane import did_you_mean
        hint = did_you_mean(text, names)
        raise InputError("not a catalog object, and not one code per feature"
                         + (f"; {hint}" if hint else ""), column="object",
                         value=text, allowed="catalog: " + ", ".join(names))
    return {"features": tuple(_code(t, n, s, field=f"object.{n}", measured=measured)
                              for t, n, s in zip(parts, layout.object_names, layout.object_states))}


def next_set_requests(names: list[str], layout, *, mode: int = 0,
                      network: int | None = None) -> list:
    """NEXT_SET requests for catalog objects ``names`` (none: the whole catalog), one per
    window of 32 consecutive catalog ids, in ascending order."""
    from graspaff.errors import InputError
    from graspaff.runtime.commands.humane import did_you_mean
    from graspaff.runtime.protocol import codec as P
    catalog = [n for n, _ in layout.catalog]
    if not catalog:
        raise InputError("the schema's catalog is empty: next-set names catalog objects",
                         allowed="next OBJECT with feature codes")
    ids = set()
    for name in names or catalog:
        if name not in catalog:
            hint = did_you_mean(name, catalog)
            raise InputError("not a catalog object" + (f"; {hint}" if hint else ""),
                             column="object", value=name, allowed=", ".join(catalog))
        ids.add(catalog.index(name))
    out, todo = [], sorted(ids)
    while todo:
        first = todo[0]
        window = [i for i in todo if i < first + P.NEXT_SET_BITS]
        out.append(P.NextSetRequest(seq=0, network=network, mode=mode, first=first,
                                    mask=sum(1 << (i - first) for i in window)))
        todo = todo[len(window):]
    return out


def pick_next_set(answers: list, mode: int):
    """The winning answer of several NEXT_SET windows (ascending ids): the largest score
    byte (mix: the largest gain, mix scores do not compare across objects), the lowest
    catalog id on ties; a refusal wins outright. Inside one window the server compares the
    full u16 scores; across windows only their high byte travels, so two winners within
    1/256 of each other count as tied and the lower window wins."""
    best = None
    for a in answers:
        if a.error is not None:
            return a
        r = a.responses[0]
        key = r.gain if mode == 2 else r.score
        if best is None or key > best[0]:
            best = (key, a)
    return best[1]


def build_request(query: str, obj: str | None, action: list[str], layout, *,
                  network: int | None = None, by_id: bool = False, mode: int = 0,
                  measured: Measured | None = None):
    """The request message the command line asks for (seq 0; the client numbers it);
    ``next-set`` gives a list of them (:func:`next_set_requests`). ``measured``: the
    features whose numbers are binned (:class:`Measured`)."""
    from graspaff.errors import InputError
    from graspaff.runtime.protocol import codec as P
    if query == "info":
        return P.InfoRequest(seq=0)
    if query == "next-set":
        return next_set_requests([x for x in (obj, *action) if x], layout, mode=mode,
                                 network=network)
    kw = parse_object(obj, layout, by_id=by_id, measured=measured)
    if query == "next":
        if action:
            raise InputError("next takes one OBJECT and no action", column="action",
                             value=" ".join(action), allowed="--mode exploit, explore or mix")
        return P.NextRequest(seq=0, network=network, mode=mode, **kw)
    if query in ("stability", "interval", "announce"):
        if len(action) != len(layout.action_names):
            raise InputError(f"expected {len(layout.action_names)} action values", column="action",
                             value=" ".join(action), allowed=", ".join(layout.action_names))
        kw["action"] = tuple(_code(t, n, s, field=f"action.{n}") for t, n, s in
                             zip(action, layout.action_names, layout.action_states))
        if query == "announce":
            if None in kw["action"]:
                raise InputError("an announcement names every action variable", column="action")
            return P.Announce(seq=0, **kw)
    cls = {"stability": P.StabilityRequest, "interval": P.IntervalRequest, "pda": P.PdaRequest,
           "pea": P.PeaRequest, "best": P.BestActionRequest}[query]
    return cls(seq=0, network=network, **kw)


def _percentile(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


def run(args: argparse.Namespace) -> int:
    from graspaff.errors import InputError
    from graspaff.runtime.commands.answer_text import describe_answer
    from graspaff.runtime.transport.client import TcpClient, UdpClient, parse_hostport
    from graspaff.runtime.protocol.jsonlines import answer_to_json
    from graspaff.runtime.protocol.codec import Layout
    chosen = [x for x in (args.tcp, args.udp, args.can_interface or args.can_channel or args.can) if x]
    if len(chosen) != 1:
        raise InputError("choose one transport", allowed="--tcp HOST:PORT, --udp HOST:PORT or "
                         "--can-interface/--can-channel (or --can)")
    table = None
    if args.table:
        from graspaff.runtime.table.lookup import load_table
        from graspaff.runtime.errors import TableError
        try:
            table = load_table(args.table)
        except (OSError, TableError) as exc:
            raise InputError(f"cannot read the table: {exc}", column="--table",
                             value=args.table, allowed="a compiled table (graspaff build)") from None
    schema = None
    if args.schema:
        from graspaff.schema import load_schema
        schema = load_schema(args.schema)
        layout = Layout.for_protocol(schema)
    elif table is not None:
        layout = Layout.for_protocol(table.schema)
    else:
        layout = Layout.default()
    check = not args.no_check
    network = None
    if args.network is not None:
        if not args.network.isdigit() or not 1 <= int(args.network) <= 255:
            raise InputError("the client names a network by its 1-based index", column="--network",
                             value=args.network, allowed="1..255 ('graspaff query --info' lists them)")
        network = int(args.network) - 1
    bus = None
    try:
        if args.tcp:
            client = TcpClient(*parse_hostport(args.tcp), layout, timeout=args.timeout,
                               check_schema=check)
        elif args.udp:
            client = UdpClient(*parse_hostport(args.udp), layout, timeout=args.timeout,
                               check_schema=check)
        else:
            from graspaff.cli import require_extra
            require_extra("client --can", "can")
            import can
            from graspaff.runtime.transport.can_bridge import CanClient
            kw = {k: v for k, v in (("interface", args.can_interface), ("channel", args.can_channel),
                                    ("bitrate", args.can_bitrate)) if v is not None}
            try:
                bus = can.Bus(**kw)
            except (can.CanError, ImportError, TypeError) as exc:
                raise InputError(f"cannot open the CAN bus {kw or '(python-can config)'}: {exc}") from None
            client = CanClient(bus, layout, base_id=args.base_id, timeout=args.timeout,
                               check_schema=check)
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot connect: {exc}") from None
    # to name the server's schema when the wire gives only its digest
    client.known_schemas = {Layout.default().schema_sha256: Layout.default().schema_name}
    try:
        # the schema first (before OBJECT is read with a catalog that may not be the server's)
        ident = _check_server(client, args, network) if check else None
        from graspaff.runtime.protocol.wire import NEXT_MODES
        mode = NEXT_MODES.index(args.mode)
        measured = None
        if args.object and args.query not in ("info", "next-set"):
            measured = measured_features(layout, schema, table, client, ident,
                                         table_path=args.table, checked=check)
        req = build_request(args.query, args.object, args.action, layout, network=network,
                            by_id=args.by_id, mode=mode, measured=measured)
        reqs = req if isinstance(req, list) else [req]
        t0 = time.perf_counter()
        if args.tcp and args.pipeline > 1:
            sent = client.ask_many(reqs * args.count, window=args.pipeline)
        else:
            sent = [client.ask(r) for _ in range(args.count) for r in reqs]
        elapsed = time.perf_counter() - t0
        answers = [pick_next_set(sent[k:k + len(reqs)], mode) if args.query == "next-set"
                   else sent[k] for k in range(0, len(sent), len(reqs))]
    except (TimeoutError, ConnectionError, OSError) as exc:
        from graspaff.errors import GraspaffError
        hint = ""
        if bus is not None and (args.can_interface or "").lower() == "virtual":
            hint = ("; python-can's virtual bus reaches only the process that opened it, so "
                    "a 'graspaff serve --can-interface virtual' in another process cannot hear "
                    "this client: ask that server over --tcp/--udp, or bridge a real or vcan "
                    "bus (--can-interface socketcan --can-channel vcan0)")
        raise GraspaffError(f"no answer: {exc}{hint}") from None
    except BaseException:
        if bus is None and hasattr(client, "close"):
            client.close()
        raise
    finally:
        if bus is not None:
            bus.shutdown()
        elif hasattr(client, "close"):
            client.close()
    last = answers[-1]
    binned = _binned_text(measured, layout) if measured else {}
    if args.json:
        out = answer_to_json(last, layout)
        if binned:
            out["measured"] = binned
        print(json.dumps(out))
    else:
        what = " ".join(x for x in (args.query, args.object, *args.action) if x)
        if args.query in ("next", "next-set"):
            what += f" ({args.mode})"
        print(f"{what}: {describe_answer(last, layout)}")
        for name, m in binned.items():
            print(f"  measured {name} {m['value']:g} {m['unit']} -> {m['state'] or 'unknown'} "
                  f"(cut points {', '.join(f'{c:g}' for c in m['cuts']) or 'none'}; "
                  f"{m['cuts_from']})")
    if args.count > 1:
        rtts = [a.rtt * 1e6 for a in answers]
        print(f"{args.count} answers in {elapsed:.3f} s: {args.count / elapsed:,.0f} answers/s; "
              f"latency p50 {_percentile(rtts, 0.5):.0f} us, p99 {_percentile(rtts, 0.99):.0f} us",
              file=sys.stderr if args.json else sys.stdout)
    return 1 if last.error is not None else 0


def measured_features(layout, schema, table, client, ident, *, table_path=None,
                      checked: bool = True) -> Measured:
    """The cut points the client bins a measured feature's number with (module docstring):
    ``table``'s (``--table``; refused when its digest is not the one the server's INFO
    ``ident`` gives), else the server's JSON-lines INFO, else — after a passed schema check
    (``checked``) — the cut points ``schema`` gives; features left without are named in
    :attr:`Measured.unknown_cuts` (a number for one is refused)."""
    from graspaff.errors import InputError
    from graspaff.runtime.table.bins import Bins
    objects = set(layout.object_names)
    if table is not None:
        mine = bytes(table.checksum)[:2].hex()
        if ident is not None and ident.table_hex != mine:
            raise InputError(f"--table {table_path} is not the table this server serves (its "
                             f"sha256 begins {mine}, the server's {ident.table_hex})",
                             column="--table", value=table_path,
                             allowed="the file the server was started with, or no --table "
                                     "(the cut points then come from the server's INFO)")
        return Measured({n: b for n, b in table.measured.items() if n in objects},
                        source=f"--table {table_path}")
    if schema is None:
        from graspaff.schema import default_schema   # lazy (start-up): only with an OBJECT
        schema = default_schema()
    want = {schema.names[i]: schema.variables[i].measure for i in schema.measured_vars
            if schema.names[i] in objects}
    if not want:
        return Measured()
    bins, source = {}, ""
    info = client.server_json_info() if hasattr(client, "server_json_info") else None
    if info is not None and isinstance(info.get("measured"), dict):
        sha = str(info.get("sha256", ""))
        if ident is not None and sha and not sha.startswith(ident.table_hex):
            raise InputError("the server's table changed between its binary and its JSON INFO "
                             "(reloaded?): ask again")
        try:
            bins = {n: Bins.from_dict(d) for n, d in info["measured"].items() if n in want}
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"the server's INFO has unreadable cut points: {exc}") from None
        source = "the server's INFO"
    unknown = {}
    for name, m in want.items():
        if name in bins:
            continue
        if m.cuts is not None and checked:   # given by the schema the check matched
            bins[name] = Bins(unit=m.unit, lo=m.lo, hi=m.hi, cuts=tuple(m.cuts))
            source = source or "the schema"
        else:
            unknown[name] = m.unit
    return Measured(bins, unknown, source=source)


def _binned_text(measured: Measured, layout) -> dict:
    """name → value, state, cut points and their source, of each number the client binned."""
    out = {}
    for name, (value, code) in measured.binned.items():
        b = measured.bins[name]
        states = layout.object_states[layout.object_names.index(name)]
        out[name] = {"value": value, "unit": b.unit, "code": None if code is None else code + 1,
                     "state": None if code is None else states[code], "cuts": list(b.cuts),
                     "cuts_from": measured.source}
    return out


def _check_server(client, args, network: int | None):
    """INFO once: the server's schema must be the one this client encodes with (else one
    line naming the server's schema and what to pass), and ``--network`` one it has; the
    server's identity (None: no table)."""
    from graspaff.errors import InputError
    from graspaff.runtime.errors import SchemaMismatch
    from graspaff.runtime.protocol import codec as P
    try:
        ident = client.verify_schema()
    except SchemaMismatch as exc:
        name = _server_schema_name(args.tcp, args.timeout) if args.tcp else None
        theirs = f"{name!r} ({exc.theirs})" if name and name not in exc.theirs else exc.theirs
        raise InputError(f"schema mismatch: this server's table is for schema {theirs}, not {exc.ours}: pass "
                         f"--schema FILE, the TOML of {'schema ' + repr(name) if name else 'that schema'} "
                         f"(or --no-check to ask anyway)") from None
    if network is not None:
        info = client._ask_one(P.InfoRequest(seq=0)).info
        if info is not None and network >= info.n_networks:
            raise InputError(f"the server's table has {info.n_networks} network(s)",
                             column="--network", value=network + 1,
                             allowed=f"1..{info.n_networks} ('graspaff query --info' lists them)")
    return ident


def _server_schema_name(hostport: str, timeout: float) -> str | None:
    """The schema name a TCP server's JSON-lines INFO gives (binary INFO carries only a
    digest prefix); ``None`` if it cannot be had (JSON off, an old server)."""
    import socket
    from graspaff.runtime.transport.client import parse_hostport
    try:
        with socket.create_connection(parse_hostport(hostport), timeout=timeout) as sock:
            sock.sendall(b'{"q":"info"}\n')
            buf = b""
            while not buf.endswith(b"\n") and len(buf) < 65536:
                chunk = sock.recv(4096)
                if not chunk:
                    break
                buf += chunk
        name = json.loads(buf.decode()).get("schema")
        return name if isinstance(name, str) and name else None
    except (OSError, ValueError, AttributeError):
        return None

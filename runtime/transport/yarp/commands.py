"""The RPC port's commands: a request Bottle in, a reply Bottle out (docs/yarp.md).

A command Bottle is built into the very request object a JSON line holds (``{"q":
"stability", "object": "dvd", ...}``) and answered by :func:`~graspaff.runtime.protocol.
jsonlines.answer_object`, so the names, the checks, the refusals and the answers are the
socket's own; only the spelling differs. Pure: no I/O.

Request: ``COMMAND OBJECT [ACTION...] [MODE] [(network N)] [(schema S)] [(mode M)]``.
OBJECT is a catalog name (``dvd``), a catalog id (``8``), or a list of feature values
in schema order (``(long-wide short ? smooth ?)``) or by name (``((shape long-wide)
(color ?))``); a value is a state name, a 0-based code or ``?`` (unknown). ACTION is one
value per action variable, the same way, or one action name (``large-power/rotate``).

Reply: ``[ok] (q stability) (key value) ...`` — the JSON answer's keys in order, numbers
as numbers (int32, float64), names as strings, true/false as YARP's booleans, a JSON
object as a list of ``(key value)`` pairs (``reply.find("p").asList()->find("stable")``).
A refusal is ``[fail] (q ...) (code N) (error name) (message "...")``: N is the binary
protocol's error code (1..7), 8 for ``schema_mismatch``, 9 for ``bad_bottle``.
"""

from __future__ import annotations

from graspaff.runtime.protocol.jsonlines import answer_object, is_followed, match_name
from graspaff.runtime.protocol.wire import ErrorCode, Layout
from graspaff.runtime.transport.yarp.bottle import BottleError, Vocab

__all__ = ["COMMANDS", "ERROR_CODES", "answer_bottle", "error_bottle", "request_object",
           "to_bottle"]

OK, FAIL, MANY = Vocab("ok"), Vocab("fail"), Vocab("many")
UNKNOWN = ("?", "unknown", "*")

# name -> (arguments, what it answers); the order is the help's
COMMANDS: dict[str, tuple[str, str]] = {
    "stability": ("OBJECT ACTION", "P(goal state | object, action): p (per state), raw "
                  "(fixed point), novel, marginal, default_network, generation"),
    "interval": ("OBJECT ACTION", "credible interval of P(desired state): lo, hi, support, misfit"),
    "pda": ("OBJECT", "PDA over every action (thesis eq. 4): pda (per action), raw, tie"),
    "pea": ("OBJECT", "PEA (thesis eq. 5): action, index, p = P(a | object, desired state)"),
    "best": ("OBJECT", "the action with the highest PDA: action, index, p"),
    "next": ("OBJECT [MODE]", "what to try next with this object (MODE exploit, explore, mix): "
             "action, index, object, reason, mode, gain_bits, score"),
    "next_set": ("(OBJECT ...) [MODE]", "which catalog object (up to 32 in 32 consecutive ids) "
                 "and action to try next"),
    "info": ("", "the table served: format_version, n_networks, default_network, built_at, "
             "networks, sha256, schema, schema_sha256, intervals"),
    "announce": ("OBJECT ACTION", "the robot is about to run this trial (every action "
                 "variable known); acknowledged"),
    "help": ("[COMMAND]", "the commands, or one command's arguments"),
}
OPTIONS = ("network", "schema", "mode")
OPTION_HELP = ("options, at the end as (key value): (network N) a number from 1 or a name, default the "
               "table's default; (schema S) the schema's name or 8+ hex digits of its sha256: "
               "refused (code 8) if the table is for another schema; (mode M) for next")
# the binary protocol's codes, then the YARP port's own
ERROR_CODES = {**{c.name.lower(): int(c) for c in ErrorCode}, "schema_mismatch": 8,
               "bad_bottle": 9}


def _refuse(error: str, message: str) -> ValueError:
    exc = ValueError(message)
    exc.error = error  # type: ignore[attr-defined]
    return exc


def error_bottle(error: str, message: str, q: str | None = None) -> list:
    """``[fail] (q Q) (code N) (error NAME) (message "...")``."""
    out: list = [FAIL]
    if q:
        out.append(["q", q])
    return out + [["code", ERROR_CODES.get(error, ERROR_CODES["bad_bottle"])],
                  ["error", error], ["message", message[:300]]]


def _value(v):
    if isinstance(v, dict):
        return [[str(k), _value(x)] for k, x in v.items()]
    if isinstance(v, (list, tuple)):
        return [_value(x) for x in v]
    if v is None:
        return Vocab("none")
    if isinstance(v, int) and not isinstance(v, bool) and not -(1 << 31) <= v < (1 << 31):
        return float(v)
    return v


def to_bottle(answer: dict) -> list:
    """A JSON answer (``answer_to_json``'s dict, or a refusal) as a reply Bottle."""
    if not answer.get("ok", False):
        error = answer.get("error", "internal")
        return error_bottle("bad_bottle" if error == "bad_json" else error,
                            str(answer.get("message", "")), answer.get("q"))
    return [OK] + [[k, _value(v)] for k, v in answer.items() if k != "ok"]


def _is_unknown(v) -> bool:
    return isinstance(v, str) and v.casefold() in UNKNOWN


def _state(states: tuple[str, ...], var: str, v):
    """A state name (or None = unknown) from a name, a 0-based code or ``?``."""
    if _is_unknown(v):
        return None
    if isinstance(v, bool) or not isinstance(v, (int, str)):
        raise _refuse("value_out_of_range", f"{var} = {v!r}; allowed: a state name "
                      f"({', '.join(states)}), a code 0..{len(states) - 1} or ?")
    if isinstance(v, int):
        if not 0 <= v < len(states):
            raise _refuse("value_out_of_range", f"{var} = {v}; codes 0..{len(states) - 1} "
                          f"({', '.join(states)}) or ?")
        return states[v]
    return v


def _values(names, states, given, what: str) -> dict:
    """``{variable: state name or None}`` from positional values or ``(name value)`` pairs."""
    if given and all(isinstance(g, list) and len(g) == 2 and isinstance(g[0], str) for g in given):
        out: dict = {}
        for key, v in given:
            i = match_name(names, key)
            if i is None:
                raise _refuse("value_out_of_range", f"unknown {what} {key!r}; "
                              f"{what}s: {', '.join(names)}")
            if names[i] in out:
                raise _refuse("value_out_of_range", f"{what} {names[i]!r} given twice")
            out[names[i]] = _state(states[i], names[i], v)
        return out
    if len(given) != len(names):
        raise _refuse("value_out_of_range", f"{len(given)} {what} values; give {len(names)} "
                      f"({' '.join(names)}), each a state name, a code or ?")
    return {n: _state(st, n, v) for n, st, v in zip(names, states, given)}


def _object(v, layout: Layout):
    if isinstance(v, int) and not isinstance(v, bool):
        if not 0 <= v < len(layout.catalog):
            raise _refuse("unknown_object", f"catalog id {v}; the catalog has "
                          f"{len(layout.catalog)} objects (0..{len(layout.catalog) - 1})")
        return layout.catalog[v][0]
    if isinstance(v, str):
        return v
    if isinstance(v, list):
        return _values(layout.object_names, layout.object_states, v, "object feature")
    raise _refuse("value_out_of_range", f"object {v!r}: a catalog name, a catalog id or a "
                  "list of feature values")


_ACTION_NAMES: dict[int, tuple[Layout, list[str]]] = {}


def _action_names(layout: Layout) -> list[str]:
    """Every action's name (``large-power/rotate``), once per layout."""
    hit = _ACTION_NAMES.get(id(layout))
    if hit is None or hit[0] is not layout:
        if len(_ACTION_NAMES) > 64:
            _ACTION_NAMES.clear()
        hit = _ACTION_NAMES[id(layout)] = (layout, [layout.action_name(a)
                                                    for a in range(layout.n_actions)])
    return hit[1]


def _action(args: list, layout: Layout) -> dict:
    if len(args) == 1 and len(layout.action_names) > 1:
        one = args[0]
        if isinstance(one, list):
            args = one
        elif isinstance(one, str) and not _is_unknown(one):
            names = _action_names(layout)
            i = match_name(names, one)
            if i is None:
                raise _refuse("value_out_of_range", f"action {one!r}; give "
                              f"{' '.join(layout.action_names)} or an action name "
                              f"({', '.join(names[:4])}, ...)")
            codes = layout.action_codes(i)
            return {n: st[c] for n, st, c in zip(layout.action_names, layout.action_states, codes)}
    return _values(layout.action_names, layout.action_states, args, "action variable")


def _options(items: list) -> tuple[list, dict]:
    opts: dict = {}
    while items and isinstance(items[-1], list) and len(items[-1]) == 2 \
            and isinstance(items[-1][0], str) and items[-1][0].casefold() in OPTIONS:
        key, value = items.pop()
        key = key.casefold()
        if key in opts:
            raise _refuse("value_out_of_range", f"option ({key} ...) given twice")
        opts[key] = value
    return items, opts


def request_object(items: list, layout: Layout) -> dict | None:
    """The JSON-form request of a command Bottle (None for ``help``); ValueError with an
    ``error`` attribute (a refusal's name) when the Bottle is not a command."""
    if not items:
        raise _refuse("unknown_message", "empty bottle; send help for the commands")
    head = items[0]
    k = match_name(COMMANDS, head) if isinstance(head, str) else None
    if k is None:
        shown = repr(head) if not isinstance(head, str) else repr(str(head))
        raise _refuse("unknown_message", f"unknown command {shown[:60]}; commands: "
                      f"{', '.join(COMMANDS)}")
    cmd = list(COMMANDS)[k]
    if cmd == "help":
        return None
    args, opts = _options(list(items[1:]))
    obj: dict = {"q": "next" if cmd == "next_set" else cmd}
    if "schema" in opts and not isinstance(opts["schema"], str):
        raise _refuse("value_out_of_range", f"(schema {opts['schema']!r}): the schema's name or "
                      "8+ hex digits of its sha256, as a string (quote digits: \"00c0ffee\")")
    for key in ("network", "schema"):
        if key in opts:
            v = opts[key]
            obj[key] = None if _is_unknown(v) else v
    if cmd == "info":
        if args:
            raise _refuse("value_out_of_range", "info takes no arguments")
        return obj
    if not args:
        raise _refuse("value_out_of_range", f"{cmd} needs {COMMANDS[cmd][0]}")
    if cmd in ("next", "next_set"):
        if len(args) > 2:
            raise _refuse("value_out_of_range", f"{cmd} takes {COMMANDS[cmd][0]}")
        mode = opts.get("mode", args[1] if len(args) == 2 else "exploit")
        if len(args) == 2 and "mode" in opts:
            raise _refuse("value_out_of_range", "mode given twice")
        obj["mode"] = mode
        if cmd == "next_set":
            if not isinstance(args[0], list):
                raise _refuse("value_out_of_range", "next_set takes a list of catalog objects: "
                              "(cube dvd ...) or (5 8 ...)")
            obj["object"] = [_object(v, layout) if isinstance(v, int) else v for v in args[0]]
            if not all(isinstance(v, str) for v in obj["object"]):
                raise _refuse("value_out_of_range", "next_set's candidates are catalog names or ids")
        else:
            obj["object"] = _object(args[0], layout)
        return obj
    if "mode" in opts:
        raise _refuse("value_out_of_range", f"(mode ...) is for next and next_set, not {cmd}")
    obj["object"] = _object(args[0], layout)
    if cmd in ("stability", "interval", "announce"):
        if len(args) < 2:
            raise _refuse("value_out_of_range", f"{cmd} needs the action: "
                          f"{' '.join(layout.action_names)} (or an action name)")
        obj["action"] = _action(list(args[1:]), layout)
    elif len(args) > 1:
        raise _refuse("value_out_of_range", f"{cmd} takes {COMMANDS[cmd][0]}, got "
                      f"{len(args)} values")
    return obj


def help_bottle(items: list) -> list:
    """``[many] ("*** Available commands:" stability ...)``, as ``yarp rpc`` lists (and
    tab-completes) them; ``help CMD``: that command's usage."""
    if len(items) > 1 and isinstance(items[1], str):
        k = match_name(COMMANDS, items[1])
        if k is not None:
            name = list(COMMANDS)[k]
            args, what = COMMANDS[name]
            return [MANY, [f"{name} {args}".strip(), what, OPTION_HELP]]
    return [MANY, ["*** Available commands:", *COMMANDS]]


_INFO: list = [None, None]   # [table, its info reply]: a controller asks INFO often (start-up,
                             # every table change), and its answer changes only with the table
                             # (unless it is followed: answer_bottle)


def answer_bottle(items: list | None, responder, error: BottleError | None = None) -> list:
    """The reply Bottle to one request Bottle (never raises)."""
    if error is not None or items is None:
        return error_bottle("bad_bottle", str(error or "no bottle"))
    table, layout, _ = responder.current()
    # a followed table's INFO carries the follower's state and staleness (serve --follow),
    # which change while the table does not: only an unfollowed table's reply is reused
    plain_info = (len(items) == 1 and isinstance(items[0], str) and items[0].casefold() == "info"
                  and not is_followed(responder))
    if plain_info and table is not None and _INFO[0] is table:
        return _INFO[1]
    try:
        obj = request_object(items, layout)
    except ValueError as exc:
        return error_bottle(getattr(exc, "error", "bad_bottle"), str(exc))
    except RecursionError:
        return error_bottle("bad_bottle", "bottle nested too deeply")
    if obj is None:
        return help_bottle(items)
    reply = to_bottle(answer_object(obj, responder))
    if plain_info and table is not None and reply[0] == OK:
        _INFO[:] = [table, reply]
    return reply

"""``graspaff query`` — ask a compiled table about an object (and an action).

Objects and actions on the command line use the thesis's notation: 1-based codes or state
names, ``?`` for unknown::

    graspaff query bottle                          # a catalog object, every action
    graspaff query 2,2,?,1,2 --action 4,1          # codes per feature; grasp 4, probe 1
    graspaff query shape=long-wide,texture=smooth  # missing features are unknown
    graspaff query bottle --action 1,? --network en
    graspaff query bottle --network 2              # networks by name or 1-based index
    graspaff query --info                          # what the table holds
    graspaff query cube --next explore             # what to try next with the cube (NEXT)
    graspaff query --next explore --among cube,dvd # which of them, with which action (NEXT_SET)

The table follows the one location rule (:mod:`graspaff.runtime.table.location`); the answer
names it. Tables print with rich on a terminal when it is installed, plain
otherwise. Standard library and msgpack only: this runs on the controller.
"""

from __future__ import annotations

import argparse
import json

from graspaff.runtime.errors import QueryError, UnknownVariable, ValueOutOfRange
from graspaff.runtime.commands.humane import built_at_text, misfit_line


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("object", nargs="?",
                   help="catalog name, 1-based codes per feature (2,2,?,1,2) or "
                        "feature=state pairs (shape=long-wide,height=?)")
    from graspaff.runtime.table.location import RULE
    p.add_argument("--table", metavar="FILE", help=f"table file (default: {RULE})")
    p.add_argument("--network", help="network name or 1-based index (default: the table's default)")
    p.add_argument("--action", help="one action: 1-based codes (4,1; ? = unknown) or "
                                    "grasp=...,probe=... (default: every action)")
    p.add_argument("--weights", help="custom PDA weights per goal state, e.g. "
                                     "stable=3,unstable=-1,lost=-4 (default: the schema's "
                                     "[goal] weights)")
    from graspaff.runtime.protocol.wire import NEXT_MODES
    p.add_argument("--next", choices=NEXT_MODES, metavar="MODE",
                   help="what to try next with OBJECT (" + ", ".join(NEXT_MODES) + "; the "
                        "robot's NEXT question; default: not asked)")
    p.add_argument("--among", metavar="NAMES",
                   help="with --next: which of these catalog objects (comma-separated, or "
                        "'all'), with which action (NEXT_SET; default: not asked)")
    p.add_argument("--info", action="store_true", help="describe the table and exit")
    p.add_argument("--json", action="store_true", help="machine-readable output")


def parse_spec(table, text: str, role: str) -> list[int | None]:
    """A command-line object/action (1-based codes or state names, ``?`` unknown) as
    0-based codes in schema order."""
    s = table.schema
    vars_ = s.object_vars if role == "object" else s.action_vars
    names = [s.names[v] for v in vars_]
    codes: list[int | None] = [None] * len(vars_)

    def one(k: int, token: str) -> int | None:
        token = token.strip()
        v = vars_[k]
        if token in ("?", "*", "") or token.lower() == "unknown":
            return None
        bins = s.bins[v] if s.bins else None
        if bins is not None:   # a measured feature: a number is a measurement (unit optional)
            from graspaff.runtime.table.bins import parse_measurement
            value = parse_measurement(token, bins.unit)
            if value is not None:
                return bins.code(value)   # NaN, ±inf, outside the range: unknown
        if token.isdigit() and 1 <= int(token) <= s.cards[v]:
            return int(token) - 1
        for c, st in enumerate(s.states[v]):
            if st.lower() == token.lower():
                return c
        from graspaff.runtime.commands.humane import did_you_mean
        hint = did_you_mean(token, s.states[v])
        raise ValueOutOfRange(f"not a state of {names[k]}" + (f"; {hint}" if hint else ""),
                              field=f"{role}.{names[k]}",
                              value=token, allowed=(f"a number in {bins.unit} ({bins.lo:g}..{bins.hi:g}), "
                                                    if bins is not None else f"1..{s.cards[v]}, ")
                              + ", ".join(s.states[v]) + " or ? for unknown")

    parts = [x for x in text.split(",")]
    if "=" in text:
        for part in parts:
            key, sep, val = part.partition("=")
            key = key.strip()
            if not sep or key not in names:
                from graspaff.runtime.commands.humane import did_you_mean
                hint = did_you_mean(key, names)
                raise UnknownVariable(f"not an {role} variable" + (f"; {hint}" if hint else ""),
                                      field=role, value=key, allowed=", ".join(names))
            codes[names.index(key)] = one(names.index(key), val)
        return codes
    if len(parts) != len(vars_):
        raise QueryError(f"expected {len(vars_)} comma-separated values ({', '.join(names)})",
                         field=role, value=text)
    return [one(k, t) for k, t in enumerate(parts)]


def _object(table, text: str):
    if text in table.schema.catalog:
        return text
    if "," in text or "=" in text or len(table.schema.object_vars) == 1:
        return parse_spec(table, text, "object")
    from graspaff.runtime.errors import UnknownObject
    from graspaff.runtime.commands.humane import did_you_mean
    names = sorted(table.schema.catalog)
    hint = did_you_mean(text, names)
    raise UnknownObject("not in the table's catalog" + (f"; {hint}" if hint else ""),
                        field="object", value=text, allowed=", ".join(names) or "(empty catalog)")


def _binned(table, obj) -> dict:
    """The state each measured feature of the query fell in, with the table's cut points."""
    s = table.schema
    if not table.measured or not isinstance(obj, list):
        return {}
    out = {}
    for k, i in enumerate(s.object_vars):
        b = s.bins[i]
        if b is not None:
            out[s.names[i]] = {"state": None if obj[k] is None else s.states[i][obj[k]],
                               "cuts": ", ".join(f"{c:g}" for c in b.cuts) or "none",
                               "unit": b.unit, "origin": b.origin,
                               # a state past the last bin: given as a code, never measured
                               "reached": obj[k] is None or obj[k] <= len(b.cuts),
                               "bins": len(b.cuts) + 1, "states": len(s.states[i])}
    return out


def _weights(table, text: str | None):
    if text is None:
        return None
    out = {}
    for part in text.split(","):
        key, sep, val = part.partition("=")
        try:
            out[key.strip()] = float(val)
        except ValueError:
            raise ValueOutOfRange("a weight must be a number", field=f"weights.{key.strip()}",
                                  value=val, allowed="state=number pairs, e.g. "
                                  + ",".join(f"{st}={w:g}" for st, w in
                                             zip(table.schema.goal_states, table.schema.weights))) from None
        if not sep:
            raise ValueOutOfRange("expected state=number", field="weights", value=part)
    return out


def answer_settings(table) -> dict:
    """What an unknown object feature means and PEA's action prior, as the table was built
    (``provenance.params``; a table from before these settings existed was built with
    ``independent`` and ``design``)."""
    params = table.provenance.get("params") or {}
    return {"unknown": params.get("unknown", "independent"),
            "pea_prior": params.get("pea_prior", "design")}


def _network_settings(table, net: int) -> dict:
    """``unknown`` and ``pea_prior`` of one network (its own record, else the table's)."""
    rec = (table.network_info(net).get("settings") or {}).get("unknown") or {}
    wide = answer_settings(table)
    return {"unknown": rec.get("unknown", wide["unknown"]),
            "pea_prior": rec.get("pea_prior", wide["pea_prior"])}


def info(table) -> dict:
    """Plain-data description of a table (what ``--info`` prints)."""
    p = table.provenance
    table_wide = answer_settings(table)
    nets = []
    for i, name in enumerate(table.networks):
        meta = table.network_info(i)
        st = meta["structure"]
        g = table.schema.goal_index
        if "parents" in st:
            parents = [table.schema.names[j] for j in st["parents"][g]]
        else:
            parents = f"ensemble of {len(st.get('members', []))} DAGs"
        rec = (meta.get("settings") or {}).get("unknown") or {}
        # the misfit flags: how many entries are flagged, of how many checked (None: the
        # network stores no intervals, so no flags)
        mis = None
        if "interval" in meta["blocks"]:
            checked = ((meta.get("settings") or {}).get("misfit") or {}).get("checked")
            mis = {"flagged": table.misfit_count(i), "checked": checked}
        nets.append({"index": i + 1, "name": name, "method": meta["method"],
                     "goal_parents": parents, "default": i == table.default_network,
                     **_network_settings(table, i), "unknown_fallback": rec.get("fallback"),
                     "misfit": mis})
    return {"source": table.source, "format_version": table.format_version,
            "sha256": table.checksum.hex(), "size": table.size,
            "built_at": table.built_at, "built_at_text": built_at_text(table.built_at),
            "schema": table.schema.name,
            "n_trials": p["n_trials"], "trials_sha256": p["trials_sha256"],
            "compiler_version": p["compiler_version"], "seed": p["seed"],
            "scale": table.scale, **table_wide, "networks": nets,
            "catalog": sorted(table.schema.catalog), "follow": follow_info(table),
            **({"measured": {n: dict(m) for n, m in table.measured_meta.items()}}
               if table.measured else {})}


def follow_info(table) -> dict | None:
    """A followed table's staleness (``graspaff follow`` writes TABLE.follow.json beside
    it): the last label in this table against the store's newest as the follower last saw
    it; ``None`` for a table nobody follows. The figures are the server's INFO staleness
    (:func:`.supervise.staleness`) under this command's names: the table is the one read."""
    from graspaff.runtime.commands.supervise import staleness
    s = staleness(table.source, table)
    seen = ("store_newest_trial", "store_newest_at", "store_reachable", "checked_s_ago")
    if not isinstance((table.provenance.get("params") or {}).get("update"), dict) and all(
            s[k] is None for k in seen):
        return None
    return {"table_last_trial": s["served_last_trial"], "table_last_at": s["served_last_at"],
            **{k: s[k] for k in seen}}


def follow_line(f: dict) -> str:
    """One line on a followed table's staleness (``query --info``)."""
    last, newest = f.get("table_last_trial"), f.get("store_newest_trial")
    text = f"followed: last label in this table #{last} ({f.get('table_last_at') or '?'})"
    if newest is None:
        return text + "; no follower status beside it (is 'graspaff follow' running?)"
    ago = f.get("checked_s_ago")
    text += (f"; the store's newest #{newest} ({f.get('store_newest_at') or '?'}), seen "
             f"{ago:.1f} s ago" if ago is not None else "")
    if f.get("store_reachable") is False:
        text += "; the store is unreachable (the table waits for it)"
    elif last is not None and newest > last:
        text += f"; the table is behind by {newest - last} trial id(s)"
    else:
        text += "; current"
    return text


_UNKNOWN_TEXT = {"independent": "marginalised under the network's own distribution",
                 "catalog": "over the trials' objects that share the known features"}
_PEA_TEXT = {"uniform": "ranks actions by P(goal state | o, a)",
             "design": "weighs actions by how often the trials tried them"}


def _print_info(d: dict) -> None:
    from graspaff.console import print_table
    print(f"{d['source']} (from {d.get('table_rule', '--table')}): table format v{d['format_version']}, {d['size']} bytes, sha256 "
          f"{d['sha256'][:16]}…")
    print(f"schema {d['schema']!r}; {d['n_trials']} trials; build time {d['built_at_text']}; "
          f"graspaff {d['compiler_version']} (seed {d['seed']}); fixed point 1/{d['scale']}")
    print(f"unknown features: {d['unknown']} ({_UNKNOWN_TEXT.get(d['unknown'], '?')}); "
          f"PEA prior: {d['pea_prior']} ({_PEA_TEXT.get(d['pea_prior'], '?')})")
    for name, m in d.get("measured", {}).items():
        on = m.get("learned_on")
        print(f"measured {name} ({m['unit']}, range {m['range'][0]:g}..{m['range'][1]:g}): cut "
              f"points {', '.join(f'{c:g}' for c in m['cuts']) or 'none'} ({m['origin']}"
              + (f", on {on['n_trials']} trials" if on else "") + "); a value on a cut point "
              "is the state above it, NaN or outside the range unknown")
    rows = []
    for n in d["networks"]:
        pa = n["goal_parents"] if isinstance(n["goal_parents"], str) else ", ".join(n["goal_parents"]) or "none"
        m = n["misfit"]
        mis = ("—" if m is None else f"{m['flagged']}" if m["checked"] is None
               else f"{m['flagged']} of {m['checked']}")
        rows.append([n["index"], n["name"] + (" (default)" if n["default"] else ""), n["method"], pa,
                     n["unknown"] + (" (fallback)" if n["unknown_fallback"] else ""), mis])
    print_table(["#", "network", "method", "goal parents", "unknown", "misfit"], rows,
                align="rllllr")
    if any(n["misfit"] for n in d["networks"]):
        print("misfit: entries whose own trials disagree with the network's answer, of the "
              "fully known points with trials checked (docs/method.md)")
    for n in d["networks"]:
        if n["unknown_fallback"]:
            print(f"{n['name']}: {n['unknown_fallback']}; answers with unknown = independent")
    print("catalog: " + " ".join(d["catalog"]))
    if d.get("follow"):
        print(follow_line(d["follow"]))


def run(args: argparse.Namespace) -> int:
    from graspaff.runtime.commands.humane import network_from_arg
    from graspaff.runtime.table.location import table_for_reading
    from graspaff.runtime.table.lookup import load_table

    where = table_for_reading(args.table)
    table = load_table(where.path)
    if args.info:
        d = info(table)
        d["table_rule"] = where.source
        print(json.dumps(d, indent=2)) if args.json else _print_info(d)
        return 0
    if args.among is not None and args.next is None:
        raise QueryError("--among names the candidates of --next", field="--among",
                         value=args.among, allowed="--next exploit|explore|mix --among NAMES")
    if args.next is not None:
        return _ask_next(table, where, args)
    if not args.object:
        raise QueryError("give an object (catalog name, codes or feature=state pairs) or --info",
                         field="object", allowed=", ".join(sorted(table.schema.catalog)))
    network = network_from_arg(args.network, table.networks)
    net = table.network_index(network)
    obj = _object(table, args.object)
    weights = _weights(table, args.weights)
    s = table.schema
    if args.action is not None:
        codes = parse_spec(table, args.action, "action")
        # a fully known action is one of the table's actions: its PDA and PEA are shown too
        known = {tuple(table.action_codes(i)): i for i in range(table.n_actions)} \
            if None not in codes else {}
        actions = [known.get(tuple(codes), codes)]
    else:
        actions = list(range(table.n_actions))
    pda = table.pda(obj, net, weights)
    rows = []
    for a in actions:
        st = table.stability(obj, a, net)
        label = (table.action_label(a) if isinstance(a, int) else
                 "/".join("?" if c is None else s.states[v][c] for v, c in zip(s.action_vars, a)))
        iv = table.interval(obj, a, net)
        rows.append({"action": label, "probs": dict(zip(s.goal_states, st.probs)),
                     "interval": list(iv) if iv is not None else None,
                     "misfit": table.misfit(obj, a, net) if iv is not None else None,
                     "support": st.support, "novel": st.novel,
                     "pda": pda[a] if isinstance(a, int) else None,
                     "pea": table.pea_probs(obj, net)[a] if isinstance(a, int) else None})
    best, best_p = table.best_action(obj, net)
    if weights is not None:
        best = max(range(len(pda)), key=lambda i: (pda[i], -i))
        best_p = pda[best]
    pea_a, pea_p = table.pea(obj, net)
    ties = table.best_actions(obj, net) if weights is None else ()
    out = {"table": str(where.path), "table_rule": where.source,
           "object": args.object, "network": table.networks[net], "rows": rows,
           "best_action": table.action_label(best), "best_pda": best_p,
           "pea_action": table.action_label(pea_a), "pea": pea_p,
           "all_tied": len(ties) == table.n_actions,
           "tied_with": [table.action_label(a) for a in ties if a != best],
           "support": table.support(obj, None, net), **_network_settings(table, net)}
    binned = _binned(table, obj)
    if binned:
        out["measured"] = binned
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"table: {where}")
    print(f"{args.object} — network {table.networks[net]} (goal {s.goal})")
    for name, b in binned.items():
        # no cut point learned: one state for every value (not "cut points none mm")
        cuts = (f"cut points {b['cuts']} {b['unit']}" if b["cuts"] != "none"
                else "no cut points: every value in one state")
        print(f"  {name}: {b['state'] or 'unknown'} ({cuts}, {b['origin']})")
        if not b["reached"]:
            print(f"  {name}: no measured value falls in {b['state']}: the cut points use "
                  f"{b['bins']} of its {b['states']} states, and this answer is the prior's")
    from graspaff.console import print_table
    # the note column only when it says something
    novel = any(r["novel"] or r["misfit"] for r in rows)
    has_iv = any(r["interval"] is not None for r in rows)
    desired = s.goal_states[s.goal_state]
    level = f"{table.interval_level:.0%}"
    body = []
    for r in rows:
        iv = ([f"{r['interval'][0]:.3f}–{r['interval'][1]:.3f}" if r["interval"] else ""]
              if has_iv else [])
        body.append([r["action"], *(f"{p:.4f}" for p in r["probs"].values()), *iv, r["support"],
                     "" if r["pda"] is None else f"{r['pda']:.4f}",
                     "" if r["pea"] is None else f"{r['pea']:.4f}"]
                    + ([", ".join(w for w, on in (("novel", r["novel"]), ("MISFIT", r["misfit"]))
                                  if on)] if novel else []))
    head = ["action", *s.goal_states] + ([f"{desired} {level} interval"] if has_iv else [])
    print_table(head + ["support", "PDA", "PEA"] + (["note"] if novel else []), body,
                align="l" + "r" * (len(s.goal_states) + 3 + has_iv) + "l")
    if has_iv:
        print(f"interval: the {level} credible interval of P({desired} | action, object) under the "
              f"posterior of the network's parameters and structure; support: trials that match "
              f"the query on every variable the answer depends on")
    for r in rows:
        if r["misfit"]:
            print(misfit_line(r["action"]))
    from graspaff.runtime.commands.humane import tie_note
    tie = tie_note(out["tied_with"], all_tied=out["all_tied"])
    tie = f" {tie}" if tie else ""
    print(f"best action (PDA): {out['best_action']}  {best_p:.4f}{tie}")
    print(f"PEA: {out['pea_action']}  P(a | o, {s.goal_states[s.goal_state]}) = {pea_p:.4f}")
    print(f"unknown features: {out['unknown']}; PEA prior: {out['pea_prior']} "
          f"(graspaff query --info explains)")
    if out["support"] == 0:
        print("novel: no training trial supports this object; the answer rests on the prior")
    return 0


def _ask_next(table, where, args) -> int:
    """``--next MODE`` (NEXT for OBJECT, NEXT_SET for ``--among``): the server's answer,
    computed in process by the same responder ``serve`` runs."""
    from graspaff.runtime.commands.cmd_client import next_set_requests, pick_next_set
    from graspaff.runtime.commands.humane import network_from_arg
    from graspaff.runtime.protocol import codec as P
    from graspaff.runtime.protocol.jsonlines import answer_to_json
    from graspaff.runtime.protocol.identity import protocol_problem
    from graspaff.runtime.protocol.responder import Responder, layout_of_table
    from graspaff.runtime.commands.answer_text import describe_answer
    from graspaff.runtime.protocol.answer import Answer
    problem = protocol_problem(table)
    if problem:
        raise QueryError(f"--next asks the robot's question, but this table cannot answer it: "
                         f"{problem}", field="--next")
    if not table.has_next:
        raise QueryError("this table stores no next-trial choice: build it without "
                         "--no-next-trial", field="--next")
    layout = layout_of_table(table)
    network = network_from_arg(args.network, table.networks)
    mode = P.NEXT_MODES.index(args.next)
    if args.among is not None:
        if args.object:
            raise QueryError("give OBJECT or --among, not both", field="--among", value=args.among)
        names = [] if args.among.strip().lower() == "all" else \
            [n.strip() for n in args.among.split(",") if n.strip()]
        reqs = next_set_requests(names, layout, mode=mode, network=network)
        what = f"next among {args.among}"
    else:
        if not args.object:
            raise QueryError("--next needs an object (or --among NAMES for a set)", field="object",
                             allowed=", ".join(sorted(table.schema.catalog)))
        obj = _object(table, args.object)
        kw = ({"object_id": layout.catalog_id(obj)} if isinstance(obj, str)
              else {"features": tuple(obj)})
        reqs = [P.NextRequest(seq=0, network=network, mode=mode, **kw)]
        what = f"next for {args.object}"
    responder = Responder(table)
    answers = [Answer(r, tuple(responder.answer(r))) for r in reqs]
    ans = pick_next_set(answers, mode) if args.among is not None else answers[0]
    if args.json:
        print(json.dumps({"table": str(where.path), "table_rule": where.source,
                          **answer_to_json(ans, layout)}, indent=2))
    else:
        print(f"table: {where}")
        net = table.networks[table.network_index(network)]
        print(f"{what} — network {net} ({args.next}): {describe_answer(ans, layout)}")
    return 0 if ans.error is None else 1      # as the client: the question was refused

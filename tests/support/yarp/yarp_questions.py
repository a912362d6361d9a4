"""Sampled questions for the YARP port: each as the text a user types into ``yarp rpc``
and as the JSON-lines request object it means, built independently from a layout (any
schema), with unknowns, catalog names and ids, feature lists by position and by name,
codes and state names, networks by index and by name, every mode, and refusals."""

from __future__ import annotations

import random

from graspaff.runtime.protocol.wire import NEXT_MODES


def _word(text: str) -> str:
    """A name as yarp rpc's text parser keeps it a string (quoted unless a plain word)."""
    plain = text[:1].isalpha() and all(c.isalnum() or c in "_-." for c in text)
    return text if plain and text not in ("true", "false", "null") else '"' + text + '"'


def _value(rng, states, var_name):
    """(text, state name or None): a state by name or code, or unknown."""
    k = rng.randrange(len(states) + 1)
    if k == len(states):
        return "?", None
    if rng.random() < 0.5:
        return str(k), states[k]
    return _word(states[k]), states[k]


def _object(rng, layout):
    """(text, JSON object spec)."""
    r = rng.random()
    if layout.catalog and r < 0.35:
        i = rng.randrange(len(layout.catalog))
        name = layout.catalog[i][0]
        return (str(i) if rng.random() < 0.5 else _word(name)), name
    vals = [_value(rng, st, n) for n, st in zip(layout.object_names, layout.object_states)]
    spec = {n: v for n, (_, v) in zip(layout.object_names, vals)}
    if rng.random() < 0.5:
        return "(" + " ".join(t for t, _ in vals) + ")", spec
    keep = [(n, t) for n, (t, _) in zip(layout.object_names, vals) if t != "?" or rng.random() < 0.5]
    spec = {n: spec[n] for n in layout.object_names}
    if not keep:
        return "(" + " ".join(t for t, _ in vals) + ")", spec
    return "(" + " ".join(f"({_word(n)} {t})" for n, t in keep) + ")", spec


def _action(rng, layout):
    if rng.random() < 0.25:
        a = rng.randrange(layout.n_actions)
        codes = layout.action_codes(a)
        spec = {n: st[c] for n, st, c in zip(layout.action_names, layout.action_states, codes)}
        if len(layout.action_names) > 1:
            return _word(layout.action_name(a)), spec
    vals = [_value(rng, st, n) for n, st in zip(layout.action_names, layout.action_states)]
    return " ".join(t for t, _ in vals), {n: v for n, (_, v) in zip(layout.action_names, vals)}


def _network(rng, networks):
    r = rng.random()
    if r < 0.5:
        return "", None
    i = rng.randrange(len(networks))
    if r < 0.75:
        return f" (network {i})", i
    return f" (network {_word(networks[i])})", networks[i]


def sample(layout, networks, n: int, seed: int = 0):
    """``n`` pairs ``(yarp rpc text, JSON request object)``; a refusal the JSON form cannot
    say (a catalog id, a code) is ``{"fail": code}``."""
    rng = random.Random(seed)
    kinds = ["stability", "pda", "pea", "best", "info", "refusal"]
    if layout.intervals:
        kinds.append("interval")
    if layout.next_trial:
        kinds += ["next", "next_set"]
    out = []
    for _ in range(n):
        kind = rng.choice(kinds)
        if kind == "info":
            out.append(("info", {"q": "info"}))
            continue
        if kind == "refusal":
            r = rng.randrange(4)
            if r == 0:
                out.append(("frobnicate 1 2", {"fail": 1}))
            elif r == 1:
                out.append((f"pda {len(layout.catalog) + rng.randrange(5)}", {"fail": 6}))
            elif r == 2:
                codes = " ".join(str(len(st) + 1) for st in layout.object_states)
                out.append((f"pea ({codes})", {"fail": 3}))
            else:
                out.append(("best nosuchobject_xyz", {"q": "best", "object": "nosuchobject_xyz"}))
            continue
        net_text, net = _network(rng, networks)
        if kind == "next_set":
            if not layout.catalog:
                continue
            ids = sorted(rng.sample(range(min(32, len(layout.catalog))),
                                    rng.randint(1, min(4, len(layout.catalog)))))
            mode = rng.choice(NEXT_MODES)
            names = [layout.catalog[i][0] for i in ids]
            text = "next_set (" + " ".join(str(i) if rng.random() < 0.5 else _word(layout.catalog[i][0])
                                           for i in ids) + f") {mode}" + net_text
            obj = {"q": "next", "object": names, "mode": mode}
            if net is not None:
                obj["network"] = net
            out.append((text, obj))
            continue
        o_text, o_spec = _object(rng, layout)
        obj = {"q": kind, "object": o_spec}
        text = f"{kind} {o_text}"
        if kind in ("stability", "interval"):
            a_text, a_spec = _action(rng, layout)
            text += " " + a_text
            obj["action"] = a_spec
        if kind == "next":
            mode = rng.choice(NEXT_MODES)
            if rng.random() < 0.5:
                text += f" {mode}"
            else:
                text += f" (mode {mode})"
            obj["mode"] = mode
        if net is not None:
            obj["network"] = net
        out.append((text + net_text, obj))
    return out

"""One conformance case: a generated schema and data set through build, pgmpy, C, DBC, sockets.

:func:`build_case` runs ``graspaff build`` in-process on the case's files (the real command
line, so a traceback is an exception here and a refusal is exit 2 with one line on stderr)
and records the networks it learned. The checks then compare the built table against
independent references:

* :func:`check_pgmpy` — every network's answer equals pgmpy's variable elimination on the
  network as exported to BIF and read back, within one fixed-point unit, on seeded queries
  with unknowns (``unknown = independent``: the network's own marginal, what VE computes);
  an ensemble (``bma``) against the weighted sum of its members' VE answers;
* :func:`check_intervals` — every stored interval holds its own point answer;
* :func:`check_c` — the C export equals the Python runtime on every point and on seeded
  frames (skipped by the caller without a host compiler), with a few chosen misfit flags
  added per network so that INTERVAL's MISFIT bit is compared on every schema shape;
* :func:`check_dbc` — the schema's DBC loads in cantools and decodes the bridge's answers as
  the codec does;
* :func:`check_serve` — a socket server on the table answers a TCP client as the runtime.

DP+MCMC runs short chains here (:data:`FAST_MCMC`): the suite is about every code path on
every schema shape, not about the sampler's convergence, which has its own tests.
"""

from __future__ import annotations

import contextlib
import io
import random
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from conformance.generate import random_queries, write_case
from graspaff.schema import Schema, load_schema

FAST_MCMC = {"chains": 2, "samples": 300, "tol": 0.0, "burn_in": 100}


@dataclass
class Case:
    """What :func:`build_case` produced."""

    seed: int
    schema: Schema
    folder: Path
    code: int
    stderr: str
    table_path: Path
    models: dict = field(default_factory=dict)
    table: object = None

    @property
    def refused(self) -> bool:
        return self.code != 0


@contextlib.contextmanager
def _fast_mcmc_and_recorder(models: dict):
    import graspaff.compiler.tabulate as B
    import graspaff.compiler.learn.structure as S
    saved_opts, saved_learn = dict(S._MCMC_OPTIONS), B.learning.learn_models

    def recording(*args, **kw):
        out = saved_learn(*args, **kw)
        models.update({name: m for name, (m, _, _) in out.items()})
        return out

    S._MCMC_OPTIONS.update(FAST_MCMC)
    B.learning.learn_models = recording
    try:
        yield
    finally:
        S._MCMC_OPTIONS.clear()
        S._MCMC_OPTIONS.update(saved_opts)
        B.learning.learn_models = saved_learn


def build_case(folder: Path, seed: int, n_trials: int = 300, *, extra: tuple[str, ...] = (),
               **limits) -> Case:
    """Write the case of ``seed`` into ``folder`` and run ``graspaff build`` on it."""
    from graspaff.cli import main
    from graspaff.runtime.table.lookup import load_table
    folder.mkdir(parents=True, exist_ok=True)
    sp, tp = write_case(folder, seed, n_trials, **limits)
    out = folder / "table.msgpack"
    models: dict = {}
    err, std = io.StringIO(), io.StringIO()
    with _fast_mcmc_and_recorder(models), contextlib.redirect_stderr(err), \
            contextlib.redirect_stdout(std):
        code = main(["build", "--schema", str(sp), "--data", str(tp), "--table", str(out), "-q",
                     "--built-at", "0", *extra])
    case = Case(seed, load_schema(sp), folder, code, err.getvalue(), out, models)
    if code == 0:
        case.table = load_table(out)
    return case


def _evidence(schema: Schema, obj, act) -> dict[int, int]:
    ev = {v: c for v, c in zip(schema.object_vars, obj) if c is not None}
    ev.update({v: c for v, c in zip(schema.action_vars, act) if c is not None})
    return ev


def _ve(net, queries, *, bif: bool = False) -> np.ndarray:
    """pgmpy VE of P(goal | evidence) on ``net`` exported to pgmpy (with ``bif``: written as
    BIF text and read back — pgmpy's BIF reader costs seconds, so once per case)."""
    from pgmpy.inference import VariableElimination
    from graspaff.compiler.pgmpy_adapter import bif_text, read_bif, to_pgmpy
    model = read_bif(bif_text(net)) if bif else to_pgmpy(net)
    schema = net.schema
    goal = schema.goal
    states = list(schema.variables[schema.goal_index].state_names)
    ve = VariableElimination(model)
    out = []
    for ev in queries:
        f = ve.query([goal], evidence={schema.names[v]: schema.variables[v].state_names[c]
                                       for v, c in ev.items()}, show_progress=False)
        names = f.state_names[goal]
        out.append([float(f.values[names.index(s)]) for s in states])
    return np.array(out)


def check_pgmpy(case: Case, n_queries: int = 16) -> int:
    """Compare every network on seeded queries; returns the number of comparisons."""
    from graspaff.compiler.learn.params import Ensemble
    t, schema = case.table, case.schema
    qs = random_queries(schema, case.seed, n_queries)
    evs = [_evidence(schema, o, a) for o, a in qs]
    unit = 1.0 / t.scale + 1e-9
    done = 0
    for k, (name, model) in enumerate(case.models.items()):
        if isinstance(model, Ensemble):
            ref = sum(w * _ve(m, evs) for w, m in model.members)
        else:
            ref = _ve(model, evs, bif=k == 0)
        for (obj, act), want in zip(qs, ref):
            got = np.array(t.stability(list(obj), list(act), network=name).probs)
            gap = float(np.abs(got - want).max())
            assert gap <= unit, (f"seed {case.seed} network {name} at object {obj} action "
                                 f"{act}: runtime {got} pgmpy {want} (gap {gap:.2e})")
            done += 1
    return done


def _ext_codes(t, role: str):
    n = t.n_object_points if role == "object" else t.n_action_points
    return [list(t.ext_codes(k, role)) for k in range(n)]


def check_intervals(case: Case, limit: int = 20_000) -> int:
    """Every stored interval holds its own point answer (raw units), on all points or on a
    seeded sample of ``limit`` (object, action) points; returns the points checked."""
    t = case.table
    if not t.has_intervals:
        return 0
    g = t.schema.goal_state if hasattr(t.schema, "goal_state") else case.schema.goal_state
    pairs = [(o, a) for o in range(t.n_object_points) for a in range(t.n_action_points)]
    if len(pairs) > limit:
        pairs = random.Random(case.seed).sample(pairs, limit)
    n = 0
    for k in range(len(t.networks)):
        if "interval" not in t.network_info(k)["blocks"]:
            continue
        for o, a in pairs:
            lo, hi = t.interval_raw(o, a, k)
            p = t.stability_raw(o, a, k)[g]
            assert lo <= p <= hi, (f"seed {case.seed} network {t.networks[k]} point {o},{a}: "
                                   f"answer {p} outside its interval [{lo}, {hi}]")
            n += 1
    return n


def check_c(case: Case, folder: Path, n_frames: int = 2000, max_points: int = 6000) -> int:
    """The C export against the runtime: every point (tables up to ``max_points`` object ×
    action points) and ``n_frames`` seeded frames; returns 1 when compared, 0 when the table
    is above ``max_points`` (frames are still compared)."""
    import export_c_support as S
    from misfit_support import known_keys, with_flags
    from graspaff.compiler.emit.export_c import generate, write_export
    from graspaff.runtime.table import format as fmt
    from graspaff.runtime.table.lookup import loads_table
    data = case.table_path.read_bytes()
    t = case.table
    if t.has_intervals:
        # the misfit flag on every schema shape: the build's own flags plus a few seeded
        # ones per network (the rule may flag none on a small generated data set)
        flags = {}
        for k in range(len(t.networks)):
            flags[k] = sorted(set(t.misfit_entries(k)) | set(known_keys(t, 3, case.seed + k)))
        data = with_flags(data, flags)
        t = loads_table(data)
    contents = fmt.decode_table(data)
    export = generate(contents, "gen", next_trial=t.has_next, intervals=True)
    write_export(export, folder)
    exe = S.build_harness(S.compiler(), folder, "gen")
    compared = 0
    if t.n_object_points * t.n_action_points <= max_points:
        got = S.run(exe, "points")
        want = S.expected_points(t, by_codes=False) + S.expected_points(t, by_codes=True)
        assert got == want, f"seed {case.seed}: C points differ from the runtime"
        compared = 1
    frames = S.random_frames(t, 0x600, n_frames, case.seed)
    if t.has_intervals:   # INTERVAL at every flagged entry, and at the next action point
        n_a = t.n_action_points
        for k in range(len(t.networks)):
            for o, a0 in t.misfit_entries(k):
                for a in (a0, (a0 + 1) % n_a):
                    nib = [15 if c is None else c
                           for c in t.ext_codes(o, "object") + t.ext_codes(a, "action")]
                    frames.append((0x606, 8, S._frame(k, k, 0xFF, nib)))
    got, want = S.c_answers(exe, frames), S.python_answers(t, frames, 0x600)
    if t.has_intervals:
        assert any(ans and ans[0][0] == 0x616 and ans[0][1][1] & 0x04 for ans in got), \
            f"seed {case.seed}: no INTERVAL answer carried the MISFIT bit"
    bad = [(f, g, w) for f, g, w in zip(frames, got, want) if g != w]
    assert not bad, f"seed {case.seed}: {len(bad)} of {len(frames)} frames differ, first {bad[0]}"
    return compared


def check_dbc(case: Case, n_frames: int = 300) -> int:
    """The schema's DBC decodes the bridge's answers as the codec does; returns frames."""
    import cantools
    import export_c_support as S
    from graspaff.runtime.protocol import codec as P
    from graspaff.runtime.protocol.dbc import render_dbc
    layout = P.Layout.from_schema(case.table.schema)
    db = cantools.database.load_string(render_dbc(layout, 0x600), database_format="dbc")
    frames = S.random_frames(case.table, 0x600, n_frames, case.seed)
    specs = P.message_specs(layout)
    n = 0
    for answer in S.python_answers(case.table, frames, 0x600):
        for can_id, data in answer:
            off = can_id - 0x600
            got = db.decode_message(can_id, data, decode_choices=False, scaling=False)
            spec = specs[off]
            want = P.unpack(spec, data)
            mux = [f for f in spec.fields if f.kind == "mux"]
            if mux:
                sel = want[mux[0].name]
                want = {f.name: want[f.name] for f in spec.fields if f.mux in (None, sel)}
            assert got == P.signal_values(spec, want), f"seed {case.seed}: DBC decodes {off:#x} otherwise"
            n += 1
    return n


def check_serve(case: Case, n_queries: int = 24) -> int:
    """A TCP client against a socket server on the table; returns questions asked."""
    from graspaff.runtime.protocol import codec as P
    from graspaff.runtime.protocol.fastpath import rescale
    from graspaff.runtime.protocol.wire import PROB_MAX
    from graspaff.runtime.transport.client import TcpClient
    from graspaff.runtime.transport.server import ServerConfig, ServerThread, SocketServer
    t = case.table
    layout = P.Layout.from_schema(t.schema)
    srv = ServerThread(SocketServer(t, ServerConfig(tcp_port=0, udp_port=0))).start()
    try:
        with TcpClient(*srv.server.tcp_address, layout) as c:
            qs = random_queries(case.schema, case.seed + 1, n_queries)
            reqs = [P.StabilityRequest(seq=0, features=tuple(o), action=tuple(a)) for o, a in qs]
            answers = c.ask_many(reqs, window=16)
            target = (1 << layout.prob_bits) - 1     # the wire's scale (u8 for 4+ states)
            for (o, a), ans in zip(qs, answers):
                want = rescale(t.stability(list(o), list(a)).raw, t.scale, target)
                assert ans.responses[0].probs == want, \
                    f"seed {case.seed}: served answer differs at {o} {a}"
            if t.has_intervals:
                for o, a in qs[:4]:
                    iv = c.ask(P.IntervalRequest(seq=0, features=tuple(o), action=tuple(a)))
                    lo, hi = t.interval_raw(t.object_index(list(o)), t.action_index(list(a)),
                                            t.default_network)
                    got = iv.responses[0]
                    assert (got.lo, got.hi) == (rescale((lo,), t.scale, PROB_MAX)[0],
                                                rescale((hi,), t.scale, PROB_MAX)[0])
            info = c.ask(P.InfoRequest(seq=0))
            assert info.info.n_networks == len(t.networks)
    finally:
        srv.stop()
    return len(qs)


def one_line_refusal(case: Case) -> None:
    """A refused build said why in one line, prefixed by the command, and wrote nothing."""
    lines = [ln for ln in case.stderr.splitlines() if ln.strip()]
    assert case.code == 2, (case.code, case.stderr)
    assert len(lines) == 1 and lines[0].startswith("graspaff build: "), case.stderr
    assert not case.table_path.exists()

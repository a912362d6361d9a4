"""The one module that talks to pgmpy: conversions, BIF/XMLBIF export, reference answers.

Everything downstream works on plain numpy arrays (:mod:`~graspaff.compiler.learn.params`);
pgmpy is used for what it is good at and trusted for — file formats other tools open
(GeNIe, SamIam, pgmpy itself) and an independent implementation to check our parameters
and inference against. pgmpy takes seconds to import, so it is imported inside the
functions, never at module import time.
"""

from __future__ import annotations

import re
from typing import Iterable, Mapping, Sequence

import numpy as np

from graspaff.compiler.dataset import Dataset
from graspaff.compiler.learn.params import Network, effective_parents, rows_for_node
from graspaff.errors import GraspaffError

__all__ = ["ExportError", "bif_text", "cpt_from_pgmpy", "pgmpy_bdeu_cpts", "read_bif", "read_xmlbif", "reference_goal_queries",
           "to_pgmpy", "variable_elimination_queries", "xml_name", "xmlbif_text"]


def _state_names(schema) -> dict[str, list[str]]:
    return {v.name: list(v.state_names) for v in schema.variables}


def xml_name(text: str) -> str:
    """``text`` as an XMLBIF-safe identifier: letters, digits and ``_``, starting with a
    letter (XMLBIF's rule; pgmpy would rename silently, with a warning per name)."""
    out = re.sub(r"[^A-Za-z0-9_]", "_", text)
    return out if out[:1].isalpha() else "s_" + out


def _xml_names(schema) -> tuple[list[str], dict[str, list[str]]]:
    names = [xml_name(n) for n in schema.names]
    states = {xml_name(v.name): [xml_name(s) for s in v.state_names] for v in schema.variables}
    if len(set(names)) != len(names) or any(len(set(s)) != len(s) for s in states.values()):
        raise ExportError(f"schema {schema.name!r}: variable or state names collide once made "
                          f"XMLBIF-safe (letters, digits, '_'); rename them")
    return names, states


class ExportError(GraspaffError):
    """A network cannot be written in the requested format as named."""


def to_pgmpy(net: Network, *, xml_safe: bool = False):
    """The network as a checked ``pgmpy.models.DiscreteBayesianNetwork`` (named states).

    ``xml_safe`` renames variables and states with :func:`xml_name` (for XMLBIF).
    """
    from pgmpy.factors.discrete import TabularCPD
    from pgmpy.models import DiscreteBayesianNetwork

    schema = net.schema
    if xml_safe:
        names, states = _xml_names(schema)
    else:
        names, states = list(schema.names), _state_names(schema)
    model = DiscreteBayesianNetwork()
    model.add_nodes_from(names)
    model.add_edges_from((names[p], names[i]) for p, i in net.edges)
    model.name = net.name
    cpds = []
    for i, pa in enumerate(net.parents):
        r = schema.cards[i]
        values = net.cpts[i].reshape(-1, r).T  # (r, q), first parent slowest: pgmpy's layout
        evidence = [names[p] for p in pa]
        cpds.append(TabularCPD(
            names[i], r, values, evidence=evidence or None,
            evidence_card=[schema.cards[p] for p in pa] or None,
            state_names={n: states[n] for n in [names[i], *evidence]}))
    model.add_cpds(*cpds)
    model.check_model()
    return model


def bif_text(net: Network) -> str:
    """The network in BIF (full float precision, so reading it back loses nothing)."""
    from pgmpy.readwrite import BIFWriter
    return str(BIFWriter(to_pgmpy(net)))


def xmlbif_text(net: Network) -> str:
    """The network in XMLBIF 0.3 (GeNIe, SamIam, Weka, pgmpy open it).

    XMLBIF names are identifiers, so ``-`` and other characters become ``_``
    (:func:`xml_name`): ``large-power`` is written ``large_power``.
    """
    from pgmpy.readwrite import XMLBIFWriter
    return str(XMLBIFWriter(to_pgmpy(net, xml_safe=True)))


def read_bif(text: str):
    """Parse BIF text with pgmpy (used to check our exports round-trip)."""
    from pgmpy.readwrite import BIFReader
    return BIFReader(string=text).get_model()


def read_xmlbif(text: str):
    """Parse XMLBIF text with pgmpy."""
    from pgmpy.readwrite import XMLBIFReader
    return XMLBIFReader(string=text).get_model()


def cpt_from_pgmpy(model, schema, i: int, parents: Sequence[int]) -> np.ndarray:
    """CPT of variable ``i`` from a pgmpy model, as our array layout with ``parents`` order."""
    names = list(schema.names)
    xnames, xstates = _xml_names(schema)
    # a model read back from XMLBIF carries identifier names (see xml_name)
    xml = names[i] not in model.nodes() or any(
        str(st) not in schema.variable(var).state_names
        for var, sts in model.get_cpds(names[i]).state_names.items() for st in sts)
    if xml:
        names = xnames
    cpd = model.get_cpds(names[i])
    # Reorder pgmpy's states to the schema's, then its variables to ours (child last).
    cpd = cpd.copy()
    vals = cpd.get_values().reshape([cpd.cardinality[0]] + list(cpd.cardinality[1:]))
    axes_vars = cpd.variables  # child first, then evidence as stored
    for k, var in enumerate(axes_vars):
        want = xstates[var] if xml else list(schema.variable(var).state_names)
        have = [str(s) for s in cpd.state_names[var]]
        perm = [have.index(s) for s in want]
        vals = np.take(vals, perm, axis=k)
    order = [axes_vars.index(names[p]) for p in parents] + [0]
    return np.transpose(vals, order)


def pgmpy_bdeu_cpts(data: Dataset, parents: Sequence[Sequence[int]], ess: float,
                    counts: str = "design") -> list[np.ndarray]:
    """Each node's BDeu posterior mean from pgmpy's ``DiscreteBayesianEstimator``.

    pgmpy has no notion of per-row interventions, so each node is estimated on its own
    family with exactly the rows :func:`~graspaff.compiler.learn.params.rows_for_node` selects
    (and, for a design CPT, only the parents
    :func:`~graspaff.compiler.learn.params.effective_parents` keeps).
    """
    import pandas as pd
    from pgmpy.models import DiscreteBayesianNetwork
    from pgmpy.parameter_estimator import DiscreteBayesianEstimator

    schema = data.schema
    names = schema.names
    states = _state_names(schema)
    out = []
    for i, full_pa in enumerate(parents):
        pa = effective_parents(data, i, full_pa, counts)
        fam = [*pa, i]
        rows = rows_for_node(data, i, counts)
        frame = pd.DataFrame({names[v]: [states[names[v]][c] for c in data.values[rows, v]]
                              for v in fam})
        model = DiscreteBayesianNetwork()
        model.add_nodes_from(names[v] for v in fam)
        model.add_edges_from((names[p], names[i]) for p in pa)
        est = DiscreteBayesianEstimator(state_names={names[v]: states[names[v]] for v in fam},
                                        prior_type="BDeu", equivalent_sample_size=ess)
        est.fit(model, frame)
        cpd = next(c for c in est.parameters_ if c.variable == names[i])
        fake = DiscreteBayesianNetwork()
        fake.add_nodes_from(names[v] for v in fam)
        fake.add_edges_from((names[p], names[i]) for p in pa)
        fake.add_cpds(cpd)
        cpt = cpt_from_pgmpy(fake, schema, i, pa)
        # a design CPT ignores parents that are not always set: repeat it along their axes
        shape = [schema.cards[p] if p in pa else 1 for p in full_pa] + [schema.cards[i]]
        out.append(np.broadcast_to(cpt.reshape(shape),
                                   [schema.cards[p] for p in full_pa] + [schema.cards[i]]))
    return out


def _evidence_dicts(schema, queries: Iterable[Mapping[int, int]]):
    names = schema.names
    for q in queries:
        yield {names[v]: schema.variables[v].state_names[s] for v, s in q.items()}


def _goal_vector(factor, schema) -> np.ndarray:
    goal = schema.variable(schema.goal)
    have = [str(s) for s in factor.state_names[goal.name]]
    return np.array([factor.values[have.index(s)] for s in goal.state_names], dtype=np.float64)


def reference_goal_queries(net: Network, queries: Sequence[Mapping[int, int]]) -> np.ndarray:
    """``P(goal | evidence)`` by pgmpy's junction tree (BeliefPropagation), one row per query.

    One calibrated BeliefPropagation object serves all queries of a network.
    """
    from pgmpy.inference import BeliefPropagation
    model, keep = _goal_component(net)
    bp = BeliefPropagation(model)
    goal = net.schema.goal
    out = []
    for ev in _evidence_dicts(net.schema, queries):
        ev = {k: v for k, v in ev.items() if k in keep}
        out.append(_goal_vector(bp.query([goal], evidence=ev or None, show_progress=False),
                                net.schema))
    return np.array(out)


def _goal_component(net: Network):
    """The pgmpy model cut down to the goal's connected component, and its node names.

    pgmpy 1.1.2 cannot build a junction tree for a disconnected network ("No sepset found
    between these two edges"). Variables outside the goal's component are independent of
    it (the joint factorises over components), so evidence on them is dropped — exact.
    """
    import networkx as nx
    model = to_pgmpy(net)
    comp = nx.node_connected_component(model.to_undirected(), net.schema.goal)
    if len(comp) < len(model.nodes()):
        model = _restrict(model, comp)
    return model, set(comp)


def _restrict(model, nodes):
    from pgmpy.models import DiscreteBayesianNetwork
    sub = DiscreteBayesianNetwork()
    sub.add_nodes_from(n for n in model.nodes() if n in nodes)
    sub.add_edges_from((u, v) for u, v in model.edges() if u in nodes and v in nodes)
    sub.add_cpds(*[c for c in model.get_cpds() if c.variable in nodes])
    sub.check_model()
    return sub


def variable_elimination_queries(net: Network, queries: Sequence[Mapping[int, int]]) -> np.ndarray:
    """The same answers by pgmpy's VariableElimination, query by query (the benchmark peer)."""
    from pgmpy.inference import VariableElimination
    ve = VariableElimination(to_pgmpy(net))
    goal = net.schema.goal
    return np.array([_goal_vector(ve.query([goal], evidence=ev or None, show_progress=False),
                                  net.schema)
                     for ev in _evidence_dicts(net.schema, queries)])

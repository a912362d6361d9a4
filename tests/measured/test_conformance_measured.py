"""Measured features are generic: the conformance generator's schemas, with their first
object feature declared measured (given cut points or learned ones), simulate, build and
answer a raw number exactly as its binned code — nothing assumes the grasp schema."""

import math
import random

import pytest

from graspaff.compiler.tabulate import BuildSettings
from graspaff.runtime.table.lookup import load_table
from graspaff.schema import parse_schema

from tests.conformance.generate import random_schema, random_schema_toml
from tests.measured.conftest import build


def measured_variant(seed: int, learn: bool) -> str:
    """The generated schema of ``seed`` with its first object feature measured in 'u' over
    [0, 100] (cut points evenly spaced, or learned)."""
    text = random_schema_toml(seed)
    s = random_schema(seed)
    first = s.variables[s.object_vars[0]]
    keys = ('learn = { method = "held-out" }' if learn else
            "cuts = [" + ", ".join(f"{100.0 * k / first.card!r}" for k in range(1, first.card)) + "]")
    lines, out, done = text.splitlines(), [], False
    for k, line in enumerate(lines):
        out.append(line)
        if not done and line.strip() == f'name = "{first.name}"':
            out += ['unit = "u"', "range = [0.0, 100.0]", keys]
            done = True
    assert done
    return "\n".join(out) + "\n"


@pytest.mark.parametrize("seed", range(6))
def test_generated_schema_with_a_measured_feature(seed, tmp_path):
    schema = parse_schema(measured_variant(seed, learn=seed % 2 == 1))
    out, _, _, _ = build(schema, tmp_path, n=240, seed=seed, n_objects=12,
                         settings=BuildSettings(networks=("en", "k2"), intervals=False,
                                                next_trial=False, built_at=0, protocol=False))
    t = load_table(out)
    i = schema.object_vars[0]
    name = schema.names[i]
    b = t.measured[name]
    rng = random.Random(seed)
    edges = [b.lo, *b.cuts, b.hi]
    vals = [math.nan, math.inf, -math.inf, -1.0, 101.0] + edges + [
        math.nextafter(e, d) for e in edges for d in (-math.inf, math.inf)]
    vals += [rng.uniform(-5, 105) for _ in range(2000)]
    others = [None] * (len(schema.object_vars) - 1)
    for k, x in enumerate(vals):
        code = None if not (b.lo <= x <= b.hi) else sum(c <= x for c in b.cuts)
        a = k % t.n_actions
        assert t.stability_raw(t.object_index([x, *others]), t.action_index(a), k % 2) == \
            t.stability_raw(t.object_index([code, *others]), t.action_index(a), k % 2), x


@pytest.mark.parametrize("seed", [6, 10])
def test_a_generated_feature_with_one_learned_bin_answers_unknown_as_that_bin(seed, tmp_path):
    """Generated schemas whose learned cut points keep one bin of 4–6 states (seeds 6 and
    10 at 300 trials of 15 objects): the other states are structural zeros, so an unknown
    value answers exactly as the one bin, for every network and every known rest."""
    import itertools
    schema = parse_schema(measured_variant(seed, learn=True))
    out, _, _, _ = build(schema, tmp_path, n=300, seed=seed, n_objects=15,
                         settings=BuildSettings(networks=("en", "k2"), intervals=False,
                                                next_trial=False, built_at=0, protocol=False))
    t = load_table(out)
    assert t.measured[schema.names[schema.object_vars[0]]].cuts == ()
    rest = [range(schema.variables[i].card) for i in schema.object_vars[1:]]
    for combo in itertools.islice(itertools.product(*rest), 100):
        for net in range(len(t.networks)):
            for a in range(min(t.n_actions, 6)):
                assert (t.stability([None, *combo], a, net).raw
                        == t.stability([0, *combo], a, net).raw), (combo, net, a)

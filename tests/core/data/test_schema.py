"""The schema is data: the bundled grasp schema, and another schema through the same code."""

from __future__ import annotations

import numpy as np

from graspaff.schema import Schema, iter_points, parse_schema
from graspaff.store import TrialStore
from graspaff.trials import Trial, format_trials_csv, parse_trials_csv
from helpers import schema_toml

OTHER = schema_toml(
    "pushing",
    [("size", "object", ["small", "big"]), ("weight", "object", ["light", "medium", "heavy"]),
     ("tool", "action", ["finger", "palm"]), ("direction", "action", ["left", "right", "forward"]),
     ("speed", "action", ["slow", "fast"]), ("moved", "effect", ["none", "near", "far"]),
     ("sound", "effect", ["quiet", "loud"], {"layer": 3})],
    goal="moved", state="far", weights={"far": 2, "near": 1, "none": -1},
    # one object by feature -> state name, one by 1-based codes
    objects={"ball": {"size": "small", "weight": "light"}, "brick": [2, 3]})


def test_bundled_schema_is_the_thesis(schema: Schema):
    assert schema.names == ("shape", "height", "rigidity", "texture", "color", "grasp", "probe",
                            "stability")
    assert schema.cards == (4, 2, 3, 3, 3, 4, 2, 3)
    assert schema.n_object_points() == 216 and schema.n_actions() == 8
    assert len(schema.catalog) == 21
    assert schema.catalog_object("dvd").features == (1, 0, 1, 0, 2)  # Table 16, 0-based
    assert schema.goal == "stability" and schema.goal_state == 0
    assert schema.weights == (3.0, -1.0, -4.0)
    assert schema.engineered_parents() == {
        "stability": ("shape", "height", "rigidity", "texture", "grasp", "probe")}
    assert schema.k2_node_order()[-3:] == ("probe", "grasp", "stability")
    # Objects and actions intervened, the effect observed (docs/schema.md).
    assert [v.intervened for v in schema.variables] == [True] * 7 + [False]


def test_layering_mask_only_into_stability(schema: Schema):
    mask = np.array(schema.allowed_edges(layering=True))
    s = schema.goal_index
    assert mask[:, s].sum() == 7 and mask.sum() == 7
    free = np.array(schema.allowed_edges(layering=False))
    assert free.sum() == 8 * 7 and not free.diagonal().any()


def test_roundtrip_dict_and_hash(schema: Schema):
    again = Schema.from_dict(schema.to_dict())
    assert again.to_dict() == schema.to_dict()
    assert again.sha256() == schema.sha256()


def test_other_schema_flows_through(tmp_path):
    s = parse_schema(OTHER, source="other.toml")
    assert s.object_vars == (0, 1) and s.action_vars == (2, 3, 4) and s.effect_vars == (5, 6)
    assert s.n_actions() == 12 and s.goal == "moved" and s.weights == (-1.0, 1.0, 2.0)
    assert s.catalog_object("ball").features == (0, 0)
    assert s.catalog_object("brick").features == (1, 2)
    # Layering: effects may take parents from layer 1; "sound" (layer 3) from "moved" too.
    mask = s.allowed_edges(layering=True)
    assert mask[s.index("moved")][s.index("sound")] and not mask[s.index("sound")][s.index("moved")]
    assert s.engineered_parents()["sound"] == ("size", "weight", "tool", "direction", "speed")
    trials = [Trial(codes=(1, 2, 0, 2, 1, 2, 1), object="brick", trial_id=1),
              Trial(codes=(0, 0, 1, 0, 0, 0, 0), object="ball", trial_id=2)]
    text = format_trials_csv(trials, s, names=True)
    assert parse_trials_csv(text, s) == trials
    with TrialStore(tmp_path / "push.sqlite", s) as store:
        store.add_trials(trials)
        assert [t.codes for t in store.effective_trials()] == [t.codes for t in trials]
    with TrialStore.open(tmp_path / "push.sqlite") as store:
        assert store.schema.sha256() == s.sha256()


def test_iter_points_is_c_order():
    pts = list(iter_points([2, 3]))
    assert pts == [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2)]

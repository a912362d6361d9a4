"""Non-grasp schemas and data for the report tests: 3 actions x 4 effects, and a catalog of
4 objects (imported as ``from report_schemas import ...``)."""

from __future__ import annotations

import numpy as np

from helpers import dataset_from, schema_from

POUR_VARS = [("material", "object", ["glass", "metal", "plastic"]),
             ("fill", "object", ["low", "high"]),
             ("tilt", "action", ["small", "large"]), ("speed", "action", ["slow", "fast"]),
             ("hand", "action", ["left", "right"]),
             ("flow", "effect", ["steady", "none"]), ("spill", "effect", ["no", "yes"]),
             ("noise", "effect", ["quiet", "loud"]), ("drip", "effect", ["no", "yes"])]
POUR_OBJECTS = {"beaker": ["glass", "low"], "flask": ["glass", "high"], "tin": ["metal", "low"],
                "can": ["metal", "high"], "bottle": ["plastic", "high"], "cup": ["plastic", "low"]}


def pour_data(n: int = 480, seed: int = 1, objects: dict = POUR_OBJECTS):
    """A schema with 3 actions and 4 effects (goal ``flow``) and trials with real dependence."""
    sch = schema_from("pour", POUR_VARS, goal="flow", state="steady",
                      weights={"steady": 2, "none": -1}, objects=objects)
    rng = np.random.default_rng(seed)
    names = list(objects)
    o = rng.integers(len(names), size=n)
    feats = np.array([sch.catalog_object(names[k]).features for k in o])
    m, f = feats[:, 0], feats[:, 1]
    ti, sp, h = (rng.integers(2, size=n) for _ in range(3))
    flow = (rng.random(n) < 0.15 + 0.6 * ti * f + 0.15 * (m == 2)).astype(int)
    spill = (rng.random(n) < 0.1 + 0.6 * flow * sp).astype(int)
    noise = (rng.random(n) < 0.2 + 0.5 * (m == 1) * sp).astype(int)
    drip = (rng.random(n) < 0.2 + 0.4 * spill).astype(int)
    vals = np.stack([m, f, ti, sp, h, 1 - flow, spill, noise, drip], axis=1)
    return dataset_from(sch, vals, [names[k] for k in o])

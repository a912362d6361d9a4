"""A non-grasp schema for the next-trial tests: actions declared BEFORE objects, 3 action
variables (12 actions), several effects, and a goal whose parent is another effect
(imported as ``from next_support import ...``)."""

from __future__ import annotations

import numpy as np

from helpers import dataset_from, schema_from

STIR_VARS = [("tool", "action", ["spoon", "whisk", "fork"]),
             ("speed", "action", ["slow", "fast"]),
             ("hand", "action", ["left", "right"]),
             ("liquid", "object", ["water", "oil", "honey"]),
             ("volume", "object", ["small", "large"]),
             ("splash", "effect", ["no", "yes"]),
             ("mixed", "effect", ["well", "partly", "not"]),
             ("noise", "effect", ["quiet", "loud"])]
STIR_OBJECTS = {"glass": ["water", "small"], "jug": ["water", "large"],
                "vinaigrette": ["oil", "small"], "jar": ["honey", "small"],
                "pot": ["honey", "large"]}


def stir_schema():
    return schema_from("stir", STIR_VARS, goal="mixed", state="well",
                       weights={"well": 3, "partly": 1, "not": -2}, objects=STIR_OBJECTS)


def stir_data(n: int = 240, seed: int = 3):
    """Trials with real dependence: splash <- speed, volume; mixed <- tool, liquid, splash."""
    sch = stir_schema()
    rng = np.random.default_rng(seed)
    names = list(STIR_OBJECTS)
    o = rng.integers(len(names), size=n)
    feats = np.array([sch.catalog_object(names[k]).features for k in o])
    liquid, volume = feats[:, 0], feats[:, 1]
    tool, speed, hand = rng.integers(3, size=n), rng.integers(2, size=n), rng.integers(2, size=n)
    splash = (rng.random(n) < 0.1 + 0.6 * speed * volume).astype(int)
    good = 0.2 + 0.5 * (tool == 1) + 0.2 * (liquid == 0) - 0.15 * splash
    u = rng.random(n)
    mixed = np.where(u < good, 0, np.where(u < good + 0.5 * (1 - good), 1, 2))
    noise = (rng.random(n) < 0.2 + 0.5 * (tool == 1) * speed).astype(int)
    vals = np.stack([tool, speed, hand, liquid, volume, splash, mixed, noise], axis=1)
    return dataset_from(sch, vals, [names[k] for k in o])


# the true structure: the goal's parents include another effect (splash)
STIR_PARENTS = ((), (), (), (), (), (1, 4), (0, 3, 5), (0, 1))


def stir_table(networks=("k2", "en"), **kw):
    """A built (and verified) table of the stir data with the next-trial block: the
    learned ``networks`` and ``true`` (:data:`STIR_PARENTS`, the goal under an effect)."""
    from graspaff.compiler.tabulate import build_table, learn_models, network_arrays
    from graspaff.compiler.learn.params import fit_network
    data = stir_data(**kw)
    models = {n: m for n, (m, _, _) in learn_models(data, networks, seed=0).items()}
    models["true"] = fit_network(data, STIR_PARENTS, name="true", method="en")
    arrays = [network_arrays(n, m, data) for n, m in models.items()]
    return build_table(data, arrays, default="true", seed=0, params={},
                       built_at=1_700_000_000), models, data

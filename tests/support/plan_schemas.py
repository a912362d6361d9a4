"""Generated schemas for the build planner's tests and ``tests/bench/scale/bench_scaling.py``.

``generated(n_features, seed)`` gives ``(schema TOML text, trial CSV text)`` for a schema the
way a new user would write one (issue 20): ``n_features`` object features of 3–6 states
(seeded), a grasp × probe action (4 × 2), a 3-state ``stability`` goal; no
``[structure.engineered]`` (so EN gives the goal every feature and action as parents), and
3 000 trials of which half are on catalog objects and half on objects outside the catalog.
The truth: P(stability | a, o) depends on the actions and on ``min(n_features, 3 + seed % 8)``
of the features, as a seeded softmax of additive effects (so the true CPT is never stored).
"""

from __future__ import annotations

import io

import numpy as np

__all__ = ["generated"]


def generated(n_features: int, seed: int = 0, *, trials: int = 3000,
              catalog: int = 20) -> tuple[str, str]:
    """``(schema TOML, trial CSV)``; see the module docstring."""
    rng = np.random.default_rng([20, n_features, seed])
    cards = [int(c) for c in rng.integers(3, 7, size=n_features)]
    feats = [f"f{k + 1}" for k in range(n_features)]
    n_truth = min(n_features, 3 + seed % 8)
    truth = sorted(int(x) for x in rng.choice(n_features, size=n_truth, replace=False))
    goal_states = ("stable", "unstable", "lost")
    out = io.StringIO()
    out.write(f'[schema]\nname = "gen{n_features}s{seed}"\n'
              f'description = "generated: {n_features} features, truth over {n_truth}"\n\n')
    out.write('[goal]\nvariable = "stability"\nstate = "stable"\n'
              'weights = { stable = 3, unstable = -1, lost = -4 }\n\n')
    out.write("[structure]\nwithin_layer_edges = false\n\n")
    for name, card in zip(feats, cards):
        states = ", ".join(f'"s{j + 1}"' for j in range(card))
        out.write(f'[[variable]]\nname = "{name}"\nrole = "object"\nlayer = 1\n'
                  f'states = [{states}]\n\n')
    out.write('[[variable]]\nname = "grasp"\nrole = "action"\nlayer = 1\n'
              'states = ["g1", "g2", "g3", "g4"]\n\n')
    out.write('[[variable]]\nname = "probe"\nrole = "action"\nlayer = 1\n'
              'states = ["p1", "p2"]\n\n')
    out.write('[[variable]]\nname = "stability"\nrole = "effect"\nlayer = 2\n'
              f'intervened = false\nstates = [{", ".join(chr(34) + s + chr(34) for s in goal_states)}]\n\n')
    objects = {}
    for k in range(catalog):
        objects[f"obj{k + 1}"] = [int(rng.integers(c)) for c in cards]
    out.write("[objects]\n")
    for name, codes in objects.items():
        out.write(f"{name} = [{', '.join(str(c + 1) for c in codes)}]\n")
    # Additive effects on the logits of the three goal states.
    eff = {f: rng.normal(0, 1.2, size=(cards[f], 3)) for f in truth}
    act = rng.normal(0, 0.8, size=(4, 2, 3))
    names = list(objects)
    csv = io.StringIO()
    csv.write("trial,object," + ",".join(feats) + ",grasp,probe,stability\n")
    for t in range(trials):
        if t % 2 == 0:
            obj = names[int(rng.integers(len(names)))]
            codes = objects[obj]
        else:
            obj, codes = "", [int(rng.integers(c)) for c in cards]
        g, p = int(rng.integers(4)), int(rng.integers(2))
        logit = act[g, p] + sum(eff[f][codes[f]] for f in truth)
        prob = np.exp(logit - logit.max())
        s = int(rng.choice(3, p=prob / prob.sum()))
        csv.write(f"{t + 1},{obj}," + ",".join(str(c + 1) for c in codes)
                  + f",{g + 1},{p + 1},{s + 1}\n")
    return out.getvalue(), csv.getvalue()


if __name__ == "__main__":  # python tests/support/plan_schemas.py N OUTDIR [SEED]
    import sys
    from pathlib import Path
    n, folder = int(sys.argv[1]), Path(sys.argv[2])
    folder.mkdir(parents=True, exist_ok=True)
    toml, data = generated(n, int(sys.argv[3]) if len(sys.argv) > 3 else 0)
    (folder / f"gen{n}.toml").write_text(toml)
    (folder / f"gen{n}.csv").write_text(data)

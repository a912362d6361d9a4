"""The grasp schema widened with extra 3-state object features, for the scaling tests and
``tests/bench/scale/bench_scaling.py``.

``scaled_grasp(n)`` gives the TOML text of a schema with ``n`` object features (the five of
the grasp schema, then ``extra1 … extra{n-5}`` with states a, b, c) and the bundled trials
with those columns added: every catalog object gets seeded random codes for the extra
features, so the trials stay consistent with the catalog. The goal's parents in the truth
are unchanged (the extra features are noise), which is what a lab adding descriptive
features it is not sure about would see.
"""

from __future__ import annotations

import csv
import io
from importlib import resources

import numpy as np

__all__ = ["scaled_grasp"]


def scaled_grasp(n_features: int, seed: int = 0) -> tuple[str, str]:
    """``(schema TOML text, trial CSV text)`` for ``n_features`` >= 5 object features."""
    if n_features < 5:
        raise ValueError("the grasp schema already has 5 object features")
    extra = [f"extra{k}" for k in range(1, n_features - 4)]
    data = resources.files("graspaff") / "data"
    toml = (data / "grasp.toml").read_text()
    rng = np.random.default_rng(seed)
    lines, out, in_objects = toml.splitlines(), [], False
    codes: dict[str, list[int]] = {}
    renamed = False
    for line in lines:
        if line.startswith('name = "grasp"') and not renamed:   # the [schema] name only
            line, renamed = f'name = "grasp{n_features}"', True
        if line.startswith("k2_order"):
            line = line.replace('"color",', '"color", ' + "".join(f'"{e}", ' for e in extra))
        if line.startswith("[objects]"):
            in_objects = True
        elif line.startswith("["):
            in_objects = False
        if in_objects and "=" in line and line.split("=")[0].strip():
            name = line.split("=")[0].strip()
            codes[name] = [int(x) for x in rng.integers(1, 4, size=len(extra))]
            line = line.rstrip().rstrip("]") + "".join(f", {c}" for c in codes[name]) + "]"
        out.append(line)
    text = "\n".join(out) + "\n"
    # The extra variables go right after color, as object features of layer 1.
    block = "".join(f'\n[[variable]]\nname = "{e}"\nrole = "object"\nlayer = 1\n'
                    f'states = ["a", "b", "c"]\n' for e in extra)
    marker = '[[variable]]\nname = "grasp"'
    if marker not in text:
        raise RuntimeError("the bundled grasp schema no longer has a grasp variable")
    text = text.replace(marker, block.lstrip("\n") + "\n" + marker, 1)
    rows = list(csv.reader(io.StringIO((data / "trials.csv").read_text())))
    head = rows[0]
    at = head.index("color") + 1
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(head[:at] + extra + head[at:])
    for r in rows[1:]:
        obj = r[head.index("object")]
        w.writerow(r[:at] + [str(c) for c in codes[obj]] + r[at:])
    return text, buf.getvalue()

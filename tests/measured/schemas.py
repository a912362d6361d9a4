"""Small schemas with measured features for the tests (not the grasp schema: measured
features are generic)."""

from graspaff.schema import parse_schema

_HEAD = """
[schema]
name = "{name}"

[[variable]]
name = "height"
role = "object"
states = ["short", "normal", "tall"]
labels = ["short (< 40 mm)", "normal", "tall (>= 80 mm)"]
unit = "mm"
range = [0.0, 200.0]
{height}

[[variable]]
name = "texture"
role = "object"
states = ["smooth", "rough"]

[[variable]]
name = "grip"
role = "action"
states = ["pinch", "wrap"]

[[variable]]
name = "outcome"
role = "effect"
states = ["held", "dropped"]
"""

GIVEN = _HEAD.format(name="measured-given", height="cuts = [40.0, 80.0]")
LEARNED = _HEAD.format(name="measured-learned", height='learn = { method = "held-out", max_states = 3 }')


def given():
    return parse_schema(GIVEN)


def learned():
    return parse_schema(LEARNED)

"""The schema: which discrete variables exist, their states, roles and structural rules.

The schema is data (a TOML file), never code: every other part of graspaff reads variable
names, cardinalities, roles, layers, interventions, the goal effect and the PDA weights from
here. The bundled default (``graspaff/data/grasp.toml``) is the thesis's grasp domain, but a
schema with other features, three actions or several effects flows through the same code.

Two modules, one import path (``from graspaff.schema import Schema, load_schema``):
:mod:`~graspaff.schema.model` holds what a schema *is* (the frozen dataclasses, the
structural rules, the digest, :func:`iter_points`); :mod:`~graspaff.schema.parse` reads and
validates TOML into one. ``parse`` imports ``model``, never the other way.

Codes are **0-based** everywhere inside graspaff; the 1-based codes of the thesis appear
only at the file boundary (CSV, schema catalog, CLI).

This package is standard library only: the controller runtime may import it.
"""

from graspaff.schema.model import (LEARN_METHODS, PEA_PRIORS, RESERVED_COLUMNS, ROLES, CatalogObject,
                                   Measure, Schema, State, Variable, iter_points)
from graspaff.schema.parse import default_schema, default_schema_path, load_schema, parse_schema

# The names ``from graspaff.schema import *`` gives, as before the split (iter_points is
# imported by name).
__all__ = ["LEARN_METHODS", "PEA_PRIORS", "ROLES", "RESERVED_COLUMNS", "CatalogObject", "Measure",
           "Schema", "State", "Variable",
           "default_schema", "default_schema_path", "load_schema", "parse_schema"]

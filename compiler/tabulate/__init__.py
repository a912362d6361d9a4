"""Rebuilding the compiled tables: trials → networks → exact answers → verified table file.

The steps of ``graspaff build``, as functions a test or the TUI's worker can call:

1. :func:`learn_models` — structures (``dp``, ``dpmcmc``, ``k2``, ``en``) and BDeu
   parameters; ``bma`` averages the DP+MCMC sample (:func:`~graspaff.compiler.learn.params.fit_ensemble`).
2. :func:`network_arrays` — exact full-space inference for one model.
3. :func:`build_table` — the table bytes (deterministic: same trials, parameters and seed →
   the same bytes; ``built_at`` comes from the inputs, never from the clock).
4. :func:`verify_table` — the bytes load through the runtime, and every answer of every
   network equals the exact one within the fixed-point resolution (it lives beside the
   writer, in :mod:`graspaff.compiler.emit.verify`, and raises :class:`TableVerifyError`).
5. :func:`write_table` — atomic replace: the old file stays until the new one is complete.

:func:`diff_summary` says what changed against the previous table (one screen); it and its
helpers live in :mod:`graspaff.compiler.emit.table_diff` and are re-exported here.

The steps live in :mod:`.learning` (1), :mod:`.arrays` (2) and :mod:`.encode` (3–5),
:func:`rebuild` (all of them, as ``graspaff build`` runs them) in :mod:`.rebuild`, and what
they share in :mod:`.base`.
"""

from graspaff.compiler.tabulate.arrays import network_arrays
from graspaff.compiler.tabulate.base import (DEFAULT_BUILD, DEFAULT_NETWORKS, NETWORK_METHODS,
                                          BuildError, BuildResult)
from graspaff.compiler.tabulate.encode import build_table, built_at_from, write_table
from graspaff.compiler.tabulate.learning import check_families, learn_models, protocol_problem
from graspaff.compiler.tabulate.rebuild import load_trials, rebuild
from graspaff.compiler.emit.verify import TableVerifyError, verify_table
from graspaff.compiler.emit.table_diff import (describe_action, describe_object, diff_summary,
                                          load_previous)
from graspaff.compiler.settings import BuildSettings

__all__ = ["BuildError", "BuildResult", "BuildSettings", "DEFAULT_BUILD", "DEFAULT_NETWORKS", "NETWORK_METHODS", "TableVerifyError", "build_table", "built_at_from", "check_families", "describe_action", "describe_object", "diff_summary", "learn_models", "load_previous", "load_trials", "network_arrays", "protocol_problem", "rebuild", "verify_table", "write_table"]

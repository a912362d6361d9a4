"""graspaff: grasp affordances learned with Bayesian networks, answered in constant time.

The root package is deliberately tiny: ``graspaff.runtime`` runs on a robot controller and
imports this module, so nothing here may pull in anything beyond the standard library.
"""

import os as _os
import sys as _sys

__version__ = "0.1.0"

__all__ = ["__version__"]


def _join_installed_copy() -> None:
    """Inside a checkout, ``python -m graspaff`` from the repository root imports this
    folder, which holds only the root modules (the runtime, compiler and TUI live in
    top-level folders, mapped to ``graspaff.*`` at install time). When graspaff is also
    installed (``pip install .``), add the installed package's folder to this package's
    search path, so ``graspaff.runtime`` & co. come from the install, as from any other
    folder. An editable install maps them itself; an installed copy has them inside."""
    here = _os.path.dirname(_os.path.abspath(__file__))
    if _os.path.isdir(_os.path.join(here, "runtime")):
        return                                  # an installed copy: complete
    for entry in _sys.path:
        other = _os.path.join(_os.path.abspath(entry or _os.curdir), "graspaff")
        if other != here and other not in __path__ and \
                _os.path.isfile(_os.path.join(other, "runtime", "__init__.py")):
            __path__.append(other)


_join_installed_copy()

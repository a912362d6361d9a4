"""Errors the operator can cause in the TUI (bad plan settings, unknown objects, bad links).

::

    GraspaffError
    └── TuiError            the TUI cannot do what was asked
        ├── PlanError       plan settings are invalid (unknown object, bad repetitions)
        └── LinkError       the robot link cannot be opened (bad --follow-udp / --follow-can / --follow-yarp)

The CLI prints the message as one line and exits with status 2.
"""

from __future__ import annotations

from graspaff.errors import GraspaffError

__all__ = ["LinkError", "PlanError", "TuiError"]


class TuiError(GraspaffError):
    """Base of the TUI's errors."""


class PlanError(TuiError):
    """A trial plan cannot be made or resumed as asked."""


class LinkError(TuiError):
    """The robot link (announcements over UDP or CAN) cannot be opened."""

"""Range-checked number types for every command's options (argparse ``type=``).

Every numeric option of every ``graspaff`` command takes one of these, so a value outside
what the option allows is one line naming the option, the value and the range, exit 2 —
never a traceback later (``client --count -5``), never a silent acceptance
(``learn --max-parents 0``), never argparse's "invalid <lambda> value"::

    p.add_argument("--count", type=Whole(1), default=1)
    p.add_argument("--bma-mass", type=Number(0, 1, lo_open=True), default=0.99)
    p.add_argument("--base-id", type=Whole(0, 0x7E0, base=0, what="a CAN id"), default=0x600)

Each instance keeps its bounds (``lo``, ``hi``) and says which values lie just outside
them (:meth:`outside`): ``tests/core/cli/test_cli_ranges.py`` walks every subparser and feeds
each numeric option those values. Standard library only (the runtime's commands use it).
"""

from __future__ import annotations

import argparse
import math

__all__ = ["CAN_BASE_ID", "Number", "Whole"]


class Whole:
    """A whole number in ``lo..hi`` (either bound ``None``: open). ``base=0`` reads
    ``0x600`` and ``0o17`` too (CAN ids)."""

    def __init__(self, lo: int | None = None, hi: int | None = None, *, base: int = 10,
                 what: str = "a whole number"):
        self.lo, self.hi, self.base, self.what = lo, hi, base, what
        self.__name__ = "whole number"   # argparse names the type by it

    def allowed(self) -> str:
        fmt = (lambda v: f"0x{v:X}") if self.base == 0 else str
        if self.lo is not None and self.hi is not None:
            return f"{fmt(self.lo)}..{fmt(self.hi)}"
        if self.lo is not None:
            return f">= {fmt(self.lo)}"
        return f"<= {fmt(self.hi)}" if self.hi is not None else "any"

    def __call__(self, text: str) -> int:
        try:
            v = int(str(text).strip(), self.base)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not {self.what}; allowed {self.allowed()}") from None
        if (self.lo is not None and v < self.lo) or (self.hi is not None and v > self.hi):
            raise argparse.ArgumentTypeError(f"{text} is out of range; allowed {self.allowed()}")
        return v

    def outside(self) -> list[str]:
        """Values this type refuses: just below and above its bounds, and a word."""
        out = ["banana", "1.5"]
        if self.lo is not None:
            out.append(str(self.lo - 1))
        if self.hi is not None:
            out.append(str(self.hi + 1))
        return out

    def __repr__(self) -> str:
        return f"Whole({self.allowed()})"


class Number:
    """A finite number in ``[lo, hi]``; ``lo_open`` / ``hi_open`` exclude the bound
    (``Number(0, lo_open=True)``: > 0). ``None``: no bound on that side."""

    def __init__(self, lo: float | None = None, hi: float | None = None, *,
                 lo_open: bool = False, hi_open: bool = False):
        self.lo, self.hi, self.lo_open, self.hi_open = lo, hi, lo_open, hi_open
        self.__name__ = "number"

    def allowed(self) -> str:
        if self.lo is not None and self.hi is not None:
            return (f"{'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}"
                    f"{')' if self.hi_open else ']'}")
        if self.lo is not None:
            return f"{'>' if self.lo_open else '>='} {self.lo:g}"
        return f"{'<' if self.hi_open else '<='} {self.hi:g}" if self.hi is not None else "any"

    def __call__(self, text: str) -> float:
        try:
            v = float(str(text).strip())
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not a number; allowed {self.allowed()}") from None
        low = self.lo is not None and (v <= self.lo if self.lo_open else v < self.lo)
        high = self.hi is not None and (v >= self.hi if self.hi_open else v > self.hi)
        if not math.isfinite(v) or low or high:
            raise argparse.ArgumentTypeError(f"{text} is out of range; allowed {self.allowed()}")
        return v

    def outside(self) -> list[str]:
        """Values this type refuses: at an open bound, beyond each bound, nan, a word."""
        out = ["banana", "nan", "inf"]
        if self.lo is not None:
            out.append(f"{self.lo:g}" if self.lo_open else f"{self.lo - max(1e-3, abs(self.lo) * 0.01):g}")
        if self.hi is not None:
            out.append(f"{self.hi:g}" if self.hi_open else f"{self.hi + max(1e-3, abs(self.hi) * 0.01):g}")
        return out

    def __repr__(self) -> str:
        return f"Number({self.allowed()})"


#: ``--base-id``: the first of the protocol's 32 standard (11-bit) CAN ids, so base..base+0x1F
#: must stay below 0x800; ``0x600``, ``1536`` and ``0o3000`` all read.
CAN_BASE_ID = Whole(0, 0x7FF - 0x1F, base=0, what="a CAN id")

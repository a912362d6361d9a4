"""Measured features at build: cut points given or learned (:mod:`.held_out`, the default
method; :mod:`.cuts`, the others), and the trials
binned with them (:mod:`.resolve`); the binning rule itself is the runtime's
(:mod:`graspaff.runtime.table.bins`)."""

from graspaff.compiler.measure.cuts import (bdeu_cuts, equal_frequency_cuts, equal_width_cuts,
                                            learn_cuts, mdlp_cuts)
from graspaff.compiler.measure.resolve import MeasuredError, Resolved, reach, resolve_measured

__all__ = ["MeasuredError", "Resolved", "bdeu_cuts", "equal_frequency_cuts", "equal_width_cuts",
           "learn_cuts", "mdlp_cuts", "reach", "resolve_measured"]

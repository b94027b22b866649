"""Frame alignment for hand-held brackets."""

from pipeline.align.ward2003 import Alignment, estimate_shifts, mtb

METHODS = {"ward2003": estimate_shifts}

__all__ = ["METHODS", "Alignment", "estimate_shifts", "mtb"]

"""Bracket merging: LDR (through a response), linear float and raw (mosaic domain).

``merge(frames, times, weights=...)`` and ``merge_raw(raws, ...)``; weights by name in
:data:`METHODS` ("noise": Granados et al. 2010; "hat": Debevec & Malik 1997).
"""

from pipeline.merge.bracket import BracketError, estimate_raw_noise, merge, merge_raw
from pipeline.merge.result import DARK, FLAG_NAMES, GHOST, INVALID, SATURATED, MergeResult
from pipeline.merge.sources import ArraySource, FileSource, MosaicSource

#: Weighting methods by name.
METHODS = {"noise": "Granados et al. 2010", "hat": "Debevec & Malik 1997"}

__all__ = [
    "DARK",
    "FLAG_NAMES",
    "GHOST",
    "INVALID",
    "METHODS",
    "SATURATED",
    "ArraySource",
    "BracketError",
    "FileSource",
    "MergeResult",
    "MosaicSource",
    "estimate_raw_noise",
    "merge",
    "merge_raw",
]

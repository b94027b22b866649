"""Image input and output: brackets (LDR and raw), exposure lists, HDR writers.

The public names re-exported here are the stable API other stages use::

    from pipeline.io import read_image, write_image, ImageMeta
"""

from pipeline.io.errors import (
    ExposureListError,
    HalfOverflowWarning,
    ImageReadError,
    ImageReadWarning,
    ImageWriteError,
)
from pipeline.io.exposures import (
    match_exposure_list,
    parse_time,
    parse_times,
    read_exposure_list,
    resolve_times,
)
from pipeline.io.images import (
    HALF_MAX,
    REC709_CHROMATICITIES,
    ImageMeta,
    read_codes,
    read_image,
    read_meta,
    write_image,
)
from pipeline.io.raw import RAW_EXTENSIONS, RawFrame, is_raw, read_raw

__all__ = [
    "HALF_MAX",
    "RAW_EXTENSIONS",
    "REC709_CHROMATICITIES",
    "ExposureListError",
    "HalfOverflowWarning",
    "ImageMeta",
    "ImageReadError",
    "ImageReadWarning",
    "ImageWriteError",
    "RawFrame",
    "is_raw",
    "match_exposure_list",
    "parse_time",
    "parse_times",
    "read_codes",
    "read_exposure_list",
    "read_image",
    "read_meta",
    "read_raw",
    "resolve_times",
    "write_image",
]

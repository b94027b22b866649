"""JSON that any tool can read: plain data only, non-finite numbers as null.

``json.dumps`` writes ``NaN`` and ``Infinity`` (not JSON: ``jq``, JavaScript's
``JSON.parse`` and strict parsers reject them), and a ``default=str`` hook turns any
unknown object into its ``repr``. :func:`json_data` converts what the stages keep in
their reports (numpy scalars and arrays, tuples, dataclasses, paths, fractions) into
JSON data, writes every non-finite float as ``null``, and refuses anything else with a
``TypeError`` instead of writing a string nobody can parse back; :func:`dumps` is
``json.dumps`` of that with ``allow_nan=False``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from fractions import Fraction
from pathlib import PurePath
from typing import Any

import numpy as np


def json_data(value: Any) -> Any:
    """``value`` as JSON data (dict, list, str, int, float, bool, None); NaN/Inf -> None."""
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, np.generic):
        return json_data(value.item())
    if isinstance(value, np.ndarray):
        return json_data(value.tolist())
    if isinstance(value, Fraction):
        return json_data(float(value))
    if isinstance(value, PurePath):
        return str(value)
    if isinstance(value, Mapping):
        return {str(k): json_data(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_data(v) for v in value]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return json_data(dataclasses.asdict(value))
    raise TypeError(f"{type(value).__name__} is not JSON data: {value!r:.60}")


def dumps(value: Any, **kwargs: Any) -> str:
    """:func:`json.dumps` of :func:`json_data` (strict JSON: no NaN, no Infinity)."""
    return json.dumps(json_data(value), allow_nan=False, **kwargs)


__all__ = ["dumps", "json_data"]

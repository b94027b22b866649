"""The camera response a session's JPEG frames are merged with (``--response``).

Raw frames are linear and never need one: a session shot with ``--format raw`` or
``raw+jpeg`` is merged from its raw files whatever ``--response`` says. JPEG-only
frames go through the inverse camera response first:

- ``auto`` recovers it from the bracket itself (Debevec & Malik 1997, or the pipeline's
  chosen method): it needs at least two distinct exposure times at a position;
- ``srgb`` is the sRGB transfer curve (IEC 61966-2-1), close to what cameras apply to
  their JPEGs, and the way to process a single-exposure grid (one photograph per
  view of a light field);
- ``linear`` for linear data (code / full scale);
- a FILE: a curve saved by ``rig response`` (CSV ``code,R,G,B``), or a table of 256
  linear values per code (one column, or one per channel; ``.npy``, ``.txt``,
  ``.csv``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from rig.errors import ConfigError

#: the named choices of ``--response``
RESPONSE_NAMES = ("auto", "srgb", "linear")


def srgb_response(code_max: int = 255, channels: int = 3) -> Any:
    """The inverse sRGB transfer curve as a response (IEC 61966-2-1, section 5.2).

    ``L = V / 12.92`` for ``V <= 0.04045``, else ``((V + 0.055) / 1.055) ** 2.4``, with
    ``V = code / code_max``.
    """
    from pipeline.response.curve import ResponseCurve

    v = np.arange(code_max + 1, dtype=np.float64) / code_max
    lin = np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)
    return ResponseCurve(
        np.arange(code_max + 1, dtype=np.float64),
        np.repeat(lin[:, None], channels, axis=1),
        code_max,
        "srgb (IEC 61966-2-1)",
    )


def session_response(text: str | None) -> Any:
    """``--response`` as the merge takes it: ``"auto"``, ``"linear"`` or a ResponseCurve.

    Raises
    ------
    ConfigError
        An unknown name, a missing file, or a table the merge cannot use.
    """
    if text is None or text == "auto":
        return "auto"
    if text == "linear":
        return "linear"
    if text == "srgb":
        return srgb_response()
    path = Path(text)
    if not path.is_file():
        raise ConfigError(
            f"--response {text!r}: not one of {', '.join(RESPONSE_NAMES)} and not a file"
        )
    from pipeline.response.curve import ResponseCurve, ResponseError, load_response

    try:
        if path.suffix.lower() == ".npy":
            table = np.asarray(np.load(path, allow_pickle=False), dtype=np.float64)
            if table.ndim == 1:
                table = table[:, None]
            return ResponseCurve(np.arange(table.shape[0], dtype=np.float64), table, 255, path.name)
        return load_response(path)
    except (OSError, ValueError, ResponseError) as exc:
        raise ConfigError(f"--response {path}: cannot use it as a response ({exc})") from exc

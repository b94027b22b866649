"""Folders in the Stanford Light Field Archive layout.

The archive names each rectified view ``out_{row}_{col}_{y}_{x}.png``; some sets end in
``_.png`` (``out_00_00_-859.738525_1022.898743_.png``). ``row`` and ``col`` index the
grid; ``(y, x)`` are the camera position: millimetres for the computer-controlled
gantry, and for the Lego gantry a parallax known up to scale and translation
(lightfield.stanford.edu, "Geometric Calibration"). ``x`` decreases along the column
index, so the loader orients each name axis to increase with its grid index:
``u = +-x`` and ``v = +-y`` with the sign taken from the names themselves.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.lightfield.container import CameraGeometry, LightField
from pipeline.lightfield.errors import LightFieldError, StanfordNameError
from pipeline.lightfield.linearize import Response, linearize

_NUMBER = r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?"
#: one pattern for both variants (``..._x.png`` and ``..._x_.png``), any image extension
STANFORD_NAME = re.compile(
    rf"^out_(?P<row>\d+)_(?P<col>\d+)_(?P<y>{_NUMBER})_(?P<x>{_NUMBER})_?"
    r"\.(?P<ext>png|jpe?g|tiff?|exr|ppm|bmp)$",
    re.IGNORECASE,
)
#: extensions that always hold integer code values
_INTEGER_EXT = {"png", "jpg", "jpeg", "ppm", "bmp"}


@dataclass(frozen=True)
class StanfordName:
    """The parts of one Stanford view file name."""

    row: int
    col: int
    y: float
    x: float
    ext: str


def parse_stanford_name(name: str) -> StanfordName:
    """Parse ``out_{row}_{col}_{y}_{x}[_].{ext}`` (the base name, not a path).

    Raises
    ------
    StanfordNameError
        If ``name`` does not follow the pattern.
    """
    m = STANFORD_NAME.match(os.path.basename(name))
    if m is None:
        raise StanfordNameError(
            f"{name!r} is not a Stanford light-field view name "
            "(expected out_ROW_COL_Y_X.png or out_ROW_COL_Y_X_.png)"
        )
    return StanfordName(
        row=int(m["row"]),
        col=int(m["col"]),
        y=float(m["y"]),
        x=float(m["x"]),
        ext=m["ext"].lower(),
    )


def is_stanford_folder(path: str | os.PathLike[str]) -> bool:
    """True when ``path`` is a directory holding at least one Stanford view name."""
    p = Path(path)
    return p.is_dir() and any(STANFORD_NAME.match(e.name) for e in p.iterdir() if e.is_file())


def _orient(coord: np.ndarray, index: np.ndarray) -> tuple[np.ndarray, int]:
    """Sign-flip a name coordinate so it increases with its grid index."""
    if coord.size < 2 or np.ptp(index) == 0:
        return coord, 1
    slope = np.polyfit(index.ravel().astype(np.float64), coord.ravel(), 1)[0]
    sign = -1 if slope < 0 else 1
    return coord * sign, sign


def load_stanford(
    folder: str | os.PathLike[str],
    *,
    response: Response = "srgb",
    units: str = "px",
    geometry: CameraGeometry | None = None,
) -> LightField:
    """Load a Stanford-layout folder as a :class:`LightField`.

    Parameters
    ----------
    folder : path-like
        Directory with ``out_{row}_{col}_{y}_{x}[_].png`` views (other files are ignored).
    response : str, callable or ndarray
        Camera response for integer images (see :func:`pipeline.lightfield.linearize`);
        float images (EXR) are taken as linear already. Default ``"srgb"``.
    units : {"px", "mm"}
        Units of the name coordinates: ``"mm"`` for gantry sets whose names hold
        millimetres (needed with ``geometry`` for metric depth); ``"px"`` otherwise.
    geometry : CameraGeometry, optional
        Focal length and pixel pitch, for metric depth.

    Raises
    ------
    LightFieldError
        Empty folder, duplicate or missing grid cells, views of different sizes,
        unreadable files (each message names the file).
    """
    from pipeline.io import read_codes, read_image
    from pipeline.io.errors import ImageReadError

    root = Path(folder)
    if not root.is_dir():
        raise LightFieldError(f"{root}: not a directory")
    entries: dict[tuple[int, int], tuple[StanfordName, Path]] = {}
    for path in sorted(root.iterdir()):
        if not path.is_file() or not STANFORD_NAME.match(path.name):
            continue
        name = parse_stanford_name(path.name)
        key = (name.row, name.col)
        if key in entries:
            raise LightFieldError(
                f"{root}: two files for grid cell row {name.row}, col {name.col}: "
                f"{entries[key][1].name} and {path.name}"
            )
        entries[key] = (name, path)
    if not entries:
        raise LightFieldError(
            f"{root}: no Stanford view files (out_ROW_COL_Y_X.png or out_ROW_COL_Y_X_.png)"
        )
    row_ids = sorted({k[0] for k in entries})
    col_ids = sorted({k[1] for k in entries})
    missing = [(r, c) for r in row_ids for c in col_ids if (r, c) not in entries]
    if missing:
        raise LightFieldError(
            f"{root}: the grid {len(row_ids)}x{len(col_ids)} misses {len(missing)} view(s), "
            f"first {missing[:5]} (row, col); add them or load a complete sub-folder"
        )
    rows, cols = len(row_ids), len(col_ids)
    views: np.ndarray | None = None
    xs = np.empty((rows, cols))
    ys = np.empty((rows, cols))
    files = []
    for i, r in enumerate(row_ids):
        for j, c in enumerate(col_ids):
            name, path = entries[(r, c)]
            xs[i, j], ys[i, j] = name.x, name.y
            files.append(path.name)
            try:
                if name.ext in _INTEGER_EXT:
                    codes, meta = read_codes(path)
                    image = linearize(codes, response, code_max=meta.code_max)
                else:  # EXR / TIFF: float samples are linear already
                    image, meta = read_image(path)
                    if not meta.is_float:
                        codes, meta = read_codes(path)
                        image = linearize(codes, response, code_max=meta.code_max)
            except ImageReadError as exc:
                raise LightFieldError(f"{path}: cannot read view: {exc}") from exc
            if views is None:
                views = np.empty((rows, cols, *image.shape), dtype=np.float32)
            elif image.shape != views.shape[2:]:
                raise LightFieldError(
                    f"{path}: view size {image.shape} differs from the first view {views.shape[2:]}"
                )
            views[i, j] = image
    assert views is not None
    ci = np.broadcast_to(np.arange(cols)[None, :], (rows, cols))
    ri = np.broadcast_to(np.arange(rows)[:, None], (rows, cols))
    u, sign_x = _orient(xs, ci)
    v, sign_y = _orient(ys, ri)
    return LightField(
        views=views,
        positions=np.stack([u, v], axis=-1),
        units=units,
        geometry=geometry,
        source=str(root),
        meta={
            "format": "stanford",
            "files": files,
            "rows": row_ids,
            "cols": col_ids,
            "u_from_x_sign": sign_x,
            "v_from_y_sign": sign_y,
        },
    )


__all__ = [
    "STANFORD_NAME",
    "StanfordName",
    "is_stanford_folder",
    "load_stanford",
    "parse_stanford_name",
]

"""Ground truth beside every simulated frame: the documented on-disk layout.

Layout (``out_dir`` of :func:`simulators.shoot.shoot_bracket`, or the ``truth_dir`` of
:class:`simulators.camera_source.WorldFrameSource`)::

    <stem>.dng | <stem>.jpg | <stem>.tif      the frame files, as the camera wrote them
    <stem>.truth.json                         per-frame truth (below)
    truth/radiance_<r>.npy                    (H, W, 3) float32 camera-RGB radiance
    truth/scene_radiance_<r>.npy              (H, W, 3) float32 scene-linear sRGB radiance
    truth/depth_<r>.npy                       (H, W) float32 optical-axis depth, mm
                                              (0 = environment at infinity)
    truth/<layer>_<r>.npy                     per-pixel truth layers (sphere_mask,
                                              plane_id, patch_id, object_mask, ...)
    truth/response_<name>.npy                 (256, 3) float64 true JPEG response
    bracket.json                              (shoot_bracket) the list of frames

``<r>`` numbers distinct renders in a bracket (``000``, ``001``...): a static scene at
one pose is rendered once and all frames of its bracket point at the same arrays;
moving or shaking scenes write one render per frame. The frame source of the PTP
simulator names them by the frame stem instead (``truth/radiance_IMG_0001.npy``).
Always follow the names in ``files.truth`` rather than building them.

``<stem>.truth.json`` keys: ``frame_index``, ``seed``, ``exposure`` (``exposure_time_s``,
``f_number``, ``iso``), ``pose`` (RigPose fields), ``camera`` (intrinsics, pixel
convention of :mod:`simulators.optics`), ``scene`` (the scene's own facts: sphere
centre/radius in pixels, patch radiances, plane depths, sun direction...), ``sensor``
(black/white level, CFA, colour matrix, neutral, full well, read noise, gain in DN per
electron), ``raw_gain`` (``G``: mean raw DN above black = camera radiance x exposure
time x G, below clipping), ``jpeg`` (response name, and the linear-value scale:
developed linear value = scene radiance x t x G / (white - black)), ``files`` (file
names of the frame and of every truth array, relative to the JSON's folder).

Everything is plain JSON and ``.npy``; a pipeline stage reads it with ``json`` and
``numpy.load`` (the simulator never imports ``pipeline``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from rig.errors import StorageError

TRUTH_SUBDIR = "truth"


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".part")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        raise StorageError(f"cannot write ground truth file {path}: {exc}") from exc


def write_bytes(folder: Path, name: str, data: bytes) -> str:
    """Write a frame file atomically (temporary name, fsync, rename); returns its name."""
    folder.mkdir(parents=True, exist_ok=True)
    _atomic_write(folder / name, data)
    return name


def write_array(folder: Path, name: str, array: np.ndarray) -> str:
    """Write ``truth/<name>.npy`` atomically; returns the path relative to ``folder``."""
    import io

    sub = folder / TRUTH_SUBDIR
    sub.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(array), allow_pickle=False)
    _atomic_write(sub / f"{name}.npy", buf.getvalue())
    return f"{TRUTH_SUBDIR}/{name}.npy"


def to_jsonable(value: Any) -> Any:
    """Numpy scalars/arrays and tuples to plain JSON types (NaN becomes None)."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, np.generic):
        return to_jsonable(value.item())
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def write_json(folder: Path, name: str, record: dict[str, Any]) -> str:
    """Write a JSON truth record atomically; returns its file name."""
    folder.mkdir(parents=True, exist_ok=True)
    text = json.dumps(to_jsonable(record), indent=1, sort_keys=True)
    _atomic_write(folder / name, text.encode())
    return name


def read_frame_truth(path: str | Path) -> dict[str, Any]:
    """Load ``<stem>.truth.json`` and the arrays it names (key ``arrays``: name -> ndarray)."""
    p = Path(path)
    record = json.loads(p.read_text())
    arrays = {}
    for key, rel in record.get("files", {}).get("truth", {}).items():
        arrays[key] = np.load(p.parent / rel, allow_pickle=False)
    record["arrays"] = arrays
    return record

"""The environment a viewer page shows: read, checked, sanitised, turned into textures.

A session's probe (``SESSION/derived/probe/latlong.exr``), or any lat-long (2:1) or
cube layout (4:3 cross, 3:4 cross, 6:1 strip) image, becomes

* a cube map of ``N x N`` faces (``N`` a power of two, at most ``max_face``), stored in
  the page as half floats scaled by a power of two so the brightest texel sits near
  2^14 (half floats end at 65504);
* the diffuse irradiance as a small cube map (``pipeline.panorama.irradiance_map``,
  SH9 of the map with its bright lights summed exactly) and the nine SH coefficients
  (Ramamoorthi & Hanrahan 2001) of the map;
* the statistics the viewer's defaults come from: the solid-angle-weighted log-average
  luminance and the 99.9th luminance percentile.

Non-finite texels are replaced, never passed on: NaN and -Inf by 0, +Inf by the largest
finite value of the map (an overflow is a very bright light, not a hole), negative values
by 0; the page then shows a note that says how many. A map with nothing finite and
positive in it, a map of the wrong shape, a session with no probe: one clear error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rig.errors import DataError

#: largest cube face the page stores by default (6 x 512^2 half RGB texels = 9.4 MB)
MAX_FACE = 512
#: the brightest texel is stored near this value (half floats end at 65504)
HALF_TOP = 2.0**14
#: irradiance cube face size: irradiance is smooth, 32 texels lose nothing
IRRADIANCE_FACE = 32
#: where a session keeps its probe
SESSION_PROBE = Path("derived") / "probe" / "latlong.exr"


class ViewerInputError(DataError):
    """The environment for a viewer is missing or unusable."""


@dataclass
class Environment:
    """The textures and statistics of one environment, as the page stores them.

    ``faces`` and ``irradiance`` hold exactly the values the page's shaders read (the
    stored half floats times their scale), so a CPU render from them is comparable
    texel for texel.
    """

    faces: np.ndarray  # (6, N, N, 3) float32
    faces_half: np.ndarray  # (6, N, N, 3) float16, what the page stores
    scale: float  # faces = faces_half * scale
    irradiance: np.ndarray  # (6, M, M, 3) float32
    irradiance_half: np.ndarray
    irradiance_scale: float
    sh9: np.ndarray  # (9, 3)
    log_average: float  # solid-angle weighted log-average luminance (scene units)
    white: float  # 99.9th luminance percentile (scene units)
    source: str  # what it was made from, for the page's title
    notes: list[str] = field(default_factory=list)

    @property
    def face_size(self) -> int:
        """Texels per cube face side."""
        return int(self.faces.shape[1])


def _fail(message: str) -> ViewerInputError:
    return ViewerInputError(message)


def locate(path: Path) -> Path:
    """The image file a ``rig view`` argument names: a probe image, or a session's probe."""
    path = Path(path)
    if path.is_dir():
        if not (path / "session.json").exists():
            raise _fail(
                f"{path} is neither an hdrig session (no session.json) nor an image; give a "
                "session directory or a lat-long / cube-cross EXR"
            )
        probe = path / SESSION_PROBE
        if not probe.exists():
            raise _fail(
                f"session {path} has no probe ({SESSION_PROBE} is missing): it is not a "
                f"probe session, or its stages have not run; run `rig report {path} "
                "--process` first"
            )
        return probe
    if not path.exists():
        raise _fail(f"{path} does not exist; give a session directory or a probe EXR")
    return path


def _rgb(image: np.ndarray, path: Path) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 2:
        img = img[..., None]
    c = img.shape[2]
    if c in (1, 2):  # grey, or grey + alpha
        return np.repeat(img[..., :1], 3, axis=2)
    if c >= 3:
        return img[..., :3]
    raise _fail(f"{path}: {c} channels; expected grey or RGB")


def sanitise(image: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """Replace non-finite and negative texels (module policy); return the notes to show."""
    img = np.asarray(image, np.float32)
    finite = np.isfinite(img)
    notes = []
    if not finite.all():
        nan = int(np.isnan(img).any(axis=-1).sum())
        pinf = int(np.isposinf(img).any(axis=-1).sum())
        ninf = int(np.isneginf(img).any(axis=-1).sum())
        good = img[finite]
        top = float(good.max()) if good.size else 0.0
        img = np.where(np.isposinf(img), np.float32(top), img)
        img = np.where(np.isfinite(img), img, np.float32(0.0))
        parts = []
        if nan:
            parts.append(f"{nan} NaN texel{'s' if nan != 1 else ''} shown black")
        if pinf:
            parts.append(f"{pinf} +Inf texel{'s' if pinf != 1 else ''} shown at the brightest "
                         f"finite value ({top:.4g})")  # fmt: skip
        if ninf:
            parts.append(f"{ninf} -Inf texel{'s' if ninf != 1 else ''} shown black")
        notes.append("the environment had non-finite values: " + "; ".join(parts))
    neg = img < 0
    if neg.any():
        n = int(neg.any(axis=-1).sum())
        img = np.maximum(img, np.float32(0.0))
        notes.append(f"{n} texel{'s' if n != 1 else ''} with negative values clipped to 0")
    return np.ascontiguousarray(img, np.float32), notes


def _kind(shape: tuple[int, ...], path: Path) -> tuple[str, str | None]:
    from pipeline.panorama.conventions import guess_cube_layout

    h, w = shape[:2]
    if w == 2 * h:
        if h < 4:
            raise _fail(f"{path}: a {w}x{h} lat-long is too small to view (at least 8x4)")
        return "latlong", None
    try:
        layout = guess_cube_layout(h, w)
    except ValueError:
        raise _fail(
            f"{path} is {w}x{h}: a lat-long map must be 2:1 and a cube map a 4:3 or 3:4 cross "
            "or a 6:1 strip"
        ) from None
    return "cube", layout


def _half_scale(top: float) -> float:
    """A power of two ``s`` with ``top / s`` near :data:`HALF_TOP` (1 for a black map)."""
    if not top > 0:
        return 1.0
    return 2.0 ** (math.ceil(math.log2(top)) - math.log2(HALF_TOP))


def _to_half(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    scale = _half_scale(float(np.max(values)) if values.size else 0.0)
    half = (np.asarray(values, np.float64) / scale).astype(np.float16)
    return half, half.astype(np.float32) * np.float32(scale), scale


def face_size_for(kind: str, shape: tuple[int, ...], max_face: int) -> int:
    """The power of two at most the source's resolution (lat-long ``H / 2``) and ``max_face``."""
    from pipeline.panorama.conventions import guess_cube_layout

    h, w = shape[:2]
    if kind == "latlong":
        native = h // 2
    else:
        native = w // {"cross-h": 4, "cross-v": 3, "strip": 6}[guess_cube_layout(h, w)]
    return 1 << math.floor(math.log2(max(4, min(native, max_face))))


def prepare(image: np.ndarray, *, source: str, max_face: int = MAX_FACE) -> Environment:
    """Textures and statistics of an environment image (lat-long or cube layout)."""
    from pipeline.panorama import convert, irradiance_map, map_solid_angles, sh9_coefficients
    from pipeline.panorama.conventions import layout_to_faces
    from pipeline.tonemap.common import REC709_LUMA

    path = Path(source)
    rgb = _rgb(image, path)
    kind, layout = _kind(rgb.shape, path)
    rgb, notes = sanitise(rgb)
    if not (rgb > 0).any():
        raise _fail(f"{path} is black everywhere (no light to view); is it the right file?")
    n = face_size_for(kind, rgb.shape, max_face)
    if kind == "latlong":
        faces = convert(rgb, "latlong", "cube", n)
    else:
        src = layout_to_faces(rgb, layout)
        faces = src if src.shape[1] == n else convert(src, "cube", "cube", n)
    faces = np.maximum(np.asarray(faces, np.float32), 0.0)
    faces_half, faces_dec, scale = _to_half(faces)
    irr = np.maximum(irradiance_map(faces_dec, "cube", out_kind="cube", size=IRRADIANCE_FACE), 0.0)
    irr_half, irr_dec, irr_scale = _to_half(np.asarray(irr, np.float32))
    sh9 = np.asarray(sh9_coefficients(faces_dec, "cube"), np.float64)
    lum = np.einsum("...c,c->...", faces_dec, REC709_LUMA.astype(np.float64))
    om = np.asarray(map_solid_angles("cube", n), np.float64)
    positive = lum > 0
    floor = max(float(lum[positive].min()) if positive.any() else 1e-30, 1e-30)
    log_av = float(np.exp(np.sum(om * np.log(np.maximum(lum, floor))) / np.sum(om)))
    white = float(np.percentile(lum, 99.9))
    return Environment(
        faces=faces_dec,
        faces_half=faces_half,
        scale=scale,
        irradiance=irr_dec,
        irradiance_half=irr_half,
        irradiance_scale=irr_scale,
        sh9=sh9,
        log_average=log_av,
        white=max(white, log_av),
        source=source,
        notes=notes,
    )


def load(path: str | Path, *, max_face: int = MAX_FACE) -> Environment:
    """Read and prepare the environment a ``rig view`` argument names (see :func:`locate`)."""
    from pipeline.io import read_image

    file = locate(Path(path))
    try:
        image, _meta = read_image(file)
    except DataError as exc:
        raise _fail(f"{file}: cannot read it as an HDR image ({exc})") from None
    return prepare(image, source=str(file), max_face=max_face)

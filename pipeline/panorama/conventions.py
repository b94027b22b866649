"""Every panorama convention of hdrig, pinned in one place.

All maps are functions between unit world directions and continuous pixel
coordinates. The world is right-handed with +Y up; at azimuth 0 the camera sits on +Z
looking along -Z (``docs/design.md``, "Conventions", describes these for users).

Pixel coordinates
    ``x`` grows to the right and ``y`` downwards; pixel ``(col, row)`` has its centre at
    ``x = col + 0.5``, ``y = row + 0.5`` in *continuous* coordinates. The functions here
    return *index* coordinates (``col``, ``row``, centre of the first pixel = 0), the form
    :func:`cv2.remap` takes.

Lat-long (equirectangular), ``W x H``
    ``u = 0.5 + atan2(x, -z) / (2 pi)``, ``v = acos(y) / pi``; ``u = (col + 0.5) / W``,
    ``v = (row + 0.5) / H``. The image centre looks along -Z, +X is at ``u = 0.75``
    (the map is seen from inside the sphere), the top row is +Y.

Cube (OpenGL), six ``N x N`` faces in the order +X, -X, +Y, -Y, +Z, -Z
    The major axis ``ma`` picks the face; ``(sc, tc)`` per face is +X ``(-z, -y)``,
    -X ``(z, -y)``, +Y ``(x, z)``, -Y ``(x, -z)``, +Z ``(x, -y)``, -Z ``(-x, -y)``;
    ``s = (sc / |ma| + 1) / 2`` is the column fraction and ``t = (tc / |ma| + 1) / 2``
    the row fraction from the top (OpenGL 4.6 core spec, table 8.19; row 0 stored
    first). Layouts: ``"cross-h"`` (4 x 3 faces: +Y above +Z; -X +Z +X -Z in the
    middle row; -Y below +Z), ``"cross-v"`` (3 x 4: as ``cross-h`` without -Z, which
    sits below -Y turned by 180 degrees), ``"strip"`` (one row of six, OpenGL order)
    and ``"faces"`` (an array ``(6, N, N, C)``; six files ``px nx py ny pz nz``).

Mirror ball, ``S x S`` (Debevec's light-probe format)
    Normalised image coordinates ``a = 2 (col + 0.5) / S - 1`` (right) and
    ``b = 1 - 2 (row + 0.5) / S`` (up), ``r = hypot(a, b) <= 1``. The centre is +Z
    (toward the camera), the rim -Z; ``theta`` is the angle from +Z and
    ``r = sin(theta / 2)`` (orthographic view of a perfect mirror sphere).

Angular map, ``S x S`` (Debevec's angular map)
    As the mirror ball with ``r = theta / pi``.

Every function is vectorised over leading dimensions and works in float64 internally
when handed float64 (the tests), float32 otherwise (the maps).
"""

from __future__ import annotations

from typing import Final, Literal

import numpy as np

from rig.errors import ConfigError

MapKind = Literal["latlong", "cube", "angular", "ball"]
MAP_KINDS: Final[tuple[str, ...]] = ("latlong", "cube", "angular", "ball")

#: OpenGL face order and the six-file suffixes
CUBE_FACES: Final[tuple[str, ...]] = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")
CUBE_FACE_FILES: Final[tuple[str, ...]] = ("px", "nx", "py", "ny", "pz", "nz")
CUBE_LAYOUTS: Final[tuple[str, ...]] = ("cross-h", "cross-v", "strip", "faces")

#: (face, column, row, rotation by 180 degrees) of each face in each layout, in face units
_LAYOUT_CELLS: Final[dict[str, tuple[tuple[int, int, bool], ...]]] = {
    # index = face (+X, -X, +Y, -Y, +Z, -Z): (col, row, rot180)
    "cross-h": ((2, 1, False), (0, 1, False), (1, 0, False), (1, 2, False), (1, 1, False),
                (3, 1, False)),
    "cross-v": ((2, 1, False), (0, 1, False), (1, 0, False), (1, 2, False), (1, 1, False),
                (1, 3, True)),
    "strip": ((0, 0, False), (1, 0, False), (2, 0, False), (3, 0, False), (4, 0, False),
              (5, 0, False)),
}  # fmt: skip
_LAYOUT_SHAPE: Final[dict[str, tuple[int, int]]] = {
    "cross-h": (4, 3),
    "cross-v": (3, 4),
    "strip": (6, 1),
}


class ConventionError(ConfigError):
    """A map kind, layout or map size does not exist or does not fit."""


def _normalise(d: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(d, axis=-1, keepdims=True)
    return d / np.maximum(n, np.finfo(d.dtype).tiny)


def _float(d: np.ndarray) -> np.ndarray:
    d = np.asarray(d)
    return d if d.dtype in (np.float32, np.float64) else d.astype(np.float64)


def _xyz(d: np.ndarray | tuple[np.ndarray, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Components of directions given as ``(..., 3)`` or as a planar ``(x, y, z)`` tuple.

    The planar form (three contiguous arrays) is what the resampler passes: numpy runs
    several times faster on contiguous components than on strided ``d[..., i]`` views.
    """
    if isinstance(d, tuple):
        x, y, z = (_float(c) for c in d)
        return x, y, z
    d = _float(d)
    return d[..., 0], d[..., 1], d[..., 2]


# ----------------------------------------------------------------------------- lat-long
def latlong_uv_to_dir(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Lat-long fractions ``(u, v)`` in [0, 1] to unit directions ``(..., 3)``.

    Inverse of ``u = 0.5 + atan2(x, -z) / (2 pi)``, ``v = acos(y) / pi``.
    """
    phi = (np.asarray(u) - 0.5) * (2.0 * np.pi)
    theta = np.asarray(v) * np.pi
    st = np.sin(theta)
    return np.stack([st * np.sin(phi), np.cos(theta), -st * np.cos(phi)], axis=-1)


def dir_to_latlong_uv(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit directions to lat-long fractions ``(u, v)``; ``u`` in [0, 1), ``v`` in [0, 1]."""
    x, y, z = _xyz(d)
    u = np.arctan2(x, -z)
    u *= 1.0 / (2.0 * np.pi)
    u += 0.5
    u = np.where(u >= 1.0, u - 1.0, u)
    v = np.arccos(np.clip(y, -1.0, 1.0))
    v *= 1.0 / np.pi
    return u, v


def latlong_directions_planar(
    width: int, height: int, dtype: type = np.float32
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`latlong_directions` as three contiguous ``(height, width)`` arrays."""
    phi = ((np.arange(width, dtype=np.float64) + 0.5) / width - 0.5) * (2.0 * np.pi)
    theta = (np.arange(height, dtype=np.float64) + 0.5) / height * np.pi
    st, ct = np.sin(theta).astype(dtype), np.cos(theta).astype(dtype)
    sp, cp = np.sin(phi).astype(dtype), np.cos(phi).astype(dtype)
    x = st[:, None] * sp[None, :]
    z = -st[:, None] * cp[None, :]
    y = np.repeat(ct[:, None], width, axis=1)
    return x, y, z


def latlong_directions(width: int, height: int, dtype: type = np.float32) -> np.ndarray:
    """Directions of every lat-long pixel centre, shape ``(height, width, 3)``.

    Built from per-row and per-column sines and cosines (float64), then stored in
    ``dtype``: the same values as :func:`latlong_uv_to_dir` on the pixel grid.
    """
    phi = ((np.arange(width, dtype=np.float64) + 0.5) / width - 0.5) * (2.0 * np.pi)
    theta = (np.arange(height, dtype=np.float64) + 0.5) / height * np.pi
    st, ct = np.sin(theta).astype(dtype), np.cos(theta).astype(dtype)
    sp, cp = np.sin(phi).astype(dtype), np.cos(phi).astype(dtype)
    out = np.empty((height, width, 3), dtype)
    np.multiply(st[:, None], sp[None, :], out=out[..., 0])
    out[..., 1] = ct[:, None]
    np.multiply(-st[:, None], cp[None, :], out=out[..., 2])
    return out


def dir_to_latlong_px(d: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit directions to lat-long index coordinates ``(col, row)`` (pixel centre = integer)."""
    u, v = dir_to_latlong_uv(d)
    return u * width - 0.5, v * height - 0.5


def latlong_solid_angles(width: int, height: int) -> np.ndarray:
    """Exact solid angle of each lat-long row's pixels in steradians, shape ``(height,)``.

    A pixel of row ``j`` spans ``theta`` in ``[j pi / H, (j + 1) pi / H]`` and ``2 pi / W``
    in azimuth: ``Omega_j = (2 pi / W) (cos theta_j - cos theta_{j+1})``; the rows sum to
    ``4 pi`` exactly.
    """
    edges = np.cos(np.linspace(0.0, np.pi, height + 1))
    return (2.0 * np.pi / width) * (edges[:-1] - edges[1:])


# ----------------------------------------------------------------------------- cube
def dir_to_cube(d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit directions to ``(face, s, t)``: OpenGL face index 0..5 (int32) and fractions in [0, 1].

    Ties between axes go to X before Y before Z (any choice is continuous there).
    """
    x, y, z = _xyz(d)
    ax, ay, az = np.abs(x), np.abs(y), np.abs(z)
    is_x = (ax >= ay) & (ax >= az)
    is_y = ~is_x & (ay >= az)
    neg_x, neg_y, neg_z = x < 0, y < 0, z < 0
    face = np.where(is_x, neg_x, np.where(is_y, 2 + neg_y, 4 + neg_z)).astype(np.int32)
    ma = np.maximum(np.maximum(ax, ay), az)
    # +X -z, -X z | +Y x, -Y x | +Z x, -Z -x   (sc);   +Y z, -Y -z, else -y   (tc)
    sc = np.where(is_x, np.where(neg_x, z, -z), np.where(is_y | ~neg_z, x, -x))
    tc = np.where(is_y, np.where(neg_y, -z, z), -y)
    inv = 0.5 / np.maximum(ma, np.finfo(ma.dtype).tiny)
    sc *= inv
    sc += 0.5
    tc *= inv
    tc += 0.5
    return face, sc, tc


def cube_to_dir(face: np.ndarray, s: np.ndarray, t: np.ndarray) -> np.ndarray:
    """OpenGL face index and fractions ``(s, t)`` to unit directions (any ``s, t``, even outside).

    Outside [0, 1] the point lies on the face's plane extended, which is what the seam
    padding of the resampler needs.
    """
    face = np.asarray(face)
    sc = 2.0 * np.asarray(s) - 1.0
    tc = 2.0 * np.asarray(t) - 1.0
    one = np.ones_like(sc)
    conds = [face == k for k in range(6)]
    x = np.select(conds, [one, -one, sc, sc, sc, -sc])
    y = np.select(conds, [-tc, -tc, one, -one, -tc, -tc])
    z = np.select(conds, [-sc, sc, tc, -tc, one, -one])
    return _normalise(np.stack([x, y, z], axis=-1))


def cube_directions_planar(
    size: int, dtype: type = np.float32
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`cube_directions` as three contiguous ``(6, size, size)`` arrays (same values).

    Written face by face into planar arrays: no strided ``(..., 3)`` intermediate.
    """
    a, b, one = _cube_face_terms(size, dtype)
    x = np.empty((6, size, size), dtype)
    y = np.empty((6, size, size), dtype)
    z = np.empty((6, size, size), dtype)
    na, nb, none = -a, -b, -one
    for k, (fx, fy, fz) in enumerate(
        ((one, nb, na), (none, nb, a), (a, one, b), (a, none, nb), (a, nb, one), (na, nb, none))
    ):
        x[k], y[k], z[k] = fx, fy, fz
    return x, y, z


def _cube_face_terms(size: int, dtype: type) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``sc / r``, ``tc / r`` and ``1 / r`` at a face's texel centres, ``r = |(sc, tc, 1)|``."""
    f = 2.0 * (np.arange(size, dtype=np.float64) + 0.5) / size - 1.0
    sc, tc = np.meshgrid(f, f)
    inv = 1.0 / np.sqrt(1.0 + sc * sc + tc * tc)
    return (sc * inv).astype(dtype), (tc * inv).astype(dtype), inv.astype(dtype)


def cube_directions(size: int, dtype: type = np.float32) -> np.ndarray:
    """Directions of every texel centre of the six faces, shape ``(6, size, size, 3)``."""
    a, b, one = _cube_face_terms(size, dtype)
    out = np.empty((6, size, size, 3), dtype=dtype)
    # (x, y, z) of each face from (sc, tc), as in cube_to_dir
    for k, (x, y, z) in enumerate(
        ((one, -b, -a), (-one, -b, a), (a, one, b), (a, -one, -b), (a, -b, one), (-a, -b, -one))
    ):
        out[k, ..., 0], out[k, ..., 1], out[k, ..., 2] = x, y, z
    return out


def cube_solid_angles(size: int) -> np.ndarray:
    """Exact solid angle of each texel of one face in steradians, shape ``(size, size)``.

    The solid angle of the face rectangle ``[0, X] x [0, Y]`` at unit distance is
    ``atan2(X Y, sqrt(X^2 + Y^2 + 1))``; a texel is the inclusion-exclusion of its four
    corners. The six faces sum to ``4 pi``.
    """
    e = np.linspace(-1.0, 1.0, size + 1)
    X, Y = np.meshgrid(e, e)
    A = np.arctan2(X * Y, np.sqrt(X * X + Y * Y + 1.0))
    return A[1:, 1:] - A[:-1, 1:] - A[1:, :-1] + A[:-1, :-1]


def dir_to_cube_px(d: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit directions to ``(face, col, row)`` index coordinates on an ``N x N`` face."""
    face, s, t = dir_to_cube(d)
    return face, s * size - 0.5, t * size - 0.5


def cube_layout_shape(layout: str, size: int) -> tuple[int, int]:
    """Image ``(height, width)`` of a cube layout with faces of ``size``."""
    if layout not in _LAYOUT_SHAPE:
        raise ConventionError(f"unknown cube layout {layout!r}; expected one of {CUBE_LAYOUTS}")
    cols, rows = _LAYOUT_SHAPE[layout]
    return rows * size, cols * size


def faces_to_layout(faces: np.ndarray, layout: str) -> np.ndarray:
    """Arrange six faces ``(6, N, N, C)`` into one layout image (unused cells are 0)."""
    if layout == "faces":
        return faces
    n = faces.shape[1]
    h, w = cube_layout_shape(layout, n)
    out = np.zeros((h, w, *faces.shape[3:]), dtype=faces.dtype)
    for k, (col, row, rot) in enumerate(_LAYOUT_CELLS[layout]):
        face = faces[k][::-1, ::-1] if rot else faces[k]
        out[row * n : (row + 1) * n, col * n : (col + 1) * n] = face
    return out


def layout_to_faces(image: np.ndarray, layout: str | None = None) -> np.ndarray:
    """Split a layout image into six faces ``(6, N, N, C)``; the layout is guessed by aspect."""
    image = np.asarray(image)
    if image.ndim >= 3 and image.shape[0] == 6 and image.shape[1] == image.shape[2]:
        return image
    layout = layout or guess_cube_layout(image.shape[0], image.shape[1])
    if layout == "faces":
        return image
    cols, rows = _LAYOUT_SHAPE[layout]
    n = image.shape[1] // cols
    if image.shape[0] != rows * n or image.shape[1] != cols * n:
        raise ConventionError(
            f"a {layout} cube image must be {cols * n}x{rows * n} for faces of {n}, "
            f"got {image.shape[1]}x{image.shape[0]}"
        )
    faces = np.empty((6, n, n, *image.shape[2:]), dtype=image.dtype)
    for k, (col, row, rot) in enumerate(_LAYOUT_CELLS[layout]):
        face = image[row * n : (row + 1) * n, col * n : (col + 1) * n]
        faces[k] = face[::-1, ::-1] if rot else face
    return faces


def guess_cube_layout(height: int, width: int) -> str:
    """Cube layout from an image's aspect: 4:3 ``cross-h``, 3:4 ``cross-v``, 6:1 ``strip``."""
    for name, (cols, rows) in _LAYOUT_SHAPE.items():
        if width * rows == height * cols and width % cols == 0:
            return name
    raise ConventionError(
        f"a {width}x{height} image is not a cube layout (4:3 cross-h, 3:4 cross-v, 6:1 strip)"
    )


# ----------------------------------------------------------------------------- ball, angular
def disc_grid(size: int) -> tuple[np.ndarray, np.ndarray]:
    """Normalised coordinates ``(a, b)`` of an ``S x S`` disc map's pixel centres (b up)."""
    f = 2.0 * (np.arange(size, dtype=np.float64) + 0.5) / size - 1.0
    return np.meshgrid(f, -f)


def disc_ab_to_dir(a: np.ndarray, b: np.ndarray, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """Disc coordinates to ``(directions, valid)``; ``kind`` is ``"ball"`` or ``"angular"``.

    Ball: ``theta = 2 asin(r)``; angular: ``theta = pi r``. Outside the unit disc
    ``valid`` is False and the direction is that of the nearest rim point.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    r = np.hypot(a, b)
    valid = r <= 1.0
    rc = np.minimum(r, 1.0)
    theta = 2.0 * np.arcsin(rc) if kind == "ball" else np.pi * rc
    _check_disc(kind)
    st = np.sin(theta)
    safe = np.where(r > 0, r, 1.0)
    ca = np.where(r > 0, a / safe, 1.0)
    sb = np.where(r > 0, b / safe, 0.0)
    return np.stack([st * ca, st * sb, np.cos(theta)], axis=-1), valid


def dir_to_disc_ab(d: np.ndarray, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """Unit directions to disc coordinates ``(a, b)``.

    Ball ``r = sin(theta / 2)``, angular ``r = theta / pi``.

    The direction -Z (the rim) maps to ``(1, 0)``.
    """
    _check_disc(kind)
    x, y, z = _xyz(d)
    theta = np.arccos(np.clip(z, -1.0, 1.0))
    r = np.sin(theta * 0.5) if kind == "ball" else theta / np.pi
    rho = np.hypot(x, y)
    safe = np.where(rho > 0, rho, 1.0)
    ca = np.where(rho > 0, x / safe, 1.0)
    sb = np.where(rho > 0, y / safe, 0.0)
    return r * ca, r * sb


def disc_directions(
    size: int, kind: str, dtype: type = np.float32
) -> tuple[np.ndarray, np.ndarray]:
    """Directions and validity of every pixel of an ``S x S`` ball or angular map."""
    a, b = disc_grid(size)
    d, valid = disc_ab_to_dir(a, b, kind)
    return d.astype(dtype), valid


def dir_to_disc_px(d: np.ndarray, size: int, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """Unit directions to index coordinates ``(col, row)`` on an ``S x S`` disc map."""
    a, b = dir_to_disc_ab(d, kind)
    return (a + 1.0) * 0.5 * size - 0.5, (1.0 - b) * 0.5 * size - 0.5


def disc_solid_angles(size: int, kind: str) -> np.ndarray:
    """Solid angle of each disc-map pixel (0 outside the disc), shape ``(S, S)``.

    Ball: the map is equal-area, ``dOmega = 4 da db`` (each pixel ``16 / S^2`` sr);
    angular: ``dOmega = pi sin(pi r) / r da db``. Pixels cut by the rim count the part
    inside it, estimated by 4 x 4 supersampling.
    """
    _check_disc(kind)
    k = 4
    f = 2.0 * (np.arange(size * k, dtype=np.float64) + 0.5) / (size * k) - 1.0
    a, b = np.meshgrid(f, -f)
    r = np.hypot(a, b)
    inside = r <= 1.0
    if kind == "ball":
        dens = np.where(inside, 4.0, 0.0)
    else:
        safe = np.where(r > 0, r, 1.0)
        dens = np.where(inside, np.where(r > 0, np.pi * np.sin(np.pi * r) / safe, np.pi**2), 0.0)
    pix = (2.0 / size) ** 2
    return dens.reshape(size, k, size, k).mean(axis=(1, 3)) * pix


def _check_disc(kind: str) -> None:
    if kind not in ("ball", "angular"):
        raise ConventionError(f"unknown disc map {kind!r}; expected 'ball' or 'angular'")


# ----------------------------------------------------------------------------- any map
def map_directions(kind: str, size: tuple[int, int] | int) -> tuple[np.ndarray, np.ndarray]:
    """Directions ``(..., 3)`` and validity of every pixel of a map.

    ``size`` is ``(width, height)`` for lat-long and the face or disc size otherwise;
    cube directions have shape ``(6, N, N, 3)``.
    """
    if kind == "latlong":
        w, h = size if isinstance(size, tuple) else (2 * size, size)
        d = latlong_directions(w, h)
        return d, np.ones(d.shape[:-1], bool)
    if kind == "cube":
        n = size if isinstance(size, int) else size[0]
        d = cube_directions(n)
        return d, np.ones(d.shape[:-1], bool)
    if kind in ("ball", "angular"):
        n = size if isinstance(size, int) else size[0]
        return disc_directions(n, kind)
    raise ConventionError(f"unknown map kind {kind!r}; expected one of {MAP_KINDS}")


def rotation_y(azimuth_deg: float) -> np.ndarray:
    """Rotation matrix about +Y by ``azimuth_deg`` (counter-clockwise seen from above).

    ``rotation_y(90) @ (0, 0, 1) == (1, 0, 0)``: the camera at azimuth 90 sits on +X.
    """
    a = np.deg2rad(azimuth_deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


__all__ = [
    "CUBE_FACES",
    "CUBE_FACE_FILES",
    "CUBE_LAYOUTS",
    "MAP_KINDS",
    "ConventionError",
    "MapKind",
    "cube_directions",
    "cube_directions_planar",
    "cube_layout_shape",
    "cube_solid_angles",
    "cube_to_dir",
    "dir_to_cube",
    "dir_to_cube_px",
    "dir_to_disc_ab",
    "dir_to_disc_px",
    "dir_to_latlong_px",
    "dir_to_latlong_uv",
    "disc_ab_to_dir",
    "disc_directions",
    "disc_grid",
    "disc_solid_angles",
    "faces_to_layout",
    "guess_cube_layout",
    "latlong_directions",
    "latlong_directions_planar",
    "latlong_solid_angles",
    "latlong_uv_to_dir",
    "layout_to_faces",
    "map_directions",
    "rotation_y",
]

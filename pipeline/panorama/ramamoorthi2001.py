"""Nine-coefficient spherical-harmonic irradiance (Ramamoorthi & Hanrahan 2001).

R. Ramamoorthi and P. Hanrahan, "An Efficient Representation for Irradiance
Environment Maps", SIGGRAPH 2001.

Projection (eq. 10): ``L_lm = integral L(omega) Y_lm(omega) d omega`` over the sphere,
with the real SH basis of eq. 3 written in world coordinates::

    Y00 = 0.282095
    Y1-1 = 0.488603 y   Y10 = 0.488603 z   Y11 = 0.488603 x
    Y2-2 = 1.092548 xy  Y2-1 = 1.092548 yz  Y21 = 1.092548 xz
    Y20 = 0.315392 (3 z^2 - 1)             Y22 = 0.546274 (x^2 - y^2)

(the basis is rotation-covariant, so which world axis plays "z" does not matter as
long as projection and evaluation agree). Irradiance (eq. 13)::

    E(n) = c1 L22 (x^2 - y^2) + c3 L20 z^2 + c4 L00 - c5 L20
         + 2 c1 (L2-2 xy + L21 xz + L2-1 yz) + 2 c2 (L11 x + L1-1 y + L10 z)

with c1 = 0.429043, c2 = 0.511664, c3 = 0.743125, c4 = 0.886227, c5 = 0.247708.

Lat-long maps are projected with *exact* per-pixel integrals of each basis function
(the map is taken as constant over each pixel; the integrals of the monomials over a
pixel's ``[theta0, theta1] x [phi0, phi1]`` cell are closed forms), so a constant map of 1
gives ``E = pi`` to float64 rounding. Cube maps use exact texel solid angles with the
basis at texel centres; the cube's symmetry still makes the white furnace exact.
"""

from __future__ import annotations

import numpy as np

from pipeline.panorama import conventions as cv

C1, C2, C3, C4, C5 = 0.429043, 0.511664, 0.743125, 0.886227, 0.247708

#: order of the nine coefficients in every array this module returns
SH_ORDER = ("L00", "L1-1", "L10", "L11", "L2-2", "L2-1", "L20", "L21", "L22")

_K0, _K1, _K2, _K20, _K22 = 0.282095, 0.488603, 1.092548, 0.315392, 0.546274


def sh9_basis(d: np.ndarray) -> np.ndarray:
    """The nine basis functions at unit directions ``d (..., 3)``, shape ``(..., 9)``."""
    d = np.asarray(d, dtype=np.float64)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return np.stack(
        [
            np.full_like(x, _K0),
            _K1 * y,
            _K1 * z,
            _K1 * x,
            _K2 * x * y,
            _K2 * y * z,
            _K20 * (3.0 * z * z - 1.0),
            _K2 * x * z,
            _K22 * (x * x - y * y),
        ],
        axis=-1,
    )


def _theta_integrals(t0: np.ndarray, t1: np.ndarray) -> dict[str, np.ndarray]:
    """Closed-form integrals over ``[t0, t1]`` of the theta factors (times sin theta)."""

    def prim(t: np.ndarray) -> dict[str, np.ndarray]:
        s, c = np.sin(t), np.cos(t)
        return {
            "s": -c,  # int sin
            "s2": t / 2 - np.sin(2 * t) / 4,  # int sin^2  (x, z carry one sin)
            "cs": s * s / 2,  # int cos sin  (y)
            "s2c": s**3 / 3,  # int sin^2 cos (xy, yz)
            "s3": -c + c**3 / 3,  # int sin^3 (xz, x^2, z^2)
            "c2s": -(c**3) / 3,  # int cos^2 sin (y^2)
        }

    a, b = prim(t0), prim(t1)
    return {k: b[k] - a[k] for k in a}


def _phi_integrals(p0: np.ndarray, p1: np.ndarray) -> dict[str, np.ndarray]:
    def prim(p: np.ndarray) -> dict[str, np.ndarray]:
        return {
            "1": p,
            "sp": -np.cos(p),
            "cp": np.sin(p),
            "spcp": np.sin(p) ** 2 / 2,
            "sp2": p / 2 - np.sin(2 * p) / 4,
            "cp2": p / 2 + np.sin(2 * p) / 4,
        }

    a, b = prim(p0), prim(p1)
    return {k: b[k] - a[k] for k in a}


def project_latlong(image: np.ndarray) -> np.ndarray:
    """SH9 coefficients ``(9, C)`` of a lat-long map by exact per-pixel integration.

    With ``phi = atan2(x, -z)`` and ``theta = acos(y)`` the directions are
    ``x = sin(theta) sin(phi)``, ``y = cos(theta)``, ``z = -sin(theta) cos(phi)``; every
    monomial of degree <= 2 separates into a theta integral and a phi integral.
    """
    img = np.asarray(image)
    if img.ndim == 2:
        img = img[..., None]
    img = img.astype(np.float64, copy=False)  # float64 sums: the white furnace stays exact
    h, w = img.shape[:2]
    te = np.linspace(0.0, np.pi, h + 1)
    pe = np.linspace(-np.pi, np.pi, w + 1)
    T = _theta_integrals(te[:-1], te[1:])
    P = _phi_integrals(pe[:-1], pe[1:])
    # row sums of the image against every phi factor in one matrix product: (h, C, 6)
    names = list(P)
    Pm = np.stack([P[k] for k in names], axis=1)
    rows = np.matmul(img.transpose(0, 2, 1), Pm)
    R = {k: rows[..., i] for i, k in enumerate(names)}

    def cell(tk: str, pk: str, sign: float = 1.0) -> np.ndarray:
        return sign * np.einsum("h,hc->c", T[tk], R[pk])

    one = cell("s", "1")
    x = cell("s2", "sp")
    y = cell("cs", "1")
    z = cell("s2", "cp", -1.0)
    xy = cell("s2c", "sp")
    yz = cell("s2c", "cp", -1.0)
    xz = cell("s3", "spcp", -1.0)
    xx = cell("s3", "sp2")
    yy = cell("c2s", "1")
    zz = cell("s3", "cp2")
    return np.stack(
        [
            _K0 * one,
            _K1 * y,
            _K1 * z,
            _K1 * x,
            _K2 * xy,
            _K2 * yz,
            _K20 * (3.0 * zz - one),
            _K2 * xz,
            _K22 * (xx - yy),
        ]
    )


def project_weighted(values: np.ndarray, dirs: np.ndarray, solid_angles: np.ndarray) -> np.ndarray:
    """SH9 coefficients ``(9, C)`` from samples with solid-angle weights (eq. 10 as a sum)."""
    v = np.asarray(values, dtype=np.float64).reshape(-1, np.shape(values)[-1])
    basis = sh9_basis(np.asarray(dirs).reshape(-1, 3))
    wgt = np.asarray(solid_angles, dtype=np.float64).reshape(-1)
    return np.einsum("nk,n,nc->kc", basis, wgt, v)


def project_cube(faces: np.ndarray) -> np.ndarray:
    """SH9 coefficients ``(9, C)`` of six cube faces ``(6, N, N, C)`` (exact texel solid angles)."""
    n = faces.shape[1]
    dirs = cv.cube_directions(n, dtype=np.float64)
    om = np.broadcast_to(cv.cube_solid_angles(n), (6, n, n))
    return project_weighted(faces, dirs, om)


def irradiance(coeffs: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Irradiance ``E(n)`` (eq. 13) at unit normals ``(..., 3)``; shape ``(..., C)``, float32."""
    L = np.asarray(coeffs, dtype=np.float64)
    n = np.asarray(normals, dtype=np.float64)
    x, y, z = (n[..., i, None] for i in range(3))
    e = (
        C1 * L[8] * (x * x - y * y)
        + C3 * L[6] * z * z
        + C4 * L[0]
        - C5 * L[6]
        + 2.0 * C1 * (L[4] * x * y + L[7] * x * z + L[5] * y * z)
        + 2.0 * C2 * (L[3] * x + L[1] * y + L[2] * z)
    )
    return e.astype(np.float32)


def irradiance_matrix(coeffs: np.ndarray) -> np.ndarray:
    """The ``4 x 4`` matrices ``M`` of eq. 12, shape ``(C, 4, 4)``.

    ``E(n) = n^T M n`` with ``n = (x, y, z, 1)``.
    """
    L = np.asarray(coeffs, dtype=np.float64)
    out = np.empty((L.shape[1], 4, 4))
    for c in range(L.shape[1]):
        l00, l1m1, l10, l11, l2m2, l2m1, l20, l21, l22 = L[:, c]
        out[c] = [
            [C1 * l22, C1 * l2m2, C1 * l21, C2 * l11],
            [C1 * l2m2, -C1 * l22, C1 * l2m1, C2 * l1m1],
            [C1 * l21, C1 * l2m1, C3 * l20, C2 * l10],
            [C2 * l11, C2 * l1m1, C2 * l10, C4 * l00 - C5 * l20],
        ]
    return out


__all__ = [
    "C1",
    "C2",
    "C3",
    "C4",
    "C5",
    "SH_ORDER",
    "irradiance",
    "irradiance_matrix",
    "project_cube",
    "project_latlong",
    "project_weighted",
    "sh9_basis",
]

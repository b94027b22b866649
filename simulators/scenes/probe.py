"""Light-probe studio: a chrome sphere in an HDR environment, ray traced from the rig camera.

Every camera ray is intersected with the sphere (radius ``a`` at the origin); a hit
reflects about the surface normal, ``r = d - 2 (d . n) n``, and carries the radiance of
whatever ``r`` meets first: the camera body, lens or tripod standing in the world at
the rig pose, or the environment at infinity. The mirror-ball formula is never used:
the closed form ``r = sin(theta / 2)`` is what the tests compare this render against.

Reflectance is that of a metal, the unpolarised Fresnel equations for a conductor of
complex index ``eta = n + i k`` (Born & Wolf, *Principles of Optics*, sec. 14.2):

    R_s = |(cos i - w) / (cos i + w)|^2,  R_p = |(eta^2 cos i - w) / (eta^2 cos i + w)|^2,
    w = sqrt(eta^2 - sin^2 i),  R = (R_s + R_p) / 2,

with approximate values for chromium (n, k) = (3.2, 3.3), (2.9, 3.3), (2.3, 3.1) at
R, G, B (Rakic et al. 1998, via refractiveindex.info): about 55 % at normal incidence,
rising to 100 % at grazing. Optional scratches are thin great-circle arcs on the ball
that scatter part of the light diffusely.
"""

from __future__ import annotations

import math

import numpy as np

from simulators.optics import PinholeCamera
from simulators.scenes.base import Scene, SceneError, Shading
from simulators.scenes.environment import Environment
from simulators.world import RigPose

#: complex refractive index of chromium at R, G, B (approximate)
CHROME_ETA = np.array([3.2 + 3.3j, 2.9 + 3.3j, 2.3 + 3.1j])


def conductor_fresnel(cos_i: np.ndarray, eta: np.ndarray = CHROME_ETA) -> np.ndarray:
    """Unpolarised Fresnel reflectance of a conductor, (..., 3) float32 for cos_i (...)."""
    c = np.clip(np.asarray(cos_i, np.float64), 0.0, 1.0)[..., None]
    s2 = 1.0 - c * c
    e2 = eta * eta
    w = np.sqrt(e2 - s2)
    rs = np.abs((c - w) / (c + w)) ** 2
    rp = np.abs((e2 * c - w) / (e2 * c + w)) ** 2
    return (0.5 * (rs + rp)).astype(np.float32)


_FRESNEL_LUT_N = 4097


def _fresnel_lut(eta: np.ndarray) -> np.ndarray:
    """Reflectance tabulated on a uniform cos(i) grid (4097 x 3): fast per-pixel lookup."""
    return conductor_fresnel(np.linspace(0.0, 1.0, _FRESNEL_LUT_N), eta)


def _lookup(lut: np.ndarray, cos_i: np.ndarray) -> np.ndarray:
    x = np.clip(cos_i, 0.0, 1.0) * (lut.shape[0] - 1)
    i0 = np.minimum(x.astype(np.int64), lut.shape[0] - 2)
    f = (x - i0)[:, None]
    return lut[i0] * (1 - f) + lut[i0 + 1] * f


def _ray_near(ro, rd, centre, radius):
    """Rays (origins ro, unit rd) passing within ``radius`` of ``centre`` ahead of them."""
    oc = centre - ro
    tca = np.einsum("...i,...i->...", oc, rd)
    d2 = np.einsum("...i,...i->...", oc, oc) - tca * tca
    return (d2 <= radius * radius) & (tca > -radius)


def _capsule_hit(ro, rd, pa, pb, radius):
    """Ray-capsule distance (Quilez), inf where missed; ro (...,3) rd (...,3) unit."""
    ba = pb - pa
    oa = ro - pa
    baba = ba @ ba
    bard = rd @ ba
    baoa = oa @ ba
    rdoa = np.einsum("...i,...i->...", rd, oa)
    oaoa = np.einsum("...i,...i->...", oa, oa)
    a = baba - bard * bard
    b = baba * rdoa - baoa * bard
    c = baba * oaoa - baoa * baoa - radius * radius * baba
    h = b * b - a * c
    t = np.full(h.shape, np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        tb = (-b - np.sqrt(np.maximum(h, 0))) / a
        y = baoa + tb * bard
        body = (h >= 0) & (y > 0) & (y < baba) & (tb > 0)
        t = np.where(body, tb, t)
        # end caps: spheres at pa or pb
        for end, sel in ((pa, y <= 0), (pb, y >= baba)):
            oc = ro - end
            bb = np.einsum("...i,...i->...", rd, oc)
            cc = np.einsum("...i,...i->...", oc, oc) - radius * radius
            hh = bb * bb - cc
            tc = -bb - np.sqrt(np.maximum(hh, 0))
            ok = (h >= 0) & sel & (hh >= 0) & (tc > 0) & ~body
            t = np.where(ok, tc, t)
    return t


def _box_hit(ro, rd, lo, hi):
    """Ray-box (slab method) entry distance, inf where missed."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / rd
        t1 = (lo - ro) * inv
        t2 = (hi - ro) * inv
    near, far = np.minimum(t1, t2), np.maximum(t1, t2)
    # fmax/fmin skip the NaN of a ray lying in a slab face (0 * inf), without warnings
    tn = np.fmax(np.fmax(near[..., 0], near[..., 1]), near[..., 2])
    tf = np.fmin(np.fmin(far[..., 0], far[..., 1]), far[..., 2])
    hit = (tn <= tf) & (tn > 0)
    return np.where(hit, tn, np.inf)


class ProbeStudio(Scene):
    """A chrome sphere at the origin in ``env``, seen by the rig camera.

    Parameters
    ----------
    env : Environment
        The HDR surroundings (sky, user lat-long map, any object with ``radiance``).
    sphere_radius_mm : float
        Ball radius ``a``.
    fresnel : bool
        Metal Fresnel reflectance (True) or a perfect mirror (reflectance 1).
    scratches : float
        0 (polished) .. 1 (heavily scratched).
    rig_visible : bool
        Put the camera body, lens and tripod in the world (they show in the ball).
    camera_height_mm : float
        Height of the camera above the ground, for the tripod legs.
    seed : int
        Seed of the scratch pattern.
    """

    def __init__(
        self,
        env: Environment,
        sphere_radius_mm: float = 50.0,
        fresnel: bool = True,
        scratches: float = 0.0,
        rig_visible: bool = True,
        *,
        camera_height_mm: float = 1400.0,
        seed: int = 0,
    ) -> None:
        if not sphere_radius_mm > 0:
            raise SceneError(f"sphere radius must be > 0 mm, got {sphere_radius_mm}")
        if not 0 <= scratches <= 1:
            raise SceneError(f"scratches must be within [0, 1], got {scratches}")
        if not hasattr(env, "radiance"):
            raise SceneError("ProbeStudio needs an environment with a radiance(dirs) method")
        self.env = env
        self.radius = float(sphere_radius_mm)
        self.fresnel = bool(fresnel)
        self.scratches = float(scratches)
        self.rig_visible = bool(rig_visible)
        self.camera_height_mm = float(camera_height_mm)
        self.seed = int(seed)
        amb = env.ambient() if hasattr(env, "ambient") else np.ones(3)
        self.ambient = np.asarray(amb, np.float64)
        rng = np.random.default_rng([0x5C7A, self.seed])
        n = round(200 * self.scratches)
        m = rng.normal(size=(n, 3))
        self._scratch_normal = m / np.linalg.norm(m, axis=1, keepdims=True)
        q = np.cross(self._scratch_normal, rng.normal(size=(n, 3)))
        self._scratch_centre = q / np.linalg.norm(q, axis=1, keepdims=True)
        self._scratch_cos_len = np.cos(rng.uniform(0.05, 0.5, n))
        self._scratch_width = rng.uniform(0.002, 0.006, n)
        self._fresnel = _fresnel_lut(CHROME_ETA).astype(np.float64)

    def default_camera(self, width: int, height: int) -> PinholeCamera:
        """A 200 mm lens at 1 m (ball about 56 % of the width for the default radius)."""
        return PinholeCamera(width, height, focal_length_mm=200.0, distance_mm=1000.0)

    # ------------------------------------------------------------------ the rig
    def _rig_parts(self, camera: PinholeCamera, pose: RigPose):
        """World-space rig geometry: (kind, params, albedo) in the camera's frame at pose."""
        basis = camera.basis(pose)  # rows right, up, forward
        origin = camera.position(pose)

        def w(p):  # camera-frame point (x right, y up, z forward) -> world
            return origin + np.asarray(p, np.float64) @ basis

        h = self.camera_height_mm
        parts = [
            ("capsule", (w((0, 0, -95)), w((0, 0, -40)), 36.0), 0.03),  # lens barrel
            ("box", ((-72, -48, -175), (72, 58, -95)), 0.06),  # body (camera frame)
            ("capsule", (w((0, -48, -135)), w((0, -350, -135)), 16.0), 0.12),  # column
        ]
        top = (0, -350, -135)
        for ang in (90.0, 210.0, 330.0):
            a = math.radians(ang)
            foot = (550 * math.cos(a), -h, -135 + 550 * math.sin(a))
            parts.append(("capsule", (w(top), w(foot), 12.0), 0.2))
        return parts, basis, origin

    def _trace_rig(self, p, r, camera, pose):
        """First rig hit along rays p + t r: (t, radiance) with t = inf where none.

        Each part is first tested against its bounding sphere so only the few rays
        heading back toward the rig pay for the exact intersection.
        """
        parts, basis, origin = self._rig_parts(camera, pose)
        best = np.full(p.shape[:-1], np.inf)
        rad = np.zeros((*p.shape[:-1], 3), np.float64)
        for kind, geom, albedo in parts:
            if kind == "capsule":
                pa, pb, radius = geom
                centre = 0.5 * (pa + pb)
                bound = 0.5 * float(np.linalg.norm(pb - pa)) + radius
            else:
                lo, hi = np.asarray(geom[0], float), np.asarray(geom[1], float)
                centre = origin + 0.5 * (lo + hi) @ basis
                bound = 0.5 * float(np.linalg.norm(hi - lo))
            near = np.flatnonzero(_ray_near(p, r, centre, bound))
            if near.size == 0:
                continue
            pn, rn = p[near], r[near]
            if kind == "capsule":
                t = _capsule_hit(pn, rn, *geom)
            else:
                t = _box_hit((pn - origin) @ basis.T, rn @ basis.T, lo, hi)
            closer = t < best[near]
            idx = near[closer]
            best[idx] = t[closer]
            rad[idx] = albedo * self.ambient
        return best, rad

    # ------------------------------------------------------------------ shading
    def shade(
        self,
        origins: np.ndarray,
        dirs: np.ndarray,
        *,
        camera: PinholeCamera,
        pose: RigPose,
        frame_index: int,
    ) -> Shading:
        """Trace the sphere, reflect, then rig or environment."""
        o = origins
        d = dirs
        a = self.radius
        tca = -np.einsum("...i,...i->...", o, d)
        perp = o + tca[..., None] * d  # closest approach to the centre (stable far away)
        d2 = np.einsum("...i,...i->...", perp, perp)
        hit = (d2 <= a * a) & (tca > 0)
        thc = np.sqrt(np.maximum(a * a - d2, 0.0))
        t = tca - thc
        radiance = self.env.radiance(d).astype(np.float64)
        reflectance = np.zeros((*d.shape[:-1], 3), np.float32)
        refl_dir = np.zeros(d.shape, np.float32)
        rig_mask = np.zeros(d.shape[:-1], bool)
        depth = np.zeros(d.shape[:-1], np.float32)
        if np.any(hit):
            th = t[hit]
            dh = d[hit]
            ph = o[hit] + th[:, None] * dh
            n = ph / a
            cos_i = -np.einsum("...i,...i->...", dh, n)
            r = dh + 2.0 * cos_i[:, None] * n
            r /= np.linalg.norm(r, axis=-1, keepdims=True)
            f = _lookup(self._fresnel, cos_i) if self.fresnel else np.ones((th.size, 3))
            diffuse = np.zeros((th.size, 3))
            for m, q, cl, wd in zip(
                self._scratch_normal,
                self._scratch_centre,
                self._scratch_cos_len,
                self._scratch_width,
                strict=True,
            ):
                on = (np.abs(n @ m) < wd) & (n @ q > cl)
                f[on] *= 0.4
                diffuse[on] = 0.3 * self.ambient
            env_r = self.env.radiance(r).astype(np.float64)
            if self.rig_visible:
                t_rig, rig_rad = self._trace_rig(ph, r, camera, pose)
                seen = np.isfinite(t_rig)
                env_r = np.where(seen[:, None], rig_rad, env_r)
                rig_mask[hit] = seen
            radiance[hit] = f * env_r + diffuse
            reflectance[hit] = f
            refl_dir[hit] = r
            depth[hit] = th * (dh @ camera.basis(pose)[2])
        return Shading(
            radiance=radiance.astype(np.float32),
            depth=depth,
            layers={
                "sphere_mask": hit,
                "reflectance": reflectance,
                "reflected_dir": refl_dir,
                "rig_mask": rig_mask,
            },
        )

    def scene_truth(self, camera: PinholeCamera, pose: RigPose, frame_index: int) -> dict:
        """Sphere centre and radius in pixels, blind cone, rig, environment facts."""
        pos = camera.position(pose)
        dist = float(np.linalg.norm(pos))
        centre = camera.project(np.zeros(3), pose)
        a = self.radius
        on_axis = abs(pose.x_mm) < 1e-9 and abs(pose.y_mm) < 1e-9
        env_truth = {}
        if hasattr(self.env, "scene_truth"):
            env_truth = self.env.scene_truth(camera, pose, frame_index)
        return {
            "scene": "ProbeStudio",
            "sphere_radius_mm": a,
            "camera_distance_mm": dist,
            "sphere_centre_px": centre.tolist(),
            # silhouette of a sphere seen on axis: tan(asin(a/d)) * f_px
            "sphere_radius_px": camera.focal_px * a / math.sqrt(max(dist * dist - a * a, 1e-12)),
            "sphere_on_axis": on_axis,
            "blind_cone_half_angle_deg": math.degrees(math.asin(min(1.0, a / dist))),
            "fresnel": self.fresnel,
            "chrome_eta": [[z.real, z.imag] for z in CHROME_ETA],
            "normal_incidence_reflectance": conductor_fresnel(np.array(1.0)).tolist(),
            "scratches": self.scratches,
            "rig_visible": self.rig_visible,
            "environment": env_truth,
        }

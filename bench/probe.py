"""Light probes and panoramas: speed against error, with py360convert in the same run.

    python bench/probe.py            # two 24 MP views -> 4096x2048 lat-long + 6x1024^2 cube + SH9
    python bench/probe.py --quick    # small sizes (CI smoke)

Outline rows: ball centre and radius on chrome balls of 200-1000 px ray traced by an
independent numpy renderer (tests/probe/chrome_ball.py), the edge fit alone against the
default (edge-profile model); then the simulator's 2-view probe at 256x128 with true,
default and edge-fit circles. SH9 rows include analytic outdoor panoramas
(tests/probe/outdoor_sky.py: Perez/Preetham sky, real-size sun, skyline, ground).

Probe rows: ray-traced ProbeStudio views (perspective 200 mm lens at 1 m, Fresnel chrome
ball, visible camera and tripod) of the simulator's sky, unwrapped and filled; error in
log2 stops of luminance against the sky's own radiance (mean over the whole sphere;
inside the camera-reflection zones of the views, their cones of 20 degrees plus every
direction the ray tracer saw the rig in; and elsewhere). Map rows: every conversion
from the same input map (the sky point-sampled at the pixel centres), error against
the sky at the output's pixel centres, with py360convert (the peer, equirect <-> cube
only; called as its docs show, its own map cache warm after the first call) on the same
inputs, and for angular and ball maps, where py360convert has none, a naive per-call
remap (:func:`naive_convert`). Ours and the peer run alternately in one process, so a
load change hits both; the note gives the ratios (goal: >= 5x at equal or lower error).
SH9 rows: error against a brute-force cosine convolution. "first s" is the first call
(cold caches: read plans or coordinate maps computed), "median s" the median of all
runs including it; peak memory is what tracemalloc sees (numpy arrays, OpenCV outputs).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline.panorama import conventions as cv
from pipeline.panorama import convert, irradiance_map, sh9_coefficients
from pipeline.panorama.irradiance import brute_force_irradiance
from pipeline.probe import ProbeView, unwrap_probe


def measure(fn, repeat, *, cold=None):
    """(result, median seconds of ``repeat`` timed runs, peak MB of one traced run).

    Timed runs are not traced (tracemalloc slows allocations); one more run measures
    memory. ``cold`` (a list) receives the first run's time, before any cache is warm.
    """
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    if cold is not None:
        cold.append(times[0])
    tracemalloc.start()
    fn()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return out, statistics.median(times), peak / 2**20


def measure_pair(fa, fb, repeat, *extra):
    """:func:`measure` of two functions, their timed runs alternating (a, b, a, b, ...).

    Returns ``((out_a, out_b), (median_a, median_b), (first_a, first_b), (mb_a, mb_b))``;
    the first runs (cold caches) are ``a`` then ``b`` and count in the medians. Functions
    in ``extra`` join the alternation (a, b, e1, e2, a, ...); their medians follow as a
    fifth item.
    """
    fns = (fa, fb, *extra)
    times = tuple([] for _ in fns)
    outs = [None, None]
    for _ in range(repeat):
        for k, fn in enumerate(fns):
            t0 = time.perf_counter()
            out = fn()
            times[k].append(time.perf_counter() - t0)
            if k < 2:
                outs[k] = out
    peaks = []
    for fn in (fa, fb):
        tracemalloc.start()
        fn()
        peaks.append(tracemalloc.get_traced_memory()[1] / 2**20)
        tracemalloc.stop()
    result = (
        tuple(outs),
        tuple(statistics.median(t) for t in times[:2]),
        (times[0][0], times[1][0]),
        tuple(peaks),
    )
    if extra:
        return (*result, tuple(statistics.median(t) for t in times[2:]))
    return result


def remap_floor(image, src, dst, size):
    """What one conversion cannot beat while it is one :func:`cv2.remap`: two timed parts.

    ``remap`` is the bilinear read alone, through the conversion's own cached map (hdrig's
    read plan), into an output buffer whose pages are already mapped; ``pages`` is the
    first touch of a fresh output array of the same size (what every call that returns a
    new array pays, the peer's included). Their sum is the fastest this design runs.
    """
    import cv2

    from pipeline.panorama.resample import SourceMap, _plan_for

    source = SourceMap(image, src, levels=1)
    plan, _ = _plan_for(source, dst, size, "bilinear")
    mapping, base = plan[0][2].mapping, source.base(0)
    buf = np.zeros((*mapping.shape[:2], source.channels), np.float32)

    def remap():
        cv2.remap(base, mapping, None, cv2.INTER_LINEAR, dst=buf, borderMode=cv2.BORDER_REPLICATE)

    def pages():
        np.empty(buf.shape, np.float32).reshape(-1)[::1024] = 0.0  # one write per 4 KiB

    return remap, pages


def naive_convert(image, src, dst, size):
    """The textbook conversion, the baseline where py360convert has no angular or ball maps.

    Per call: the directions of every target pixel (:func:`conventions.map_directions`),
    their source pixel coordinates, one :func:`cv2.remap` with float maps and the edge
    replicated (no seam padding, no cache, no area filter); pixels outside a disc are 0.
    """
    import cv2

    d, valid = cv.map_directions(dst, size)
    if src == "latlong":
        col, row = cv.dir_to_latlong_px(d, image.shape[1], image.shape[0])
    else:
        col, row = cv.dir_to_disc_px(d, image.shape[0], src)
    out = cv2.remap(
        image,
        col.astype(np.float32),
        row.astype(np.float32),
        interpolation=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    out[~valid] = 0.0
    return out


def stops(est, truth):
    a = np.maximum(np.asarray(est, np.float64).mean(-1), 1e-9)
    b = np.maximum(np.asarray(truth, np.float64).mean(-1), 1e-9)
    return np.abs(np.log2(a / b))


# ----------------------------------------------------------------------------- probe
def render_views(width, height, azimuths, cache=None):
    from simulators.optics import PinholeCamera
    from simulators.scenes import ProbeStudio, SkyEnvironment
    from simulators.world import RigPose

    env = SkyEnvironment(sun_elevation_deg=35, sun_azimuth_deg=120, seed=0)
    studio = ProbeStudio(env)
    cam = PinholeCamera(width, height, focal_length_mm=200.0, distance_mm=1000.0)
    views = []
    for az in azimuths:
        path = None if cache is None else Path(cache) / f"probe_{width}x{height}_{az:g}.npz"
        if path is not None and path.is_file():
            z = np.load(path)
            views.append((z["radiance"], az, cam.focal_px, z["rig_dirs"]))
            continue
        r = studio.render(cam, RigPose(azimuth_deg=az))
        rig = r.layers["rig_mask"] & r.layers["sphere_mask"]
        views.append((r.radiance, az, cam.focal_px, r.layers["reflected_dir"][rig]))
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            np.savez(path, radiance=r.radiance, rig_dirs=views[-1][3])
        del r
    return env, views


def camera_zones(size, views):
    import cv2

    w, h = size
    d = cv.latlong_directions(w, h).astype(np.float64)
    zone = np.zeros((h, w), bool)
    for _, az, _, rig_dirs in views[:2]:
        axis = cv.rotation_y(az) @ np.array([0.0, 0.0, 1.0])
        zone |= np.degrees(np.arccos(np.clip(d @ axis, -1, 1))) < 20.0
        col, row = cv.dir_to_latlong_px(rig_dirs.astype(np.float64), w, h)
        m = np.zeros((h, w), np.uint8)
        m[
            np.clip(np.round(row).astype(int), 0, h - 1),
            np.clip(np.round(col).astype(int), 0, w - 1),
        ] = 1
        zone |= cv2.dilate(m, np.ones((3, 3), np.uint8)) > 0
    return zone


def probe_rows(args, rows):
    vw, vh = (6000, 4000) if not args.quick else (480, 320)
    size = (4096, 2048) if not args.quick else (512, 256)
    face = 1024 if not args.quick else 128
    t0 = time.perf_counter()
    env, views = render_views(vw, vh, (0.0, 90.0, 92.0), args.cache)
    print(f"(rendered 3 views of {vw}x{vh} in {time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    truth = env.latlong(*size)
    zone = camera_zones(size, views)

    def err_cols(est):
        e = stops(est, truth)
        return f"{e.mean():.4f} / {e[zone].mean():.4f} / {e[~zone].mean():.4f}"

    pv = [ProbeView(img, az, focal_px=f) for img, az, f, _ in views]
    repeat = 1 if not args.quick else 3

    def full_pipeline():
        res = unwrap_probe([pv[0], pv[1]], size=size)
        cube = convert(res.radiance, "latlong", "cube", face)
        sh = sh9_coefficients(res.radiance)
        return res, cube, sh

    (res, _, _), t, mem = measure(full_pipeline, repeat)
    rows.append(
        (
            "hdrig probe: 2 views -> lat-long + cube + SH9",
            f"{vw}x{vh} x2 -> {size[0]}x{size[1]}, 6x{face}^2",
            t,
            mem,
            err_cols(res.radiance),
            f"az {res.report['views'][1]['azimuth_deg']:.2f} (true 90)",
        )
    )
    off = [pv[0], ProbeView(pv[2].image, 90.0, focal_px=pv[2].focal_px)]
    res2, t2, mem2 = measure(lambda: unwrap_probe(off, size=size), 1)
    rows.append(
        (
            "hdrig probe: 2nd view off by 2 deg (refined)",
            f"{vw}x{vh} x2 -> {size[0]}x{size[1]}",
            t2,
            mem2,
            err_cols(res2.radiance),
            f"az {res2.report['views'][1]['azimuth_deg']:.2f} (true 92)",
        )
    )
    res3, t3, mem3 = measure(lambda: unwrap_probe(off, size=size, refine_rotation=False), 1)
    rows.append(
        (
            "  same, refinement off",
            f"{vw}x{vh} x2 -> {size[0]}x{size[1]}",
            t3,
            mem3,
            err_cols(res3.radiance),
            "az 90 as given",
        )
    )
    res4, t4, mem4 = measure(lambda: unwrap_probe([pv[0]], size=size, model="orthographic"), 1)
    rows.append(
        (
            "baseline: 1 view, orthographic, no fill",
            f"{vw}x{vh} -> {size[0]}x{size[1]}",
            t4,
            mem4,
            err_cols(res4.radiance),
            "classic single-ball unwrap",
        )
    )
    # each single view's own bad zones
    for k in (0, 1):
        single = unwrap_probe([pv[k]], size=size)
        e = stops(single.radiance, truth)
        d = cv.latlong_directions(*size).astype(np.float64)
        axis = cv.rotation_y(views[k][1]) @ np.array([0.0, 0.0, 1.0])
        th = np.degrees(np.arccos(np.clip(d @ axis, -1, 1)))
        cz = camera_zones(size, [views[k]])
        rz = th > 150.0
        rows.append(
            (
                f"  single view {k} (az {views[k][1]:g}) zones",
                f"{size[0]}x{size[1]}",
                float("nan"),
                float("nan"),
                f"cam {e[cz].mean():.4f} / rim {e[rz].mean():.4f} / "
                f"rest {e[~(cz | rz)].mean():.4f}",
                "its own bad zones",
            )
        )


# ----------------------------------------------------------------------------- outline
def outline_rows(args, rows):
    """Ball centre and radius on chrome balls ray traced by an independent renderer.

    ``tests.probe.chrome_ball`` (numpy, no simulator or pipeline code): Fresnel chrome
    (its rim reflects the backdrop) or a constant 0.6, box-filtered pixels, optionally a
    lens blur before the pixels integrate and pixel noise. "edge fit" is steps 1-4 of
    :mod:`pipeline.probe.sphere` alone (the outline before the edge-profile model).
    """
    import math

    from pipeline.probe import SphereFit, find_sphere
    from pipeline.probe.sphere import refine_sphere
    from tests.probe.chrome_ball import (
        ChromeBall,
        outdoor_environment,
        studio_environment,
        textured_backdrop,
    )

    cases = [
        (200, 8.0, studio_environment, {}, {}),
        (400, None, outdoor_environment, {}, {}),
        (1000, 8.0, outdoor_environment, {}, {}),
        (1000, None, studio_environment, {}, {}),
        (300, 12.0, studio_environment, {"eta": None}, {}),
        (200, 8.0, studio_environment, {}, {"blur_px": 0.5, "noise": 0.003, "rim_ss": 6}),
        (200, 8.0, studio_environment, {}, {"blur_px": 0.5, "noise": 0.01, "rim_ss": 6}),
        (400, 20.0, outdoor_environment, {"backdrop": textured_backdrop}, {}),
    ]
    if args.quick:
        cases = cases[:1] + cases[4:6]
    for diam, dist, env, ball_kw, render_kw in cases:
        r = diam / 2
        w, h = int(diam * 1.25) + 11, int(diam * 1.15) + 7
        c = (w / 2 + 0.37, h / 2 - 0.21) if dist else (w * 0.47 + 0.13, h * 0.52 + 0.41)
        ball = ChromeBall(w, h, r, c, distance=dist, environment=env, **ball_kw)
        kw = {"ss": 1, "rim_ss": 8, "rim_px": 5.0, **render_kw}
        img = ball.render(**kw)
        fit, t_new, _ = measure(lambda i=img: find_sphere(i), 1)
        edge = refine_sphere(img, fit.cx, fit.cy, fit.radius, outline=False)
        what = [
            "pinhole" if dist else "orthographic",
            env.__name__.split("_")[0],
            "textured backdrop" if "backdrop" in ball_kw else "",
            "constant 0.6" if "eta" in ball_kw else "Fresnel chrome",
            f"blur {render_kw['blur_px']} px, noise {render_kw['noise']:.1%}" if render_kw else "",
        ]
        label = ", ".join(x for x in what if x)
        for name, f in (("edge fit (steps 1-4)", edge), ("find_sphere (default)", fit)):
            dc = math.hypot(f.cx - c[0], f.cy - c[1])
            dr = f.radius - r
            ok = "met" if dc <= 0.1 and abs(dr) <= 0.1 else "missed"
            rows.append(
                (
                    f"  {name}: {label}",
                    f"{diam} px ball",
                    t_new if f is fit else float("nan"),
                    float("nan"),
                    f"centre {dc:.3f} px, radius {dr:+.3f} px",
                    f"0.1 px goal {ok}" + (f", blur {f.blur_px:.2f} px found" if f is fit else ""),
                )
            )
    # the simulator's probe views (textured ground at the lower rim), 256x128 probe error
    from tests.probe.simprobe import render_view, stops_error, truth_latlong

    size = (256, 128)
    truth = truth_latlong(size)
    views = [render_view(0.0), render_view(90.0)]
    fits = {
        "true circles": [SphereFit(*v.truth["sphere_centre_px"], v.truth["sphere_radius_px"])
                         for v in views],
        "find_sphere (default)": [None, None],
        "edge fit (steps 1-4)": [],
    }  # fmt: skip
    for v in views:
        f = find_sphere(v.image)
        fits["edge fit (steps 1-4)"].append(
            refine_sphere(v.image, f.cx, f.cy, f.radius, outline=False)
        )
    for name, fs in fits.items():
        pv = [ProbeView(v.image, v.azimuth_deg, fit=f, focal_px=v.focal_px)
              for v, f in zip(views, fs, strict=True)]  # fmt: skip
        e = stops_error(unwrap_probe(pv, size=size).radiance, truth)
        rows.append(
            (
                f"  sim probe 2 views, {name}",
                "320x240 x2 -> 256x128",
                float("nan"),
                float("nan"),
                f"mean {e.mean():.4f} p95 {np.percentile(e, 95):.4f}",
                "stops vs the sky",
            )
        )


# ----------------------------------------------------------------------------- maps
# py360convert's faces (list order F R B L U D, seen from inside): centre, right, down
_PY_FACES = (
    ((0, 0, -1), (1, 0, 0), (0, -1, 0)),
    ((1, 0, 0), (0, 0, 1), (0, -1, 0)),
    ((0, 0, 1), (-1, 0, 0), (0, -1, 0)),
    ((-1, 0, 0), (0, 0, -1), (0, -1, 0)),
    ((0, 1, 0), (1, 0, 0), (0, 0, -1)),
    ((0, -1, 0), (1, 0, 0), (0, 0, 1)),
)


def py360_face_dirs(n):
    """World directions of py360convert's face texels: a grid from edge to edge
    (``linspace(-0.5, 0.5, n)``, its utils.xyzcube), not texel centres."""
    a = np.linspace(-0.5, 0.5, n)
    out = []
    for c, right, down in _PY_FACES:
        d = (
            0.5 * np.array(c)
            + a[None, :, None] * np.array(right)
            + a[:, None, None] * np.array(down)
        )
        out.append(d / np.linalg.norm(d, axis=-1, keepdims=True))
    return out


def py360_latlong_dirs(w, h):
    """World directions of py360convert's c2e output pixels (``linspace(-pi, pi, w)``
    and ``linspace(pi/2, -pi/2, h)``, its utils.equirect_uvgrid: edge to edge)."""
    u = np.linspace(-np.pi, np.pi, w)
    v = np.linspace(np.pi / 2, -np.pi / 2, h)
    uu, vv = np.meshgrid(0.5 + u / (2 * np.pi), 0.5 - v / np.pi)
    return cv.latlong_uv_to_dir(uu, vv)


def map_rows(args, rows):
    import py360convert

    from simulators.scenes import SkyEnvironment

    env = SkyEnvironment(sun_elevation_deg=35, sun_azimuth_deg=120, seed=0)
    H = 2048 if not args.quick else 256
    n = 1024 if not args.quick else 128
    disc = 2048 if not args.quick else 256
    repeat = 5 if args.quick else 9
    src_ll = env.latlong(2 * H, H)
    src_cube = env.radiance(cv.cube_directions(n).astype(np.float64))
    # each tool is fed and judged in its own pixel convention: check py360convert's
    probe = py360convert.e2c(
        cv.latlong_directions(512, 256), face_w=8, mode="bilinear", cube_format="list"
    )
    for got, want in zip(probe, py360_face_dirs(8), strict=True):
        assert np.abs(got / np.linalg.norm(got, axis=-1, keepdims=True) - want).max() < 0.01

    truth_cube = src_cube
    truth_ll = src_ll
    truth_py_faces = [env.radiance(d) for d in py360_face_dirs(n)]
    truth_py_ll = env.radiance(py360_latlong_dirs(2 * H, H))

    def pair(label, size, ours_fn, peer_fn, e_ours, e_peer, peer_label, peer_note=None,
             floor=None, goal=5.0):  # fmt: skip
        """Ours and the peer on the same input, alternating so load drifts hit both.

        ``floor`` (from :func:`remap_floor`) joins the alternation; its rows show what
        the goal leaves for the remap against what one remap and fresh pages cost.
        """
        timed = measure_pair(ours_fn, peer_fn, repeat, *(floor or ()))
        (o, p), (to, tp), (fo, fp), (mo, mp) = timed[:4]
        eo, ep = e_ours(o), e_peer(p)
        verdict = "met" if tp / to >= goal and eo <= ep else "missed"
        rows.append(
            (
                label,
                size,
                fo,
                to,
                mo,
                f"{eo:.5f}",
                f"repeat {tp / to:.1f}x, first {fp / fo:.1f}x, "
                f"error {'<=' if eo <= ep else '>'} peer: {goal:g}x goal {verdict}",
            )
        )
        note = peer_note or "peer (its map cache warm)"
        rows.append((peer_label, size, fp, tp, mp, f"{ep:.5f}", note))
        if floor:
            t_remap, t_pages = timed[4]
            budget = tp / 5.0
            rows.append(("  cv2.remap alone (cached map, output mapped)", size, float("nan"),
                         t_remap, float("nan"), "-", "the read, nothing else"))  # fmt: skip
            rows.append(("  + first touch of a fresh output", size, float("nan"), t_pages,
                         float("nan"), "-",
                         f"sum {1e3 * (t_remap + t_pages):.1f} ms against the 5x budget "
                         f"{1e3 * budget:.1f} ms (peer / 5)"))  # fmt: skip

    pair(
        "hdrig latlong->cube",
        f"{2 * H}x{H} -> 6x{n}^2",
        lambda: convert(src_ll, "latlong", "cube", n, filter="bilinear"),
        lambda: py360convert.e2c(src_ll, face_w=n, mode="bilinear", cube_format="list"),
        lambda out: stops(out, truth_cube).mean(),
        lambda out: np.mean([stops(p, t).mean() for p, t in zip(out, truth_py_faces, strict=True)]),
        "py360convert e2c",
        floor=remap_floor(src_ll, "latlong", "cube", n),
    )
    py_in = truth_py_faces
    pair(
        "hdrig cube->latlong",
        f"6x{n}^2 -> {2 * H}x{H}",
        lambda: convert(src_cube, "cube", "latlong", (2 * H, H), filter="bilinear"),
        lambda: py360convert.c2e(py_in, H, 2 * H, mode="bilinear", cube_format="list"),
        lambda out: stops(out, truth_ll).mean(),
        lambda out: stops(out, truth_py_ll).mean(),
        "py360convert c2e",
        floor=remap_floor(src_cube, "cube", "latlong", (2 * H, H)),
    )
    # the defaults a user gets (area filter: mip levels where a target pixel spans more
    # than sqrt(2) source texels) against the same peer calls
    pair(
        "hdrig cube->latlong, default (area)",
        f"6x{n}^2 -> {2 * H}x{H}",
        lambda: convert(src_cube, "cube", "latlong", (2 * H, H)),
        lambda: py360convert.c2e(py_in, H, 2 * H, mode="bilinear", cube_format="list"),
        lambda out: stops(out, truth_ll).mean(),
        lambda out: stops(out, truth_py_ll).mean(),
        "py360convert c2e",
        goal=2.0,
    )
    pair(
        "hdrig latlong->cube, default (area)",
        f"{2 * H}x{H} -> 6x{n}^2",
        lambda: convert(src_ll, "latlong", "cube", n),
        lambda: py360convert.e2c(src_ll, face_w=n, mode="bilinear", cube_format="list"),
        lambda out: stops(out, truth_cube).mean(),
        lambda out: np.mean([stops(p, t).mean() for p, t in zip(out, truth_py_faces, strict=True)]),
        "py360convert e2c",
        goal=2.0,
    )
    for dst in ("angular", "ball"):
        d, valid = cv.map_directions(dst, disc)
        truth = env.radiance(d.astype(np.float64))
        keep = valid & (d[..., 2] > -0.98)
        pair(
            f"hdrig latlong->{dst}",
            f"{2 * H}x{H} -> {disc}^2",
            lambda dst=dst: convert(src_ll, "latlong", dst, disc, filter="bilinear"),
            lambda dst=dst: naive_convert(src_ll, "latlong", dst, disc),
            lambda out, t=truth, k=keep: stops(out[k], t[k]).mean(),
            lambda out, t=truth, k=keep: stops(out[k], t[k]).mean(),
            f"naive latlong->{dst}",
            "naive remap, no cache (no py360convert peer)",
        )
        src_d = convert(src_ll, "latlong", dst, disc, filter="bilinear")
        dd = cv.latlong_directions(2 * H, H)
        ok = dd[..., 2] > -0.7  # away from the disc's rim point (-Z)
        pair(
            f"hdrig {dst}->latlong",
            f"{disc}^2 -> {2 * H}x{H}",
            lambda s=src_d, dst=dst: convert(s, dst, "latlong", (2 * H, H), filter="bilinear"),
            lambda s=src_d, dst=dst: naive_convert(s, dst, "latlong", (2 * H, H)),
            lambda out, ok=ok: stops(out[ok], truth_ll[ok]).mean(),
            lambda out, ok=ok: stops(out[ok], truth_ll[ok]).mean(),
            f"naive {dst}->latlong",
            "naive remap, no cache; z > -0.7",
        )
    shrink, t_s, m_s = measure(
        lambda: convert(src_ll, "latlong", "cube", n // 8, filter="area"), repeat
    )
    rows.append(
        (
            "hdrig latlong->cube, area filter (8x shrink)",
            f"{2 * H}x{H} -> 6x{n // 8}^2",
            t_s,
            m_s,
            f"{stops(shrink, env.radiance(cv.cube_directions(n // 8, np.float64))).mean():.5f}",
            "vs point truth",
        )
    )

    # SH9 irradiance
    normals = cv.latlong_directions(64, 32, dtype=np.float64)
    ref = brute_force_irradiance(src_ll, normals, max_source=128)
    for method in ("sh9", "sh9-lights"):
        est, t_i, m_i = measure(
            lambda m=method: irradiance_map(src_ll, size=(64, 32), method=m), repeat
        )
        rel = np.abs(est - ref) / ref
        rows.append(
            (
                f"hdrig irradiance {method}",
                f"{2 * H}x{H} -> 64x32",
                t_i,
                m_i,
                f"mean {rel.mean():.4f} max {rel.max():.4f}",
                "vs brute force",
            )
        )
    room = _room(512)
    ref_r = brute_force_irradiance(room, normals, max_source=128)
    for method in ("sh9", "sh9-lights"):
        est = irradiance_map(room, size=(64, 32), method=method)
        rel = np.abs(est - ref_r) / ref_r
        rows.append(
            (
                f"  {method} on a lamp-lit room map",
                "512x256 -> 64x32",
                float("nan"),
                float("nan"),
                f"mean {rel.mean():.4f} max {rel.max():.4f}",
                "vs brute force",
            )
        )
    # analytic outdoor panoramas (Perez/Preetham sky, real-size sun, skyline, ground; no
    # simulator code), 128x64 irradiance as the issue measured it
    from tests.probe.outdoor_sky import OutdoorSky

    # --quick: one sky, a 32x16 output and a coarser reference (a smoke run, not a figure)
    out_w = 128 if not args.quick else 32
    n_out = cv.latlong_directions(out_w, out_w // 2, dtype=np.float64)
    sky_w = 1024 if not args.quick else 256
    ref_rows = 256 if not args.quick else 64
    skies = (
        ("sun 40 deg over grass", {"sun_elevation_deg": 40.0}),
        ("sun 15 deg over dark ground",
         {"sun_elevation_deg": 15.0, "turbidity": 3.0, "ground_albedo": (0.03, 0.1)}),
        ("sun 60 deg over asphalt",
         {"sun_elevation_deg": 60.0, "turbidity": 2.0, "ground_albedo": (0.02, 0.08)}),
    )  # fmt: skip
    for label, kw in skies[:1] if args.quick else skies:
        outdoor = OutdoorSky(sun_azimuth_deg=130.0, **kw).latlong(sky_w, sky_w // 2)
        ref_o, t_ref, _ = measure(
            lambda o=outdoor: brute_force_irradiance(o, n_out, max_source=ref_rows), 1
        )
        for method in ("sh9", "sh9-lights"):
            est, t_o, m_o = measure(
                lambda m=method, o=outdoor: irradiance_map(o, size=(out_w, out_w // 2), method=m),
                3 if not args.quick else 1,
            )
            rel = np.abs(est - ref_o) / ref_o
            rows.append(
                (
                    f"  {method}, outdoor: {label}",
                    f"{sky_w}x{sky_w // 2} -> {out_w}x{out_w // 2}",
                    t_o,
                    m_o,
                    f"mean {rel.mean():.4f} max {rel.max():.4f}",
                    f"vs brute force ({t_ref:.2f} s, {ref_rows} rows)",
                )
            )
    ones = np.ones((H, 2 * H, 3), np.float32)
    furnace = irradiance_map(ones, size=(64, 32))
    rows.append(
        (
            "white furnace (sh9-lights, the default)",
            f"{2 * H}x{H}",
            float("nan"),
            float("nan"),
            f"max |E - pi| {np.abs(furnace - np.pi).max():.2e}",
            "constant 1 -> pi",
        )
    )


def _room(width):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from tests.probe.simprobe import room_latlong

    return room_latlong(width)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes (CI smoke test)")
    ap.add_argument("--only", choices=("probe", "maps", "outline"), help="run one part")
    ap.add_argument("--cache", help="directory to keep the rendered views in (reruns skip them)")
    args = ap.parse_args(argv)
    rows = []
    if args.only in (None, "outline"):
        outline_rows(args, rows)
    if args.only in (None, "maps"):
        map_rows(args, rows)
    if args.only in (None, "probe"):
        probe_rows(args, rows)
    head = ("method", "size", "first s", "median s", "peak MB", "error (stops | rel)", "note")
    rows = [r if len(r) == 7 else (*r[:2], float("nan"), *r[2:]) for r in rows]

    def num(x, fmt):
        return "-" if x != x else format(x, fmt)

    table = [head] + [
        (m, s, num(t1, ".3f"), num(t, ".3f"), num(mb, ".0f"), e, note)
        for m, s, t1, t, mb, e, note in rows
    ]
    widths = [max(len(str(r[i])) for r in table) for i in range(len(head))]
    for k, r in enumerate(table):
        print(" | ".join(str(c).ljust(w) for c, w in zip(r, widths, strict=True)))
        if k == 0:
            print("-+-".join("-" * w for w in widths))
    print("probe error columns: whole sphere / camera-reflection zones / rest (log2 stops)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

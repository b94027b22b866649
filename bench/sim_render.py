"""Render speed of the simulated world, per megapixel, for every scene type.

One table: each stage (scene render, sensor exposure, DNG/JPEG encoding, in-camera
develop, and the peer LibRaw develop of the same DNG through rawpy) at each size,
median wall time of the runs, seconds per megapixel, peak traced memory, and an error
against the scene's ground truth:

- sky: dynamic range of the rendered frame (max / min radiance, must be >= 1e6);
- probe: sphere silhouette radius from the mask against the truth radius, px;
- lightfield: max |depth - plane depth| over the frame, mm (0 = exact);
- wedge: stops spanned by the rendered patches;
- moving / shake: displacement of the object / image against truth, px;
- expose: photon-transfer variance against the model at mid signal, %;
- dng: pixels rawpy decodes differently from the mosaic written;
- develop (ours, LibRaw): mean |8-bit difference| against the other develop.

Usage: ``python bench/sim_render.py [--quick] [--sizes 1,6,24] [--runs 3]``. Quote the
ratios (s/MP between scenes, ours against LibRaw), not the absolute times: the machine
is shared.
"""

from __future__ import annotations

import argparse
import io
import math
import statistics
import time
import tracemalloc

import numpy as np

from simulators.dng import encode_dng
from simulators.frames import ExposureSettings
from simulators.jpeg import encode_jpeg
from simulators.optics import PinholeCamera
from simulators.scenes import LightFieldScene, Moving, ProbeStudio, Shake, SkyEnvironment, Wedge
from simulators.sensor import Sensor, frame_rng


def timed(fn, runs):
    """Median wall time, peak traced memory (MB) and the last result of ``fn()``."""
    times = []
    peak = 0.0
    out = None
    for _ in range(runs):
        tracemalloc.start()
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
        peak = max(peak, tracemalloc.get_traced_memory()[1] / 1e6)
        tracemalloc.stop()
    return statistics.median(times), peak, out


def size_of(mp: float) -> tuple[int, int]:
    w = round(math.sqrt(mp * 1e6 * 1.5) / 2) * 2
    return w, round(w / 1.5 / 2) * 2


def scene_errors(name, scene, render, cam):
    if name == "sky":
        g = render.radiance[..., 1]
        return f"DR {g.max() / g.min():.2e}:1"
    if name.startswith("probe"):
        r_meas = math.sqrt(render.layers["sphere_mask"].sum() / math.pi)
        return f"radius {r_meas - render.truth['sphere_radius_px']:+.3f} px"
    if name == "lightfield":
        depths = np.array([p["depth_mm"] for p in render.truth["planes"]])
        err = np.abs(render.depth - depths[render.layers["plane_id"]]).max()
        return f"depth {err:.1e} mm"
    if name == "wedge":
        return f"{math.log2(render.radiance.max() / render.radiance.min()):.1f} stops"
    if name == "moving":
        m = render.layers["object_mask"]
        yy, xx = np.nonzero(m)
        cx, cy = render.truth["moving"]["centre_px"]
        return f"centre {math.hypot(xx.mean() + 0.5 - cx, yy.mean() + 0.5 - cy):.3f} px"
    if name == "shake":
        m = render.layers["sphere_mask"]
        yy, xx = np.nonzero(m)
        cx, cy = render.truth["sphere_centre_px"]
        return f"centre {math.hypot(xx.mean() + 0.5 - cx, yy.mean() + 0.5 - cy):.3f} px"
    return ""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny frames, one run (smoke test)")
    ap.add_argument("--sizes", default=None, help="megapixels, comma separated (default 1,6)")
    ap.add_argument("--runs", type=int, default=None)
    args = ap.parse_args()
    sizes = [0.05] if args.quick else [float(s) for s in (args.sizes or "1,6").split(",")]
    runs = args.runs or (1 if args.quick else 3)

    sky = SkyEnvironment(seed=1, sun_azimuth_deg=0)
    _ = sky.table  # built once (about a second), not part of any render
    scenes = {
        "sky": sky,
        "probe": ProbeStudio(sky, 50.0),
        "probe scratched": ProbeStudio(sky, 50.0, scratches=0.2),
        "lightfield": LightFieldScene(),
        "wedge": Wedge(24),
        "moving": Moving(sky),
        "shake": Shake(ProbeStudio(sky, 50.0, rig_visible=False), 0.5, seed=2),
    }
    sensor = Sensor()
    settings = ExposureSettings(1 / 250, 8.0, 100)
    rows = []
    for mp in sizes:
        w, h = size_of(mp)
        mpx = w * h / 1e6
        for name, scene in scenes.items():
            cam = scene.default_camera(w, h)
            if name == "sky":
                cam = PinholeCamera(w, h, focal_length_mm=12.0)
            t, peak, render = timed(lambda s=scene, c=cam: s.render(c, frame_index=1), runs)
            rows.append(
                (
                    f"render {name}",
                    f"{w}x{h}",
                    t,
                    t / mpx,
                    peak,
                    scene_errors(name, scene, render, cam),
                )
            )
        render = scenes["sky"].render(PinholeCamera(w, h, focal_length_mm=12.0))
        cam_rgb = sensor.to_camera_rgb(render.radiance)
        t, peak, raw = timed(lambda c=cam_rgb: sensor.expose(c, settings, frame_rng(0, 0)), runs)
        # photon transfer at mid signal on a flat field of the same size
        g = sensor.dn_per_radiance_second(8.0, 100)
        level = 4000.0
        flat = np.full((h, w, 3), level / (g * settings.exposure_time_s), np.float32)
        a = sensor.expose(flat, settings, frame_rng(1, 0)).astype(float)
        b = sensor.expose(flat, settings, frame_rng(1, 1)).astype(float)
        var = np.var(a - b) / 2
        model = float(sensor.noise_variance_dn(level, 100))
        rows.append(
            ("sensor expose", f"{w}x{h}", t, t / mpx, peak, f"PTC {100 * (var / model - 1):+.2f} %")
        )
        t, peak, dng = timed(lambda r=raw: encode_dng(r, sensor.model, settings), runs)

        import rawpy

        with rawpy.imread(io.BytesIO(dng)) as rp:
            bad = int(np.count_nonzero(rp.raw_image_visible != raw))
        rows.append(("DNG encode (tifffile)", f"{w}x{h}", t, t / mpx, peak, f"{bad} px differ"))
        t, peak, rgb8 = timed(lambda r=raw: sensor.develop(r, "srgb"), runs)

        def libraw(data=dng):
            with rawpy.imread(io.BytesIO(data)) as rp:
                return rp.postprocess(
                    use_camera_wb=True,
                    no_auto_bright=True,
                    output_bps=8,
                    gamma=(2.4, 12.92),
                    demosaic_algorithm=rawpy.DemosaicAlgorithm.LINEAR,
                    user_flip=0,
                    highlight_mode=rawpy.HighlightMode.Clip,
                    adjust_maximum_thr=0.0,
                )

        t2, peak2, peer = timed(libraw, runs)
        hh, ww = min(peer.shape[0], h), min(peer.shape[1], w)
        diff = np.abs(peer[:hh, :ww].astype(float) - rgb8[:hh, :ww].astype(float)).mean()
        rows.append(
            ("develop sRGB (ours)", f"{w}x{h}", t, t / mpx, peak, f"{diff:.2f} codes vs LibRaw")
        )
        rows.append(
            (
                "develop sRGB (LibRaw/rawpy)",
                f"{w}x{h}",
                t2,
                t2 / mpx,
                peak2,
                f"{diff:.2f} codes vs ours",
            )
        )
        t, peak, _ = timed(
            lambda im=rgb8: encode_jpeg(im, settings, make="hdrig", model="sim", quality=95), runs
        )
        rows.append(("JPEG encode + EXIF", f"{w}x{h}", t, t / mpx, peak, ""))

    head = ("method", "size", "median s", "s/MP", "peak MB", "error vs truth")
    table = [head] + [(m, s, f"{t:.3f}", f"{r:.3f}", f"{p:.0f}", e) for m, s, t, r, p, e in rows]
    widths = [max(len(str(r[i])) for r in table) for i in range(len(head))]
    for k, r in enumerate(table):
        print("  ".join(str(c).ljust(wd) for c, wd in zip(r, widths, strict=True)))
        if k == 0:
            print("  ".join("-" * wd for wd in widths))


if __name__ == "__main__":
    main()

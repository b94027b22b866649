"""Scene-metered brackets against fixed 2-EV brackets, on wedges of 8, 14 and 20 stops.

Each scene is a :class:`simulators.scenes.Wedge` (neutral patches ``L_max 2^-k``,
``k = 0 .. S``: exactly ``S`` stops of truth). It is shot through the real stack: the
simulated camera on its simulated USB bus, the real PTP driver, the session runner with
the ``bracket`` plan and ``--bracket auto`` (test shots -> :func:`rig.metering.meter_scene`
-> :func:`rig.exposure.plan_bracket`), frames downloaded, hashed and journaled. Then the
saved DNGs are read back and judged against the simulator's truth:

- ``metered``: the range the metering estimated (journal ``metered`` record), in stops;
- ``times`` / ``shots``: the bracket it chose;
- ``hi ok``: fraction of the truth highlight pixels (the brightest patch) below the raw
  clip level in the shortest frame (goal >= 0.99);
- ``shadow SNR``: SNR of the truth shadow pixels (the darkest patch, green CFA sites)
  in the best frame, measured on the raw data as mean(raw - black) / std(raw), and in
  brackets the sensor model's ``e / sqrt(e + sigma_r^2)`` from the truth radiance
  (Hasinoff et al. 2010, eq. 3); goal >= the target (default 10), measured within 10 %;
- ``fixed2 same`` : plan_bracket's ``fixed_2ev_count``, a 2-EV ladder from the same
  first time until the shadows reach the same SNR;
- ``fixed2 span``: the photographer's 2-EV bracket spanning the scene range,
  ``ceil(S / 2) + 1`` frames (shortest puts the highlight at the clip, longest puts the
  shadow there).

Goal (issue 5): the chosen bracket covers the range (both checks pass) with fewer shots
than a fixed 2-EV bracket. The row is ``met`` when it uses fewer shots than the
photographer's bracket and no more than the same-SNR ladder: a scene just over one
frame's range (``log2(c W / e*(T))`` = 7.97 stops here, at SNR 10) needs two frames
whatever the spacing, so the ladder ties there, and the table says so.

Times are simulated (clock scale 0): this bench measures exposure choice, not speed,
so its time column is wall seconds of the whole metered session (test shots, renders
and downloads), for scale only.

Run: ``python bench/metering.py [--quick] [--stops 8,14,20] [--snr 10]``.
"""

from __future__ import annotations

import argparse
import math
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from rig.camera_url import open_camera
from rig.devices import SIM_FORMATS, PtpCamera
from rig.exposure import format_time
from rig.session import Session, start
from simulators.camera_source import WorldFrameSource
from simulators.clock import Clock
from simulators.ptp import SimulatedCamera
from simulators.scenes import Wedge
from simulators.world import RigPose, World

#: fraction of the truth highlight pixels that must stay below the raw clip
HIGHLIGHT_GOAL = 0.99
#: measured shadow SNR may fall this far below the target (noise of the estimate)
SNR_TOLERANCE = 0.9


def sim_camera(scene: Any, width: int, height: int, seed: int) -> tuple[PtpCamera, Any]:
    """The simulated camera showing ``scene``, opened through the real driver."""
    world = World(scene, clock=Clock(0.0), seed=seed)
    frames = WorldFrameSource(scene, width=width, height=height)
    sim = SimulatedCamera(world=world, frame_source=frames)
    ptp = open_camera("sim:", simulator=sim)
    ptp.set_raw_property(0x5004, SIM_FORMATS["raw+jpeg"])
    camera = PtpCamera(ptp, simulator=sim, link_bytes_per_s=sim.link.bytes_per_s)
    return camera, frames


def read_raw(path: Path) -> np.ndarray:
    """The raw mosaic of a DNG (rawpy / LibRaw), uint16 (H, W)."""
    import rawpy

    with rawpy.imread(str(path)) as raw:
        return raw.raw_image_visible.copy()


def judge(
    scene: Wedge, frames: WorldFrameSource, session: Session, target_snr: float
) -> dict[str, Any]:
    """Compare the saved bracket with the simulator's truth (see module docstring)."""
    sensor = frames.sensor
    m = sensor.model
    render = frames.render(scene, RigPose(), 0)
    pid = render.layers["patch_id"]
    cfa = sensor.mosaic(sensor.to_camera_rgb(render.radiance))  # truth radiance per site
    pattern = m.cfa_pattern
    h, w = pid.shape
    green = pattern[np.arange(h)[:, None] % 2, np.arange(w)[None, :] % 2] == 1
    hi_mask = pid == 0
    lo_mask = (pid == scene.stops) & green
    bracket = session.brackets()["here"]
    shortest = bracket[0]
    raw0 = read_raw(shortest.file(".dng"))
    hi_ok = float(np.mean(raw0[hi_mask] < m.white_level))
    best: tuple[float, float, str] | None = None
    for frame in bracket:
        raw = read_raw(frame.file(".dng")).astype(np.float64)
        vals = raw[lo_mask]
        if np.any(vals >= m.white_level):
            continue  # the shadows clip here: not a frame for them
        measured = float(np.mean(vals - m.black_level) / np.std(vals))
        t = float(frame.exposure.exposure_time)
        f_number = frame.exposure.f_number or 8.0
        iso = frame.exposure.iso or m.base_iso
        dn = cfa[lo_mask] * t * sensor.dn_per_radiance_second(f_number, iso)
        e = dn / m.gain_dn_per_e(iso)
        model = float(np.median(e / np.sqrt(e + m.read_noise_e**2)))
        if best is None or model > best[1]:
            best = (measured, model, format_time(frame.exposure.exposure_time))
    metered = next(r for r in session.events("metered"))
    info = metered["metering"]
    measured, model, best_time = best if best is not None else (0.0, 0.0, "-")
    return {
        "stops": scene.stops,
        "metered": info["stops"],
        "clipped": info["clipped_highlights"],
        "times": [format_time(f.exposure.exposure_time) for f in bracket],
        "shots": len(bracket),
        "test_shots": len(info["test_shots"]),
        "hi_ok": hi_ok,
        "snr_measured": measured,
        "snr_model": model,
        "snr_frame": best_time,
        "fixed_same": int(info["fixed_2ev_count"]),
        "fixed_span": math.ceil(scene.stops / 2) + 1,
        "target": target_snr,
    }


def run_scene(stops: int, *, width: int, height: int, target_snr: float, seed: int) -> dict:
    """Meter and shoot one wedge through the session runner; judge it."""
    scene = Wedge(stops)
    camera, frames = sim_camera(scene, width, height, seed)
    try:
        with tempfile.TemporaryDirectory(prefix="hdrig-bench-metering-") as tmp:
            out = Path(tmp) / f"wedge{stops}"
            t0 = time.perf_counter()
            start(out, {"name": "bracket", "policy": {"auto": {"target_snr": target_snr}}}, camera)
            wall = time.perf_counter() - t0
            row = judge(scene, frames, Session(out), target_snr)
    finally:
        camera.close()
    row["wall_s"] = wall
    row["ok"] = (
        row["hi_ok"] >= HIGHLIGHT_GOAL
        and row["snr_measured"] >= SNR_TOLERANCE * target_snr
        and row["shots"] <= row["fixed_same"]
        and row["shots"] < row["fixed_span"]
    )
    row["vs_same"] = "fewer" if row["shots"] < row["fixed_same"] else "equal"
    return row


def main(argv: list[str] | None = None) -> int:
    """Print one table (see the module docstring); exit 1 if a scene misses the goal."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small frames (CI smoke run)")
    ap.add_argument("--stops", default="8,14,20", help="wedge ranges in stops")
    ap.add_argument("--snr", type=float, default=10.0, help="target SNR of the shadows")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    width, height = (192, 128) if args.quick else (600, 400)
    stops = [int(s) for s in args.stops.split(",") if s.strip()]
    rows = [
        run_scene(s, width=width, height=height, target_snr=args.snr, seed=args.seed) for s in stops
    ]
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(
        f"metering: Wedge scenes {width}x{height}, target SNR {args.snr:g}, simulated camera "
        f"(f/8 ISO 100, 14-bit, 30000 e- well, 3 e- read noise), peak RSS {peak_mb:.0f} MB"
    )
    head = (
        f"{'method':<12}{'true':>5}{'metered':>8}  {'times':<34}{'shots':>6}{'fixed2 same':>12}"
        f"{'fixed2 span':>12}{'hi ok':>7}{'shadow SNR (model)':>20}{'wall s':>8}  goal"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        times = ",".join(r["times"])
        snr = f"{r['snr_measured']:.1f} ({r['snr_model']:.1f})"
        print(
            f"{'auto':<12}{r['stops']:>5}{r['metered']:>8.1f}  {times:<34}{r['shots']:>6}"
            f"{r['fixed_same']:>12}{r['fixed_span']:>12}{r['hi_ok']:>7.3f}{snr:>20}"
            f"{r['wall_s']:>8.1f}  {'met' if r['ok'] else 'MISSED'}"
            + (" (= same-SNR ladder)" if r["ok"] and r["vs_same"] == "equal" else "")
        )
    saved = [1 - r["shots"] / r["fixed_span"] for r in rows]
    print(
        f"auto uses {statistics.mean(saved):.0%} fewer shots than a 2-EV bracket spanning the "
        f"scene (mean over {len(rows)} scenes); {sum(r['ok'] for r in rows)}/{len(rows)} "
        "scenes meet every goal"
    )
    return 0 if all(r["ok"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())

"""``rig demo``: the whole job on the simulated rig, from shutter to report.

It starts the simulated camera and turntable in this process (one shared world: a
chrome ball in an analytic sky, with the camera and tripod visible in the reflection),
shoots a light probe (two views 90 degrees apart, each a scene-metered bracket) through
the real PTP and GRBL drivers, then runs every processing stage on the session
directory, writes the probe's real-time viewer page (``rig view``) and prints where each
output is, with its time and, where the simulator knows the truth, its error.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rig.errors import DataError
from rig.journal import CaptureDir
from rig.stages import StageResult

#: the demo's turntable (same as examples/profiles/turntable.toml)
DEMO_TURNTABLE: dict[str, Any] = {
    "name": "demo-turntable",
    "description": "simulated light-probe turntable: azimuth on GRBL axis X",
    "controller": "grbl",
    "settle_time": 0.3,
    "poll_interval": 0.2,
    "homing": {"enabled": False, "required": False},
    "axes": {
        "azimuth": {
            "controller_axis": "X",
            "unit": "deg",
            "steps_per_unit": 44.444,
            "min": -180.0,
            "max": 360.0,
            "max_rate": 3600.0,
            "acceleration": 90.0,
            "speed": 1800.0,
            "jog_speed": 600.0,
            "tolerance": 0.05,
        }
    },
}
DEMO_MARK = "demo.json"


@dataclass
class DemoResult:
    """Everything the demo did."""

    session: Path
    capture_seconds: float = 0.0
    frames: int = 0
    stages: list[StageResult] = field(default_factory=list)


def prepare_output(out: Path) -> None:
    """Make ``out`` ready: reuse a previous demo's directory, refuse anything else."""
    if out.exists() and any(out.iterdir()):
        if not (out / DEMO_MARK).exists():
            raise DataError(
                f"{out} exists and is not a previous `rig demo` output; give another "
                "directory (rig demo DIR) or remove it"
            )
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / DEMO_MARK).write_text(json.dumps({"made_by": "rig demo"}) + "\n")


def capture(
    out: Path,
    *,
    on_event: Callable[[dict[str, Any]], None] | None,
    time_scale: float,
    size: tuple[int, int],
) -> tuple[float, dict[str, Any]]:
    """Shoot the probe session into ``out/session``; return seconds and the lens."""
    from rig.devices import connect
    from rig.profile import parse_profile
    from rig.session import start
    from simulators.shoot import default_camera

    profile = parse_profile(DEMO_TURNTABLE, "rig demo turntable")
    t0 = time.monotonic()
    with connect(
        "sim:",
        "sim://grbl",
        profile,
        time_scale=time_scale,
        scene_hint="probe",
        sim_size=size,
        truth_dir=out / "truth",
    ) as (camera, rig):
        frames = camera.simulator.frame_source
        lens = default_camera(frames.scene, *size)
        scene = frames.scene
        lens_info = {
            "focal_length_mm": lens.focal_length_mm,
            "sensor_width_mm": lens.sensor_width_mm,
            "distance_mm": lens.distance_mm,
            "focal_px": lens.focal_px,
            "sphere_radius_mm": float(getattr(scene, "radius", 50.0)),
        }
        start(
            out,
            {
                "name": "probe",
                "policy": {"auto": {"target_snr": 10.0, "max_shots": 9}},
                "azimuths": [0.0, 90.0],
            },
            camera,
            rig,
            devices={
                "camera_url": "sim:",
                "profile_data": DEMO_TURNTABLE,
                "motion_url": "sim://grbl",
                "lens": lens_info,
                "time_scale": time_scale,
                "sim_size": f"{size[0]}x{size[1]}",
            },
            on_event=on_event,
        )
        truth = _truth(scene)
    return time.monotonic() - t0, {"lens": lens_info, "truth": truth}


def _truth(scene: Any) -> dict[str, Any]:
    """The environment the probe sees, as the simulator knows it (for error figures)."""
    env = getattr(scene, "environment", None) or getattr(scene, "env", None)
    return {"environment": env}


def session_dir(out: Path) -> Path:
    """Where the demo's capture session lives inside its output directory."""
    return out / "session"


def describe_outputs(result: DemoResult) -> list[tuple[str, str, str, str]]:
    """Rows (stage, seconds, error, outputs) for the summary table."""
    rows = [("capture", f"{result.capture_seconds:.1f}", "", str(result.session))]
    for s in result.stages:
        # one folder per stage (file names do not fit a terminal); `ls` shows the rest
        folders = sorted({str(p.parent.relative_to(result.session.parent)) for p in s.outputs})
        n = len(s.outputs)
        outs = ", ".join(f"{f}/" for f in folders) + f" ({n} file{'s' if n != 1 else ''})"
        rows.append((s.name, f"{s.seconds:.1f}", s.error or s.note, outs))
    return rows


def run(
    out: Path,
    *,
    on_event: Callable[[dict[str, Any]], None] | None = None,
    time_scale: float = 0.1,
    size: tuple[int, int] = (640, 480),
    stage_callback: Callable[[StageResult], None] | None = None,
    on_start: Callable[[str, str], None] | None = None,
    on_step: Callable[[str, str], None] | None = None,
) -> DemoResult:
    """The whole demo; see the module docstring."""
    result, context = shoot(out, on_event=on_event, time_scale=time_scale, size=size)
    process(result, context, stage_callback=stage_callback, on_start=on_start, on_step=on_step)
    return result


def shoot(
    out: Path,
    *,
    on_event: Callable[[dict[str, Any]], None] | None = None,
    time_scale: float = 0.1,
    size: tuple[int, int] = (640, 480),
) -> tuple[DemoResult, dict[str, Any]]:
    """The capture half of the demo: a fresh ``out``, the probe session shot into it."""
    prepare_output(out)
    session = session_dir(out)
    seconds, context = capture(session, on_event=on_event, time_scale=time_scale, size=size)
    result = DemoResult(session=session, capture_seconds=seconds)
    result.frames = sum(1 for r in _records(session) if r["kind"] == "saved")
    return result, context


def process(
    result: DemoResult,
    context: dict[str, Any],
    *,
    stage_callback: Callable[[StageResult], None] | None = None,
    on_start: Callable[[str, str], None] | None = None,
    on_step: Callable[[str, str], None] | None = None,
) -> DemoResult:
    """The processing half: every stage (the viewer page among them), then the report."""
    from rig.stages import run_stages

    result.stages = run_stages(
        result.session,
        context=context,
        on_stage=stage_callback,
        on_start=on_start,
        on_step=on_step,
    )
    return result


def _records(session: Path) -> list[dict[str, Any]]:
    from rig.journal import Journal

    return Journal.open(CaptureDir(session).journal_file).records

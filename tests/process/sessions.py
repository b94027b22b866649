"""Small simulated sessions to process: shot through the real drivers on the simulators."""

from __future__ import annotations

from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
TURNTABLE = ROOT / "examples" / "profiles" / "turntable.toml"
GANTRY = ROOT / "examples" / "profiles" / "gantry_xy.toml"


def probe_session(out: Path, *, size: tuple[int, int] = (160, 120)) -> dict[str, Any]:
    """A two-view probe (three fixed exposures per view); returns the stage context."""
    from rig.devices import connect
    from rig.session import start
    from simulators.shoot import default_camera

    with connect(
        "sim:", "sim://grbl", TURNTABLE, time_scale=0.0, scene_hint="probe", sim_size=size
    ) as (camera, rig):
        scene = camera.simulator.frame_source.scene
        lens = default_camera(scene, *size)
        info = {
            "focal_px": lens.focal_px,
            "distance_mm": lens.distance_mm,
            "sphere_radius_mm": float(scene.radius),
        }
        spec = {"name": "probe", "policy": {"times": ["1/2000", "1/250", "1/30"]}}
        start(out, spec, camera, rig, devices={"lens": info})
    return {"lens": info}


def grid_session(
    out: Path, *, nx: int = 3, ny: int = 3, size: tuple[int, int] = (96, 64), times: tuple = ("1/50",)
) -> dict[str, Any]:
    """A light-field grid on the gantry (``nx`` x ``ny`` positions, 5 mm apart)."""
    from rig.devices import connect
    from rig.session import start

    with connect(
        "sim:", "sim://grbl", GANTRY, time_scale=0.0, scene_hint="lightfield", sim_size=size
    ) as (camera, rig):
        spec = {
            "name": "lightfield",
            "policy": {"times": list(times)},
            "nx": nx,
            "ny": ny,
            "spacing_mm": 5.0,
            "centre": [150.0, 150.0],
        }
        start(out, spec, camera, rig)
    return {}


def bracket_session(out: Path, *, size: tuple[int, int] = (120, 80)) -> dict[str, Any]:
    """One position, three exposures, no motion."""
    from rig.devices import connect
    from rig.session import start

    with connect("sim:", time_scale=0.0, scene_hint="bracket", sim_size=size) as (camera, _):
        start(out, {"name": "bracket", "policy": {"times": ["1/2000", "1/250", "1/30"]}}, camera)
    return {}

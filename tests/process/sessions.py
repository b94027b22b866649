"""Small simulated sessions to process, shot through the real drivers on the simulators,
and the helpers the processing tests share (plain functions, not fixtures).
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
TURNTABLE = ROOT / "examples" / "profiles" / "turntable.toml"
GANTRY = ROOT / "examples" / "profiles" / "gantry_xy.toml"


def probe_session(out: Path, *, size: tuple[int, int] = (160, 120)) -> Path:
    """A two-view probe (three fixed exposures per view); its lens goes in session.json."""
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
    return out


def grid_session(
    out: Path,
    *,
    nx: int = 3,
    ny: int = 3,
    size: tuple[int, int] = (96, 64),
    times: tuple[str, ...] = ("1/50",),
) -> Path:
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
    return out


def serial_reference(session: Path, out: Path) -> Path:
    """A copy of ``session`` processed by the serial stages of :mod:`rig.stages`."""
    from rig.session import Session
    from rig.stages import stage_lightfield, stage_merge, stage_probe

    copy = fresh_copy(session, out)
    s = Session(copy)
    stage_merge(s)
    if s.plan["name"] == "probe":
        stage_probe(s)
    elif s.plan["name"] == "lightfield":
        stage_lightfield(s)
    return copy


def fresh_copy(session: Path, out: Path) -> Path:
    """The captured part of a session (no ``derived/``) copied to ``out``."""
    shutil.copytree(session, out, ignore=shutil.ignore_patterns("derived"))
    return out


def exr_bytes(session: Path) -> dict[str, bytes]:
    """Every EXR under ``derived/``, by relative path."""
    derived = session / "derived"
    return {p.relative_to(derived).as_posix(): p.read_bytes() for p in derived.rglob("*.exr")}


def differing(a: dict[str, bytes], b: dict[str, bytes]) -> list[str]:
    """Names of the EXRs that are missing on one side or differ in a byte."""
    return sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))


def leftovers(session: Path) -> list[Path]:
    """Staging directories and temporary files left under ``derived/``."""
    derived = session / "derived"
    return [p for p in derived.rglob("*") if p.name.startswith(".") and p.name != ".staging"] + [
        p for p in (derived / ".staging").glob("*")
    ]


def child_processes() -> list[Any]:
    """Processes this test process started that are still running."""
    import psutil

    return [
        p
        for p in psutil.Process().children(recursive=True)
        if p.is_running() and "multiprocessing.resource_tracker" not in " ".join(p.cmdline())
    ]  # the resource tracker is the interpreter's own helper: it ends with this process

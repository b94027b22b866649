"""Session wall time with real device timings against the physical lower bound.

Two sessions run through the whole stack (session runner -> PTP driver over the
simulated USB bus -> simulated camera; motion driver over ``sim://`` -> simulated GRBL),
on a clock running at real time (scale 1): a light probe on the turntable profile and
a small light-field grid on the gantry profile, fixed exposure times (no metering, so
every run shoots the same frames). Frames are 3000 x 2000 (a 12 MB DNG plus a ~1.2 MB
JPEG per shot) over the modelled USB 2.0 link (35 MB/s).

Lower bound, from the devices' own timing models (nothing measured on the host):

- camera, per shot: exposure time + ``processing_s`` + bytes / card write speed (the
  body takes no new capture before CaptureComplete), then bytes / link bandwidth to
  download (one PTP transaction at a time: a download never overlaps a capture);
- motion: the simulated controller's true move durations (``GrblSim.stops``: trapezoid
  from start to rest) plus the profile's settle time after each real move;
- overlap: the last download of a position may run during the move to the next
  position, so ``min(that download, that move + settle)`` is hidden.

``bound = sum(capture) + sum(download) + sum(motion) - sum(hidden)``; the goal is wall
/ bound <= 1.10 (``goal`` judges the raw wall time). ``sim cpu`` is host time the
simulated camera spends hashing and storing each shot on its card after its modelled
processing time (simulator cost that delays CaptureComplete, see :class:`StoreTimer`);
``excl sim`` is ``(wall - sim cpu) / bound``, the runner's and drivers' own overhead.
``serial`` is the same sum with nothing hidden; ``dry-run`` is the plan summary from
the profile's motion and the shot size alone (exposure + motion + transfer, no camera
processing): ``rig capture --dry-run`` measures the camera too, and its estimate
against the actual run is the ``--estimates`` table.

The simulator renders each frame on the host's CPU *before* its modelled exposure
starts (seconds per 6 MP frame here), which is not device time. So each session is
first run once on an instant clock to render its frames, and the timed runs replay
those exact files (same bytes, same sizes) from a cache keyed by rig pose and exposure;
the rendering cost is printed in the header, not charged to the runner.

Run: ``python bench/session.py [--quick] [--repeat N] [--scale S]``. ``--quick`` uses
480 x 320 frames, one run, and a clock 4x faster than real time (simulated seconds are
reported, so host overheads weigh 4x more there than at scale 1).

Dry run against actual: ``python bench/session.py --estimates [--scale S]`` runs each
plan of :data:`ESTIMATE_CASES` twice through the real CLI, each in its own process as
an operator would: ``rig capture ... --dry-run`` (its estimate, taken from the summary
the dry run prints), then ``rig capture ...`` (the actual time, from the journal's
``started`` to ``complete`` records, and the bytes of every saved file). The simulated
camera is the default 480 x 320 body on a real-time clock (scale 1); the goal is the
estimate within 25% of the actual time and bytes. A metered plan meters where the rig
is when the dry run runs and assumes that bracket at every position: a scene whose
views need different brackets (the probe's sun is in one view, not the other) is the
bound of that rule, shown in the ``shots`` column.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rig.camera_url import open_camera
from rig.devices import SIM_FORMATS, PtpCamera, open_rig
from rig.plans import summarize
from rig.profile import load_profile
from rig.session import build_plan, start
from simulators.camera_source import make_frame_source
from simulators.clock import Clock
from simulators.frames import ExposureSettings, SimFile
from simulators.ptp import SimulatedCamera
from simulators.world import World

ROOT = Path(__file__).resolve().parents[1]
CASES: dict[str, dict[str, Any]] = {
    "probe": {
        "scene": "probe",
        "profile": ROOT / "examples" / "profiles" / "turntable.toml",
        "spec": {
            "name": "probe",
            "policy": {"times": ["1/1000", "1/60", "1/4"]},
            "azimuths": [0.0, 90.0],
        },
        "start": {"azimuth": 0.0},
    },
    "lightfield": {
        "scene": "lightfield",
        "profile": ROOT / "examples" / "profiles" / "gantry_xy.toml",
        "spec": {
            "name": "lightfield",
            "policy": {"times": ["1/60"]},
            "nx": 3,
            "ny": 2,
            "spacing_mm": 20.0,
            "centre": [150.0, 150.0],
        },
        "start": {"x": 130.0, "y": 160.0},  # r00c00 of the 3 x 2 grid
    },
}


class ReplaySource:
    """A frame source that renders once and then replays the same files.

    Keyed by rig pose (to 0.01 units) and exposure settings, so a timed run gets the
    exact files a first run rendered, without spending host CPU inside the modelled
    exposure. Everything else is delegated to the wrapped source.
    """

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.cache: dict[tuple[Any, ...], list[SimFile]] = {}
        self.render_s = 0.0
        self.misses = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def capture(
        self,
        settings: ExposureSettings,
        world: World,
        *,
        frame_index: int,
        formats: Sequence[str],
    ) -> list[SimFile]:
        """The cached files for this pose and exposure (rendered on first use)."""
        p = world.pose
        pose = tuple(round(v, 2) for v in (p.azimuth_deg, p.x_mm, p.y_mm, p.z_mm))
        key = (pose, settings, tuple(formats))
        files = self.cache.get(key)
        if files is None:
            t0 = time.perf_counter()
            files = self.inner.capture(settings, world, frame_index=frame_index, formats=formats)
            self.render_s += time.perf_counter() - t0
            self.misses += 1
            self.cache[key] = files
        return files


class StoreTimer:
    """Host seconds the simulated camera spends storing each shot on its card.

    The simulator hashes each file and copies it onto its card *after* the modelled
    processing time has passed (tens of ms for a 12 MB DNG on a loaded machine): host
    CPU of the simulator, not device time, yet it delays CaptureComplete. Measured by
    wrapping the camera instance's ``_store`` so the table can show it.
    """

    def __init__(self, sim: SimulatedCamera) -> None:
        self.seconds = 0.0
        inner = sim._store

        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return inner(*args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - t0

        sim._store = timed


def devices(case: dict[str, Any], source: ReplaySource, scale: float) -> tuple[Any, Any, Any]:
    """Camera, rig and GRBL simulator on one world with a clock at ``scale``."""
    clock = Clock(scale)
    world = World(source.inner.scene, clock=clock)
    sim = SimulatedCamera(world=world, frame_source=source)
    sim.store_timer = StoreTimer(sim)
    ptp = open_camera("sim:", simulator=sim)
    ptp.set_raw_property(0x5004, SIM_FORMATS["raw+jpeg"])
    camera = PtpCamera(ptp, simulator=sim, link_bytes_per_s=sim.link.bytes_per_s)
    rig = open_rig("sim://grbl", case["profile"], world=world, clock=clock)
    return camera, rig, rig.motion.simulator


def lower_bound(
    camera: PtpCamera, grbl: Any, profile: Any, positions: list[str], since: float
) -> dict[str, float]:
    """The physical lower bound of the run just made (see the module docstring)."""
    sim = camera.simulator
    shots: dict[int, dict[str, float]] = {}
    for f in sim.captured:
        s = shots.setdefault(f.frame_index, {"exposure": f.settings.exposure_time_s, "bytes": 0})
        s["bytes"] += f.size
    capture = [
        s["exposure"] + sim.processing_s + s["bytes"] / sim.card_write_bytes_per_s
        for s in shots.values()
    ]
    download = [s["bytes"] / sim.link.bytes_per_s for s in shots.values()]
    moves = [st for st in grbl.stops if st.started >= since and st.kind != "home"]
    if len(moves) != len(positions) - 1:  # the rig starts at the first position
        raise RuntimeError(f"expected {len(positions) - 1} moves, the controller made {moves}")
    motion = [st.time - st.started + profile.settle_time for st in moves]
    # shots in order; the last download of each position but the last overlaps a move
    per_position = len(download) // max(1, len(positions))
    hidden = 0.0
    for i in range(len(positions) - 1):
        last = download[(i + 1) * per_position - 1]
        move = motion[i] if i < len(motion) else 0.0
        hidden += min(last, move)
    total = sum(capture) + sum(download) + sum(motion)
    return {
        "bound": total - hidden,
        "serial": total,
        "capture": sum(capture),
        "download": sum(download),
        "motion": sum(motion),
        "hidden": hidden,
        "shots": len(capture),
        "moves": len(moves),
        "mb_per_shot": sum(s["bytes"] for s in shots.values()) / max(1, len(shots)) / 1e6,
    }


def run_case(name: str, *, size: tuple[int, int], scale: float, repeat: int) -> dict[str, Any]:
    """Render once, then time ``repeat`` sessions; return the median row."""
    case = CASES[name]
    profile = load_profile(case["profile"])
    source = ReplaySource(make_frame_source(case["scene"], width=size[0], height=size[1]))
    spec = case["spec"]
    positions = [m.position for m in summarize(build_plan(spec), assume_bracket=[]).moves]
    runs: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="hdrig-bench-session-") as tmp:
        for k in range(repeat + 1):
            warmup = k == 0
            camera, rig, grbl = devices(case, source, 0.0 if warmup else scale)
            try:
                rig.move_to(case["start"])  # homes per the profile, outside the timing
                t_sim0 = grbl.clock.now()
                result = start(Path(tmp) / f"{name}{k}", spec, camera, rig)
                if warmup:
                    continue
                bound = lower_bound(camera, grbl, profile, positions, t_sim0)
                dry = summarize(
                    build_plan(spec),
                    assume_bracket=[],
                    move_seconds=rig.estimate_seconds,
                    bytes_per_frame=int(bound["mb_per_shot"] * 1e6),
                    link_bytes_per_s=camera.link_bytes_per_s,
                )
                wall_sim = result.wall_s / scale  # simulated seconds of the run
                sim_cpu = camera.simulator.store_timer.seconds / scale
                runs.append({**bound, "wall": wall_sim, "dry_run": dry.total_s, "sim": sim_cpu})
            finally:
                rig.close()
                camera.close()
    wall = statistics.median(r["wall"] for r in runs)
    row = dict(min(runs, key=lambda r: abs(r["wall"] - wall)))
    row.update(name=name, size=size, wall=wall, render_s=source.render_s, frames=source.misses)
    row["ratio"] = wall / row["bound"]
    row["ratio_runner"] = (wall - row["sim"]) / row["bound"]
    return row


TURNTABLE = ROOT / "examples" / "profiles" / "turntable.toml"
GANTRY = ROOT / "examples" / "profiles" / "gantry_xy.toml"
_PROBE = ["--motion", "sim://grbl", "--profile", str(TURNTABLE)]
_GRID = ["--motion", "sim://grbl", "--profile", str(GANTRY)]
#: plans compared dry run against actual: (name, ``rig capture`` arguments after OUT)
ESTIMATE_CASES: list[tuple[str, list[str]]] = [
    ("bracket EV -2,0,2", ["bracket", "--bracket", "-2,0,2"]),
    ("bracket --times", ["bracket", "--times", "1/1000,1/60,1/4,2"]),
    ("probe auto", ["probe", *_PROBE]),
    ("probe --times", ["probe", *_PROBE, "--times", "1/1000,1/60,1/4"]),
    ("lightfield 3x3 1/60", ["lightfield", *_GRID, "--nx", "3", "--ny", "3", "--times", "1/60"]),
    ("lightfield 3x2 auto", ["lightfield", *_GRID, "--nx", "3", "--ny", "2"]),
]

_DRY_RUNNER = (
    "import json, sys\n"
    "sys.path.insert(0, {root!r})\n"
    "import rig.cli.capture as c\n"
    "def dump(summary, spec, **kw):\n"
    "    print('DRYRUN ' + json.dumps(summary.as_json()))\n"
    "c._print_dry_run = dump\n"
    "from rig.cli.main import main\n"
    "sys.exit(main(sys.argv[1:]))\n"
)


def _capture_args(kind: list[str], out: Path, scale: float) -> list[str]:
    command, *rest = kind
    return ["capture", command, str(out), "--camera", "sim:", *rest, "--time-scale", str(scale)]


def estimate_row(name: str, kind: list[str], *, scale: float, tmp: Path) -> dict[str, Any]:
    """One plan: the dry run's estimate and the run's actual time and bytes."""
    import json
    import subprocess

    out = tmp / name.replace(" ", "_").replace("/", "_").replace(",", "_")
    dry = subprocess.run(
        [sys.executable, "-c", _DRY_RUNNER.format(root=str(ROOT)),
         *_capture_args(kind, out, scale), "--dry-run"],
        capture_output=True, text=True, check=False, timeout=900,
    )  # fmt: skip
    lines = [x for x in dry.stdout.splitlines() if x.startswith("DRYRUN ")]
    if dry.returncode != 0 or not lines:
        raise RuntimeError(f"{name}: the dry run failed: {dry.stderr}")
    estimate = json.loads(lines[-1][len("DRYRUN ") :])
    real = subprocess.run(
        [sys.executable, "-m", "rig.cli.main", *_capture_args(kind, out, scale), "--json"],
        capture_output=True, text=True, check=False, timeout=1800, cwd=ROOT,
    )  # fmt: skip
    if real.returncode != 0:
        raise RuntimeError(f"{name}: the run failed: {real.stderr}")
    records = [json.loads(x) for x in (out / "journal.jsonl").read_text().splitlines()]
    from datetime import datetime

    def at(kind_: str) -> datetime:
        return datetime.fromisoformat(next(r["t"] for r in records if r["kind"] == kind_))

    saved = [r for r in records if r["kind"] == "saved"]
    actual_bytes = sum(int(f["size"]) for r in saved for f in r["files"])
    e = estimate["estimate"]
    return {
        "name": name,
        "shots_dry": len(estimate["shots"]),
        "shots": len(saved),
        "time_dry": e["total_s"],
        "time": (at("complete") - at("started")).total_seconds(),
        "bytes_dry": e["disk_bytes"],
        "bytes": actual_bytes,
        "parts": e,
    }


def estimates_main(scale: float, cases: list[str] | None = None) -> int:
    """Print the dry-run-against-actual table; exit 1 if an estimate misses 25%."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="hdrig-bench-estimates-") as tmp:
        for name, kind in ESTIMATE_CASES:
            if cases and name not in cases:
                continue
            rows.append(estimate_row(name, kind, scale=scale, tmp=Path(tmp)))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"dry run against actual: rig capture on the simulated camera (480x320, RAW+JPEG) "
        f"and GRBL, clock scale {scale:g}; load average {load:.1f} on {os.cpu_count()} CPUs"
    )
    head = (
        f"{'plan':<22}{'shots':>9}{'dry-run s':>11}{'actual s':>10}{'ratio':>7}"
        f"{'dry-run MB':>12}{'actual MB':>11}{'ratio':>7}  within 25%"
    )
    print(head)
    print("-" * len(head))
    ok = True
    for r in rows:
        t_ratio = r["time_dry"] / r["time"] if r["time"] else float("nan")
        b_ratio = r["bytes_dry"] / r["bytes"] if r["bytes"] else float("nan")
        good = abs(t_ratio - 1) <= 0.25 and abs(b_ratio - 1) <= 0.25
        ok = ok and good
        verdict = "yes" if good else (
            "no (time)" if abs(t_ratio - 1) > 0.25 and abs(b_ratio - 1) <= 0.25
            else "no (bytes)" if abs(t_ratio - 1) <= 0.25 else "no"
        )  # fmt: skip
        print(
            f"{r['name']:<22}{r['shots_dry']:>4} /{r['shots']:>3}{r['time_dry']:>11.1f}"
            f"{r['time']:>10.1f}{t_ratio:>7.2f}{r['bytes_dry'] / 1e6:>12.2f}"
            f"{r['bytes'] / 1e6:>11.2f}{b_ratio:>7.2f}  {verdict}"
        )
    print(
        "shots: dry run / run. A metered plan assumes the bracket metered where the rig "
        "stands at every position."
    )
    return 0 if ok else 1


def main(argv: list[str] | None = None) -> int:
    """Print one table; exit 1 if a session misses the 1.10x goal (full run only)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small frames, one run, 4x clock")
    ap.add_argument("--repeat", type=int, default=None, help="timed runs per session")
    ap.add_argument("--scale", type=float, default=None, help="clock scale (1 = real time)")
    ap.add_argument("--cases", default="probe,lightfield")
    ap.add_argument(
        "--estimates", action="store_true", help="dry run against actual (time and bytes)"
    )
    args = ap.parse_args(argv)
    if args.estimates:
        chosen = None if args.cases == "probe,lightfield" else args.cases.split(";")
        return estimates_main(1.0 if args.scale is None else args.scale, chosen)
    size = (480, 320) if args.quick else (3000, 2000)
    scale = args.scale if args.scale is not None else (0.25 if args.quick else 1.0)
    repeat = args.repeat if args.repeat is not None else (1 if args.quick else 3)
    rows = [
        run_case(n.strip(), size=size, scale=scale, repeat=repeat)
        for n in args.cases.split(",")
        if n.strip()
    ]
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    render = sum(r["render_s"] for r in rows)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"session: clock scale {scale:g}, {size[0]}x{size[1]} RAW+JPEG frames, USB 2.0 "
        f"link 35 MB/s, median of {repeat} run(s); {sum(r['frames'] for r in rows)} frames "
        f"pre-rendered in {render:.0f} s (not charged); load average {load:.1f} on "
        f"{os.cpu_count()} CPUs; peak RSS {peak_mb:.0f} MB"
    )
    head = (
        f"{'method':<12}{'shots':>6}{'moves':>6}{'MB/shot':>8}{'capture':>9}{'download':>9}"
        f"{'motion':>8}{'hidden':>8}{'bound':>8}{'serial':>8}{'dry-run':>8}{'wall':>8}"
        f"{'sim cpu':>8}{'wall/bound':>11}{'excl sim':>9}  goal"
    )
    print(head + "   (seconds of device time)")
    print("-" * len(head))
    for r in rows:
        print(
            f"{r['name']:<12}{r['shots']:>6}{r['moves']:>6}{r['mb_per_shot']:>8.1f}"
            f"{r['capture']:>9.2f}{r['download']:>9.2f}{r['motion']:>8.2f}{r['hidden']:>8.2f}"
            f"{r['bound']:>8.2f}{r['serial']:>8.2f}{r['dry_run']:>8.2f}{r['wall']:>8.2f}"
            f"{r['sim']:>8.2f}{r['ratio']:>10.3f}x{r['ratio_runner']:>8.3f}x"
            f"  {'met' if r['ratio'] <= 1.10 else 'MISSED'}"
        )
    return 0 if args.quick or all(r["ratio"] <= 1.10 for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())

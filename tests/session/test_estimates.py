"""Dry-run estimates that hold (issue 19 item 4).

The dry run plans exactly the frames the run shoots (snapped times included), takes
its sizes from the camera's own test shots, and times motion and homing from the
profile and the controller's settings. Timings are not asserted here (tests assert
correctness, never speed): the estimate-against-actual time table is
``python bench/session.py --estimates``. What is asserted is what does not depend on
the machine's load: the frames, the bytes, and the device-time models against the
simulators' own truth (the GRBL simulator's homing log, on its simulated clock).
"""

from __future__ import annotations

import json
from fractions import Fraction
from pathlib import Path

import pytest

from rig import devices
from rig.cli.main import main
from rig.estimate import estimate, homing_seconds
from rig.plans import Exposure, Move, ShotCost, Times, bracket_at, summarize
from rig.session import Session, build_plan

ROOT = Path(__file__).resolve().parents[2]
TURNTABLE = ROOT / "examples" / "profiles" / "turntable.toml"
GANTRY = ROOT / "examples" / "profiles" / "gantry_xy.toml"
SIZE = (160, 120)

CASES = {
    "bracket": (None, None, {"name": "bracket",
                             "policy": {"evs": ["-2", "0", "2"], "base": "1/125"}}),
    "probe": (
        "sim://grbl",
        TURNTABLE,
        {"name": "probe", "policy": {"times": ["1/1000", "1/60", "1/4"]}, "azimuths": [0, 90]},
    ),
    "lightfield": (
        "sim://grbl",
        GANTRY,
        {"name": "lightfield", "policy": {"times": ["1/60"]}, "nx": 3, "ny": 2,
         "spacing_mm": 10, "centre": [150, 150]},
    ),
}  # fmt: skip


def _run(tmp_path: Path, name: str) -> tuple[dict, Session]:
    motion, profile, spec = CASES[name]
    scene = spec["name"]
    with devices.connect(
        "sim:", motion, profile, time_scale=0.0, scene_hint=scene, sim_size=SIZE,
        image_format="auto",
    ) as (camera, rig):  # fmt: skip
        dry = estimate(lambda: build_plan(spec), camera, rig, test_shot=True).as_json()
        card = camera.simulator.card
        left = [h for h in card.handles() if not card.get(h).is_folder]
        assert not left, "the dry run left files on the card"
    with devices.connect(
        "sim:", motion, profile, time_scale=0.0, scene_hint=scene, sim_size=SIZE,
        image_format="auto",
    ) as (camera, rig):  # fmt: skip
        from rig.session import start

        start(tmp_path / name, spec, camera, rig)
    return dry, Session(tmp_path / name)


@pytest.mark.parametrize("name", sorted(CASES))
def test_dry_run_plans_the_frames_and_bytes_the_run_writes(tmp_path, name) -> None:
    dry, session = _run(tmp_path, name)
    shot = sorted((s["position"], s["index"], Fraction(s["exposure_time"])) for s in dry["shots"])
    real = sorted((f.position, f.index, f.exposure.exposure_time) for f in session.frames())
    assert shot == real  # the same frames at the same (snapped) camera times
    written = sum(p.stat().st_size for f in session.frames() for p in f.files)
    estimated = dry["estimate"]["disk_bytes"]
    assert abs(estimated - written) <= 0.25 * written, (estimated, written)
    assert dry["estimate"]["source"] == "a test shot"


def test_homing_estimate_against_the_simulated_firmware() -> None:
    """The GRBL simulator starts a homing rig mid-travel (rig/motion_url.py): the
    expected-case estimate is the homing cycle from there, on its simulated clock."""
    with devices.connect("sim:", "sim://grbl", GANTRY, time_scale=0.0) as (_, rig):
        expected, worst = homing_seconds(rig)
        assert worst > expected > 0
        rig.move_to({"x": 150.0, "y": 150.0})  # homes first: the profile requires it
        log = rig.motion.simulator.homing_log
        actual = log[-1].ended - log[0].started
        assert homing_seconds(rig) == (0.0, 0.0)  # homed now: nothing more to estimate
    assert expected == pytest.approx(actual, rel=0.05)


def test_turntable_without_switches_never_homes() -> None:
    with devices.connect("sim:", "sim://grbl", TURNTABLE, time_scale=0.0) as (_, rig):
        assert homing_seconds(rig) == (0.0, 0.0)


def test_summary_arithmetic_models_the_runner() -> None:
    """Serial shots; the last download of a position hidden under the next move; the
    first shot's one-off extra counted once; device seconds scaled by the clock."""

    def plan():
        for pos, x in (("a", 0.0), ("b", 10.0)):
            yield Move(pos, {"x": x})
            yield from bracket_at(pos, Times((Fraction(1, 10), Fraction(1, 2))))

    cost = ShotCost(
        bytes_per_shot=1000, overhead_s=0.2, download_s=0.5, clock_scale=0.5,
        move_overhead_s=0.05, first_shot_extra_s=1.0,
    )  # fmt: skip
    s = summarize(
        plan(), move_seconds=lambda a, b: 2.0 if a != b else 0.0, cost=cost, start={"x": 0}
    )
    assert [(e.position, e.exposure.exposure_time) for e in s.shots] == [
        ("a", Fraction(1, 10)), ("a", Fraction(1, 2)),
        ("b", Fraction(1, 10)), ("b", Fraction(1, 2)),
    ]  # fmt: skip
    assert s.motion_s == pytest.approx(2.0 * 0.5 + 0.05)  # only a -> b moves
    assert s.hidden_s == pytest.approx(0.5)  # a's last download during the move to b
    assert s.total_s == pytest.approx(2 * 0.6 * 0.5 + 4 * 0.2 + 4 * 0.5 + (1.0 + 0.05) + 1.0 - 0.5)
    assert s.disk_bytes == 4000


def test_dry_run_cli_shows_snapped_times_and_measured_sizes(tmp_path, capsys) -> None:
    args = ["capture", "bracket", str(tmp_path / "s"), "--camera", "sim:", "--times",
            "1/8000,1/160", "--time-scale", "0", "--sim-size", "160x120", "--dry-run"]  # fmt: skip
    assert main(args) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "here: 1/10000, 1/160" in out
    assert "per shot, from a test shot" in out
    assert not (tmp_path / "s").exists()


def test_exposure_json_round_trip() -> None:
    e = Exposure(Fraction(31, 5000), 8.0, 100)
    assert Exposure.from_json(json.loads(json.dumps(e.as_json()))) == e
    assert e.describe() == "1/160 f/8 ISO 100"

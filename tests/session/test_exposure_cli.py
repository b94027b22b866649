"""Exposures are validated, never clamped (issue 19 item 1), through the real CLI.

Impossible times are refused with the camera's range, times within 1/3 stop of a
setting are snapped with a note, duplicates are refused, EV brackets are centred on
the metered exposure (or ``--base``), and times are shown as photographers write them.
The simulated standard camera offers 1/10000 s to 30 s (simulators/ptp/exposure.py).
"""

from __future__ import annotations

import itertools
import json
import math
from fractions import Fraction
from pathlib import Path

import pytest

from rig import devices
from rig.cli.main import main
from rig.errors import LimitError
from rig.exposure import ExposureRange, format_time, parse_evs, parse_times, snap_bracket
from rig.journal import CaptureDir
from rig.plans import EVs, Exposure
from rig.runner import Runner
from rig.session import _software, build_plan, policy_to_json

SIM = ["--camera", "sim:", "--time-scale", "0", "--sim-size", "64x48"]
SIM_RANGE = '1/10000 to 30"'


def _capture(tmp_path: Path, capsys, *args: str) -> tuple[int, str, str]:
    rc = main(["capture", "bracket", str(tmp_path / "s"), *SIM, *args])
    captured = capsys.readouterr()
    return rc, " ".join(captured.out.split()), " ".join(captured.err.split())


def _journal_times(out: Path) -> list[Fraction]:
    records = [json.loads(line) for line in (out / "journal.jsonl").read_text().splitlines()]
    saved = [r for r in records if r["kind"] == "saved"]
    return sorted(Fraction(r["exposure"]["exposure_time"]) for r in saved)


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--bracket", "99,-99"], "span 198 stops"),
        (["--bracket", "-2,0,2", "--base", "1/125", "--times", "1/60"], "not both"),
        (["--bracket", "-2,0,2", "--base", "20"], 'EV +2 from 20" (80") is longer'),
        (["--times", "100000"], '100000" is longer than the camera can make'),
        (["--times", "1/20000"], "1/20000 is shorter than the camera can make"),
    ],
)
def test_times_outside_the_camera_are_refused_with_its_range(
    tmp_path, capsys, args, expected
) -> None:
    for dry in ([], ["--dry-run"]):
        rc, out, err = _capture(tmp_path, capsys, *args, *dry)
        assert rc == 2, (out, err)
        assert expected in err
        if "not both" not in expected:
            assert SIM_RANGE in err  # the message gives the camera's range
        assert "Traceback" not in err and not (tmp_path / "s").exists()


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--times", "1/0"], "divides by zero"),
        (["--times", "abc"], "'abc' is not a duration"),
        (["--times", "1/60,1/60"], "'1/60' given twice"),
        (["--times", "0.5,1/2"], "'1/2' is '0.5' given twice"),
        (["--times", "1/60,,1/4"], "an empty entry"),
        (["--bracket", "-2,0,0,2"], "EV 0 is given twice"),
        (["--bracket", "-2,x"], "'x' is not an EV step"),
        (["--base", "1/125"], "--base centres EV steps"),
    ],
)
def test_bad_exposure_text_is_a_clean_error(tmp_path, capsys, args, expected) -> None:
    rc, _, err = _capture(tmp_path, capsys, *args)
    assert rc == 2
    assert expected in err and err.startswith("error:") and "Traceback" not in err
    assert not (tmp_path / "s").exists()


def test_times_that_the_camera_shoots_alike_are_refused(tmp_path, capsys) -> None:
    # 1/250 and 1/240 both snap to the camera's 1/250: the bracket would lose a frame
    rc, _, err = _capture(tmp_path, capsys, "--times", "1/250,1/240")
    assert rc == 2 and "are both shot as 1/250" in err


def test_a_time_within_a_third_of_a_stop_is_snapped_with_a_note(tmp_path, capsys) -> None:
    rc, out, _ = _capture(tmp_path, capsys, "--times", "1/8000,1/60", "--dry-run")
    assert rc == 0
    assert "here: 1/10000, 1/60" in out  # the dry run shows the times it will shoot
    assert "note: 1/8000 is not a setting of the camera: 1/10000 is used (-0.32 stop)" in out
    rc, _, err = _capture(tmp_path, capsys, "--times", "1/8000,1/60")
    assert rc == 0
    assert "note: 1/8000 is not a setting of the camera: 1/10000 is used" in err
    out_dir = tmp_path / "s"
    assert _journal_times(out_dir) == [Fraction(1, 10000), Fraction(167, 10000)]
    metered = [
        json.loads(line)
        for line in (out_dir / "journal.jsonl").read_text().splitlines()
        if '"metered"' in line
    ]
    assert metered[0]["notes"] == [
        "1/8000 is not a setting of the camera: 1/10000 is used (-0.32 stop)"
    ]


def test_shutter_times_shown_as_photographers_write_them(tmp_path, capsys) -> None:
    rc, out, _ = _capture(tmp_path, capsys, "--times", "1/160,1/320,0.8,2", "--dry-run")
    assert rc == 0
    assert 'here: 1/320, 1/160, 0.8", 2"' in out
    assert "≈" not in out and "1/161" not in out and "1/323" not in out


def test_base_centres_the_ev_steps(tmp_path, capsys) -> None:
    rc, out, _ = _capture(tmp_path, capsys, "--bracket", "-2,0,2", "--base", "1/125", "--dry-run")
    assert rc == 0 and "here: 1/500, 1/125, 1/30" in out
    rc, _, err = _capture(tmp_path, capsys, "--bracket", "-2,0,2", "--base", "1/125")
    assert rc == 0, err
    # 1/30 is the camera's 333 units of 0.1 ms, within 1/3 stop of 4/125 s
    assert _journal_times(tmp_path / "s") == [
        Fraction(1, 500),
        Fraction(1, 125),
        Fraction(333, 10000),
    ]


def _ev_run(tmp_path: Path, name: str, left_at: Fraction) -> list[Fraction]:
    """An EV bracket without a base, on a camera left at ``left_at``."""
    spec = {"name": "bracket", "policy": policy_to_json(EVs((-2, 0, 2)))}
    out = tmp_path / name
    with devices.connect(
        "sim:", time_scale=0.0, scene_hint="bracket", sim_size=(96, 64), image_format="auto"
    ) as (camera, _):
        camera.apply(Exposure(left_at))  # what an earlier session left on the body
        d = CaptureDir(out)
        d.create({"plan": spec, "devices": {}, "software": _software()})
        Runner(d, camera).run(build_plan(spec))
    return _journal_times(out)


def test_ev_bracket_is_centred_on_the_metered_exposure_not_the_camera_setting(tmp_path) -> None:
    """After a 30 s session the camera is left at 30 s: -2,0,2 must not become 7.5, 30, 30."""
    after_long = _ev_run(tmp_path, "a", Fraction(30))
    after_short = _ev_run(tmp_path, "b", Fraction(1, 10000))
    assert after_long == after_short  # whatever the camera was left at
    assert len(after_long) == 3
    # each step is two stops from the next (within the camera's own rounding)
    ratios = [math.log2(b / a) for a, b in itertools.pairwise(after_long)]
    assert all(abs(r - 2) < 0.35 for r in ratios), after_long
    centre = after_long[1]
    assert Fraction(1, 2000) < centre < Fraction(1, 10), format_time(centre)


def test_user_plan_times_are_checked_too(tmp_path, capsys) -> None:
    plan = tmp_path / "far.py"
    plan.write_text(
        "from fractions import Fraction\n"
        "from rig.plans import Expose, Exposure\n"
        "def plan():\n"
        "    yield Expose('here', 0, Exposure(Fraction(1, 60)))\n"
        "    yield Expose('here', 1, Exposure(Fraction(120)))\n",
        encoding="utf-8",
    )
    rc = main(["capture", "plan", f"{plan}:plan", str(tmp_path / "s"), *SIM])
    err = " ".join(capsys.readouterr().err.split())
    assert rc == 2 and '120" is longer than the camera can make' in err and SIM_RANGE in err
    assert not (tmp_path / "s").exists()  # refused before the session was made


def test_snap_bracket_rules() -> None:
    rng = ExposureRange((Fraction(1, 1000), Fraction(1, 500), Fraction(1, 250)))
    assert rng.describe() == "1/1000 to 1/250"
    assert [s.time for s in snap_bracket([Fraction(1, 250), Fraction(1, 1000)], rng)] == [
        Fraction(1, 1000),
        Fraction(1, 250),
    ]
    with pytest.raises(LimitError, match="longer than the camera can make"):
        snap_bracket([Fraction(1, 100)], rng)
    gap = ExposureRange((Fraction(1, 1000), Fraction(1, 250)))  # 1/500 falls between
    with pytest.raises(LimitError, match=r"1\.00 stop from the camera's nearest setting"):
        snap_bracket([Fraction(1, 500)], gap)
    bulb = ExposureRange((Fraction(1, 1000), Fraction(30)), bulb_max=Fraction(1800))
    assert snap_bracket([Fraction(120)], bulb)[0].time == 120  # host-timed bulb: exact
    with pytest.raises(LimitError, match='longer in bulb up to 1800"'):
        snap_bracket([Fraction(3600)], bulb)
    assert parse_times("1/1000, 1/60") == [Fraction(1, 1000), Fraction(1, 60)]
    assert parse_evs("-2/3,0,+2/3") == [Fraction(-2, 3), 0, Fraction(2, 3)]

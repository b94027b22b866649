"""What `rig capture` tells the operator: dry-run motion time, the download bar, paths."""

from __future__ import annotations

from pathlib import Path

import pytest

from rig.cli.capture import _Display, run_session
from rig.cli.main import main
from rig.motion_url import open_motion
from rig.profile import load_profile

ROOT = Path(__file__).resolve().parents[2]
TURNTABLE = ROOT / "examples" / "profiles" / "turntable.toml"


def test_motion_estimate_uses_the_profile_speed_and_acceleration() -> None:
    """The turntable moves at speed = 1800 deg/min (G1 F1800), not at max_rate ($110 =
    3600): 90 degrees at 30 deg/s with 90 deg/s^2 is 90/30 + 30/90 s, plus the settle."""
    prof = load_profile(TURNTABLE)
    m = open_motion("sim://grbl?scale=0", prof, connect=False)
    try:
        expected = 90 / 30 + 30 / 90 + prof.settle_time
        assert m.estimate_seconds({"azimuth": 0}, {"azimuth": 90}) == pytest.approx(expected)
        assert m.estimate_seconds({"azimuth": 90}, {"azimuth": 90}) == 0.0  # nothing moves
    finally:
        m.simulator.close()


def test_dry_run_prints_the_profile_based_motion_time(tmp_path, capsys) -> None:
    # a real-time clock: the dry run moves nothing, and its test shots are 1/100 s
    args = [
        "capture", "probe", str(tmp_path / "p"), "--camera", "sim:", "--motion",
        "sim://grbl", "--profile", str(TURNTABLE), "--azimuths", "0,90,180",
        "--times", "1/100", "--dry-run", "--time-scale", "1", "--sim-size", "64x48",
    ]  # fmt: skip
    assert main(args) == 0
    out = " ".join(capsys.readouterr().out.split())
    per_move = 90 / 30 + 30 / 90 + 0.3
    first_poll = 0.25 * 0.2  # the first status poll after the predicted end
    assert f"motion {2 * (per_move + first_poll):.1f} s" in out


def test_download_bar_counts_the_bytes_really_written() -> None:
    """The announced length may be unknown (PTP/IP's 0xFFFF..., a USB container of 4 GiB
    or more): the bar counts what arrived, file after file."""
    d = _Display(as_json=False, total_positions=1, shots_hint=2)
    with d:
        for event in (
            {"event": "download", "frame": "here/0.dng", "done": 0, "total": None},
            {"event": "download", "frame": "here/0.dng", "done": 6000, "total": None},
            {"event": "download", "frame": "here/0.jpg", "done": 0, "total": 1500},
            {"event": "download", "frame": "here/0.jpg", "done": 1500, "total": 1500},
        ):
            d(event)
        task = d.progress.tasks[d.t_dl]
        assert (task.completed, task.total) == (7500, 7500)
        d({"event": "saved", "position": "here", "index": 0, "files": [], "exposure": ""})
        d({"event": "download", "frame": "here/1.dng", "done": 3000, "total": 6000})
        task = d.progress.tasks[d.t_dl]
        assert (task.completed, task.total) == (10500, 13500)


def test_abort_message_names_the_session(tmp_path, capsys) -> None:
    """The second Ctrl-C (KeyboardInterrupt out of the run) says which session to resume."""
    plan = tmp_path / "plan.py"
    out = tmp_path / "s"
    plan.write_text(
        "from fractions import Fraction\n"
        "from pathlib import Path\n"
        "from rig.plans import Expose, Exposure\n"
        "def plan():\n"
        "    yield Expose('here', 0, Exposure(Fraction(1, 100)))\n"
        f"    if Path({str(out / 'journal.jsonl')!r}).exists():  # running, not summarised\n"
        "        raise KeyboardInterrupt\n",
        encoding="utf-8",
    )
    spec = {"name": "python", "ref": f"{plan}:plan", "kwargs": {}}
    rc = run_session(
        out, spec, camera_url="sim:", motion_url=None, profile=None, time_scale=0.0,
        sim_size="64x48",
    )  # fmt: skip
    assert rc == 130
    err = capsys.readouterr().err
    assert f"rig resume {out}" in err and "DIR" not in err

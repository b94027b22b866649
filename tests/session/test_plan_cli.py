"""User plans from the CLI: ``rig capture plan FILE.py:function OUT [--param k=v]``.

Issue 19 item 8. The examples in examples/plans run this way (as a subprocess, from a
directory that is not the checkout); the session keeps a copy of the plan file, so
``rig resume`` runs the same plan from anywhere, even after the original changed.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import pytest

from rig.cli.main import main
from rig.errors import ConfigError
from rig.session import Session, parse_params, python_plan_spec
from tests.support import SUBPROCESS_TIMEOUT

ROOT = Path(__file__).resolve().parents[2]
PLANS = ROOT / "examples" / "plans"
TURNTABLE = ROOT / "examples" / "profiles" / "turntable.toml"
SIM = ["--camera", "sim:", "--motion", "sim://grbl", "--profile", str(TURNTABLE),
       "--time-scale", "0", "--sim-size", "96x64"]  # fmt: skip


def _rig(cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "rig.cli.main", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=SUBPROCESS_TIMEOUT,
        check=False,
    )


@pytest.mark.parametrize(
    ("example", "params", "positions", "shots"),
    [
        ("three_view_probe.py", ["times=1/500,1/60", "azimuths=0,120,240"], 3, 6),
        ("turntable_ring.py", ["views=4", "single=true"], 4, 4),
    ],
)
def test_examples_run_from_the_cli(tmp_path, example, params, positions, shots) -> None:
    elsewhere = tmp_path / "field"
    elsewhere.mkdir()
    plan = os.path.relpath(PLANS / example, elsewhere)  # a relative path from another dir
    args = ["capture", "plan", f"{plan}:plan", "s", *[a for p in params for a in ("--param", p)]]
    r = _rig(elsewhere, *args, *SIM)
    assert r.returncode == 0, r.stderr
    session = Session(elsewhere / "s")
    assert session.complete
    assert len(session.brackets()) == positions and len(session.frames()) == shots
    assert (elsewhere / "s" / "plan" / example).read_bytes() == (PLANS / example).read_bytes()
    # resumed from yet another directory: nothing to do, and it says so
    r = _rig(tmp_path, "resume", str(elsewhere / "s"))
    assert r.returncode == 0, r.stderr
    assert f"0 shot, {shots} already there" in " ".join(r.stderr.split())


def test_resume_runs_the_session_copy_of_the_plan(tmp_path, capsys) -> None:
    out = tmp_path / "s"
    stop = tmp_path / "stop-after-the-first-frame"
    stop.touch()
    plan = tmp_path / "mine.py"
    plan.write_text(
        "from fractions import Fraction\n"
        "from pathlib import Path\n"
        "from rig.plans import Meter, Expose, Times\n"
        "def plan(times=('1/500', '1/60')):\n"
        "    exposures = yield Meter('here', Times(tuple(Fraction(t) for t in times)))\n"
        "    for k, e in enumerate(exposures):\n"
        "        yield Expose('here', k, e)\n"
        f"        running = Path({str(out / 'journal.jsonl')!r}).exists()  # not a dry walk\n"
        f"        if k == 0 and running and Path({str(stop)!r}).exists():\n"
        "            raise KeyboardInterrupt\n",
        encoding="utf-8",
    )
    sim = ["--camera", "sim:", "--time-scale", "0", "--sim-size", "96x64"]
    assert main(["capture", "plan", f"{plan}:plan", str(out), *sim]) == 130  # resumable
    capsys.readouterr()
    stop.unlink()
    plan.write_text("this is not python any more\n", encoding="utf-8")  # edited, broken
    assert main(["resume", str(out)]) == 0, capsys.readouterr().err
    times = [f.exposure.exposure_time for f in Session(out).frames()]
    assert sorted(times) == [Fraction(1, 500), Fraction(167, 10000)]
    spec = json.loads((out / "session.json").read_text())["plan"]
    assert spec["copy"] == "plan/mine.py" and Path(spec["ref"].rpartition(":")[0]).is_absolute()


@pytest.mark.parametrize(
    ("param", "expected"),
    [
        ("views=x", "--param views=x: a whole number is expected"),
        ("nope=1", "has no parameter 'nope'; it takes: views, start_deg, span_deg"),
        ("views", "--param 'views': write NAME=VALUE"),
        ("views=0", "a ring needs a whole number of views >= 1, got 0"),
        ("single=maybe", "--param single=maybe: write true or false"),
    ],
)
def test_bad_params_are_clean_errors(tmp_path, capsys, param, expected) -> None:
    rc = main(
        ["capture", "plan", f"{PLANS / 'turntable_ring.py'}:plan", str(tmp_path / "s"),
         "--param", param, *SIM]
    )  # fmt: skip
    err = " ".join(capsys.readouterr().err.split())
    assert rc == 2 and expected in err and "Traceback" not in err
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize(
    ("ref", "expected"),
    [
        ("missing.py:plan", "missing.py does not exist"),
        ("turntable_ring.py", "must look like path/to/file.py:function"),
        ("turntable_ring.py:nope", "has no plan function 'nope' (its functions: plan)"),
    ],
)
def test_bad_plan_references(tmp_path, capsys, ref, expected) -> None:
    shutil.copy(PLANS / "turntable_ring.py", tmp_path / "turntable_ring.py")
    spec_ref = str(tmp_path / ref)
    rc = main(["capture", "plan", spec_ref, str(tmp_path / "s"), *SIM])
    err = " ".join(capsys.readouterr().err.split())
    assert rc == 2 and expected in err


def test_plan_that_fails_to_import_or_does_not_yield(tmp_path) -> None:
    broken = tmp_path / "broken.py"
    broken.write_text("def plan(:\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"broken\.py line 1"):
        python_plan_spec(f"{broken}:plan")
    plain = tmp_path / "plain.py"
    plain.write_text("def plan():\n    return [1, 2]\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="not a generator of steps"):
        python_plan_spec(f"{plain}:plan")


def test_params_take_the_types_of_the_plan_function() -> None:
    def plan(views: int = 8, snr=10.0, single=False, azimuths=(0.0, 90.0), times=None, name="x"):
        yield from ()

    kwargs = parse_params(
        plan,
        ["views=3", "snr=12.5", "single=yes", "azimuths=0,45", "times=[1, 2]", "name=ring"],
    )
    assert kwargs == {
        "views": 3,
        "snr": 12.5,
        "single": True,
        "azimuths": [0.0, 45.0],
        "times": [1, 2],
        "name": "ring",
    }
    with pytest.raises(ConfigError, match="given twice"):
        parse_params(plan, ["views=3", "views=4"])

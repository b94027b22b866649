"""Scriptable: ``--json`` outputs, RIG_* variables, help, required marks, no raw warnings.

Every ``--json`` output is one JSON document (or JSON lines) on stdout with the human
text on stderr; every command that takes ``--camera``, ``--motion`` or ``--profile``
reads ``RIG_CAMERA``, ``RIG_MOTION`` and ``RIG_PROFILE``; every help screen carries an
example whose flags exist; a third-party warning never reaches the terminal raw.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from rig.cli.main import main
from tests.cli_qa.cli_tree import find, options, walk
from tests.support import SUBPROCESS_TIMEOUT

ROOT = Path(__file__).resolve().parents[2]
TURNTABLE = str(ROOT / "examples" / "profiles" / "turntable.toml")
GANTRY = str(ROOT / "examples" / "profiles" / "gantry_xy.toml")


def _json_lines(text: str) -> list[dict]:
    lines = [line for line in text.splitlines() if line.strip()]
    assert lines, "nothing on stdout"
    return [json.loads(line) for line in lines]  # every stdout line is JSON


def _rig(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rig.cli.main", *args], capture_output=True, text=True,
        timeout=SUBPROCESS_TIMEOUT, check=False, cwd=ROOT, env={**os.environ, **(env or {})},
    )  # fmt: skip


# ---------------------------------------------------------------- --json


def test_camera_info_and_props_json(capsys):
    assert main(["camera", "info", "--camera", "sim:", "--json"]) == 0
    (info,) = _json_lines(capsys.readouterr().out)
    assert info["manufacturer"] == "hdrig" and info["storages"][0]["free_bytes"] > 0
    assert main(["camera", "props", "--camera", "sim:nikon", "--json"]) == 0
    (props,) = _json_lines(capsys.readouterr().out)
    settings = {s["name"]: s for s in props["settings"]}
    t = settings["exposure_time"]
    assert t["value"] in t["allowed"]
    from fractions import Fraction

    from rig.exposure import format_time

    assert t["display"] == format_time(Fraction(t["value"]))  # as photographers write it
    assert all(isinstance(v, str) for v in t["allowed"])  # exact fractions as text


def test_motion_info_json(capsys):
    url = "sim://grbl?scale=0.01"
    assert main(["motion", "info", "--motion", url, "--profile", GANTRY, "--json"]) == 0
    (doc,) = _json_lines(capsys.readouterr().out)
    assert doc["state"] in ("Idle", "Alarm") and set(doc["axes"]) == {"x", "y"}
    assert doc["position_known"] is False and doc["to_move"] == "rig motion home"
    assert doc["settings"]["$22"] == 1


DRY_RUNS = [
    ["capture", "bracket", "B", "--camera", "sim:", "--bracket", "-2,0,2"],
    ["capture", "probe", "P", "--camera", "sim:", "--motion", "sim://grbl",
     "--profile", TURNTABLE, "--times", "1/1000,1/60"],
    ["capture", "lightfield", "L", "--camera", "sim:", "--motion", "sim://grbl",
     "--profile", GANTRY, "--nx", "2", "--ny", "2", "--times", "1/60"],
]  # fmt: skip


@pytest.mark.parametrize("args", DRY_RUNS, ids=["bracket", "probe", "lightfield"])
def test_dry_run_json_is_one_document(capsys, tmp_path, args):
    args = [a if a not in ("B", "P", "L") else str(tmp_path / a) for a in args]
    assert main([*args, "--dry-run", "--json", "--time-scale", "0", "--sim-size", "64x48"]) == 0
    out = capsys.readouterr()
    (doc,) = _json_lines(out.out)
    assert doc["plan"]["name"] == args[1] and doc["shots"]
    assert doc["estimate"]["total_s"] > 0 and doc["estimate"]["disk_bytes"] > 0
    assert all("/" in s["exposure_time"] or s["exposure_time"].isdigit() for s in doc["shots"])
    assert not any(tmp_path.iterdir())  # a dry run writes nothing


def test_capture_json_lines_only_on_stdout(tmp_path):
    r = _rig("capture", "bracket", str(tmp_path / "b"), "--camera", "sim:", "--times",
             "1/1000,1/60", "--time-scale", "0", "--sim-size", "64x48", "--json")  # fmt: skip
    assert r.returncode == 0, r.stderr
    events = _json_lines(r.stdout)
    assert [e["event"] for e in events if e["event"] == "saved"] == ["saved", "saved"]
    assert events[-1] == {"event": "complete", "dir": str(tmp_path / "b")}
    assert "done" in r.stderr  # the human summary goes to stderr


@pytest.fixture(scope="module")
def bracket_session(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("json") / "b"
    r = _rig("capture", "bracket", str(out), "--camera", "sim:", "--times",
             "1/2000,1/250,1/30", "--time-scale", "0", "--sim-size", "96x64")  # fmt: skip
    assert r.returncode == 0, r.stderr
    return out


def test_merge_json(bracket_session, tmp_path):
    r = _rig("merge", str(bracket_session), "-o", str(tmp_path / "m.exr"), "--json")
    assert r.returncode == 0, r.stderr
    (doc,) = _json_lines(r.stdout)
    assert doc["position"] == "here" and doc["frames"] == 3
    assert doc["output"] == str(tmp_path / "m.exr") and doc["width"] == 96
    assert doc["times"] == ["1/2000", "1/250", "333/10000"]  # the camera's exact 1/30


@pytest.mark.slow  # merge, previews and the report in a child process
def test_report_json(bracket_session):
    r = _rig("report", str(bracket_session), "--process", "--json")
    assert r.returncode == 0, r.stderr
    lines = _json_lines(r.stdout)
    stages = [e for e in lines if e.get("event") == "stage"]
    assert {e["stage"] for e in stages} >= {"merge", "previews", "report"}
    assert {e["status"] for e in stages} >= {"start", "done"}
    doc = lines[-1]
    assert doc["report"].endswith("report.html") and Path(doc["report"]).is_file()
    assert [s["name"] for s in doc["stages"]] == ["merge", "previews", "report"]
    assert doc["failed"] is False


@pytest.mark.slow
def test_demo_json(tmp_path):
    r = _rig("demo", str(tmp_path / "d"), "--size", "96x64", "--time-scale", "0", "--json")
    assert r.returncode == 0, r.stderr
    lines = _json_lines(r.stdout)
    doc = lines[-1]
    assert doc["event"] == "demo" and Path(doc["report"]).is_file()
    assert [s["name"] for s in doc["stages"]] == ["merge", "probe", "previews", "viewer", "report"]
    assert any(e.get("event") == "saved" for e in lines)
    assert "rig demo" in r.stderr  # the table went to stderr


# ---------------------------------------------------------------- RIG_* variables


def test_every_device_option_reads_its_variable():
    names = {"--camera": "RIG_CAMERA", "--motion": "RIG_MOTION", "--profile": "RIG_PROFILE"}
    seen = set()
    for path, cmd in walk():
        for p in getattr(cmd, "params", []):
            for opt in getattr(p, "opts", []):
                if opt in names:
                    seen.add(opt)
                    assert p.envvar == names[opt], f"{' '.join(path)} {opt}"
    assert seen == set(names)


def test_variables_stand_in_for_the_options(capsys, tmp_path):
    env = {"RIG_CAMERA": "sim:", "RIG_MOTION": "sim://grbl", "RIG_PROFILE": TURNTABLE}
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        assert main(["camera", "info", "--json"]) == 0
        assert json.loads(capsys.readouterr().out)["model"]
        assert main(["capture", "probe", str(tmp_path / "p"), "--times", "1/60",
                     "--dry-run", "--json"]) == 0  # fmt: skip
        assert json.loads(capsys.readouterr().out)["positions"] == ["az000", "az090"]
        os.environ["RIG_MOTION"] = "sim://grbl?scale=0.01"
        assert main(["motion", "info", "--json"]) == 0
        assert json.loads(capsys.readouterr().out)["axes"]["azimuth"]["unit"] == "deg"
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


# ---------------------------------------------------------------- help, version, required


def test_version_and_short_help(capsys):
    from rig import __version__

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"hdrig {__version__}"
    assert main(["capture", "probe", "-h"]) == 0
    assert "Usage: rig capture probe" in " ".join(capsys.readouterr().out.split())


def _help(path: tuple[str, ...], capsys) -> str:
    assert main([*path[1:], "--help"]) == 0
    return " ".join(capsys.readouterr().out.split())


def test_every_help_has_an_example_that_names_real_flags(capsys, monkeypatch):
    """Each help screen shows ``Example: rig ...``; its flags are that command's own."""
    import re

    monkeypatch.setenv("COLUMNS", "200")
    for path, _ in walk():
        text = _help(path, capsys)
        assert "Example:" in text, f"{' '.join(path)} --help has no example"
        example = text.split("Example:", 1)[1].split("╭", 1)[0]  # up to the options panel
        assert "rig " in example, f"{' '.join(path)}: the example runs no rig command"
        for run in re.findall(r"rig ((?:[a-z][\w-]*\s?)+)[^;]*", example):
            hit = find(run.split())
            if hit is None:
                continue
            sub, subcmd = hit
            if getattr(subcmd, "commands", None):
                continue
            call = example[example.index("rig " + run.split()[0]) :].split(";")[0]
            for flag in re.findall(r"(?<![\w-])(--[a-z][\w-]*)", call):
                if flag in options(subcmd) | {"--help"}:
                    continue
                assert False, f"{' '.join(path)} example: {' '.join(sub)} has no {flag}"


def test_options_required_in_fact_are_marked_required():
    """Probe and light-field captures need a rig: --motion and --profile say so."""
    for name in ("probe", "lightfield"):
        _, cmd = find(["capture", name])
        required = {p.opts[0] for p in cmd.params if getattr(p, "required", False)}
        assert {"--camera", "--motion", "--profile"} <= required, name


def test_missing_rig_is_a_usage_error_naming_the_variable(capsys, tmp_path):
    assert main(["capture", "probe", str(tmp_path / "p"), "--camera", "sim:"]) == 2
    err = capsys.readouterr().err
    assert "--motion" in err and "RIG_MOTION" in err


def test_frame_check_needs_no_flag_to_check_a_probe():
    _, cmd = find(["camera", "frame-check"])
    probe = next(p for p in cmd.params if "--probe" in p.opts)
    assert probe.default is True


# ---------------------------------------------------------------- warnings


def test_third_party_warnings_do_not_reach_the_terminal(tmp_path):
    """All-white frames cannot constrain a response: one line saying what ran instead.

    (They used to reach scipy's sparse solver, which warned MatrixRankWarning; the
    response now refuses too few code levels before solving, and names its fallback.)
    """
    import cv2

    frames = []
    for k in (1, 2):
        p = tmp_path / f"white{k}.png"
        cv2.imwrite(str(p), np.full((24, 32, 3), 255, np.uint8))
        frames.append(str(p))
    r = _rig("response", *frames, "--times", "1/100,1/25", "-o", str(tmp_path / "r.csv"),
             "--sampling", "pixels", "--method", "debevec1997")  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "Warning" not in r.stderr and ".py:" not in r.stderr, r.stderr
    (line,) = r.stderr.splitlines()
    assert line.startswith("warning: ") and "the sRGB curve was used" in line


def test_a_third_party_warning_is_one_note_and_a_log_record(capsys, caplog):
    import logging

    from rig.cli import main as cli_main

    class MatrixRankWarning(UserWarning):  # as scipy.sparse.linalg names it
        pass

    MatrixRankWarning.__module__ = "scipy.sparse.linalg._dsolve.linsolve"
    cli_main._notes_shown.clear()
    with caplog.at_level(logging.INFO, logger="rig.warnings"):
        for _ in range(2):
            cli_main.show_warning(MatrixRankWarning("Matrix is exactly singular"),
                                  MatrixRankWarning, "/site-packages/scipy/x.py", 7)  # fmt: skip
    err = capsys.readouterr().err
    assert err.count("note: a least-squares solve had too little independent data") == 1
    assert "Warning" not in err and ".py:" not in err
    assert "MatrixRankWarning: Matrix is exactly singular" in caplog.text  # for who asks


def test_own_warnings_print_as_one_line(capsys):
    from pipeline.io.errors import ImageReadWarning
    from rig.cli.main import show_warning

    with warnings.catch_warnings():
        show_warning(ImageReadWarning("a.png: the decoder\nreported: x"), ImageReadWarning,
                     "/x/pipeline/io/images.py", 1)  # fmt: skip
        show_warning(FutureWarning("cast"), FutureWarning, "/site-packages/scipy/a.py", 3)
    err = capsys.readouterr().err
    assert err.strip() == "warning: a.png: the decoder reported: x"

"""RAW from ``rig capture`` and sessions that process without a recoverable response.

Issue 19 item 2: ``--format raw|jpeg|raw+jpeg`` (default raw+jpeg where the body offers
RAW, through each vendor's own format table), merges of captured sessions from linear
raw data, and single-exposure JPEG light fields processable with ``--response``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rig.camera_url import open_camera
from rig.cli.main import main
from rig.devices import PtpCamera
from rig.errors import LimitError
from rig.plans import Exposure
from rig.response import session_response, srgb_response
from simulators.clock import Clock
from simulators.ptp import SimulatedCamera

ROOT = Path(__file__).resolve().parents[2]
GANTRY = ROOT / "examples" / "profiles" / "gantry_xy.toml"
SIM = ["--time-scale", "0", "--sim-size", "96x64"]
EXTS = {"sim:": ".dng", "sim:canon-eos": ".cr2", "sim:nikon": ".nef", "sim:sony": ".arw"}


def _files(out: Path) -> list[str]:
    return sorted(p.suffix for p in (out / "frames" / "here").iterdir())


@pytest.mark.parametrize(
    ("camera", "fmt"),
    [("sim:", f) for f in ("auto", "raw", "jpeg", "raw+jpeg")]
    + [(c, f) for c in ("sim:canon-eos", "sim:nikon", "sim:sony") for f in ("auto", "raw", "jpeg")],
)
def test_format_chooses_the_files_of_every_shot(tmp_path, capsys, camera, fmt) -> None:
    out = tmp_path / "s"
    args = ["capture", "bracket", str(out), "--camera", camera, "--format", fmt, *SIM]
    assert main([*args, "--times", "1/250"]) == 0, capsys.readouterr().err
    raw = EXTS[camera]
    expected = {"auto": [raw, ".jpg"], "raw+jpeg": [raw, ".jpg"], "raw": [raw], "jpeg": [".jpg"]}
    assert _files(out) == sorted(expected[fmt])
    recorded = json.loads((out / "session.json").read_text())["devices"]["format"]
    assert recorded == ("raw+jpeg" if fmt == "auto" else fmt)


def test_raw_only_session_meters_from_jpeg_test_shots(tmp_path, capsys) -> None:
    """--bracket auto needs a JPEG to meter; a RAW-only body shoots its test shots in JPEG."""
    out = tmp_path / "s"
    rc = main(["capture", "bracket", str(out), "--camera", "sim:sony", "--format", "raw", *SIM])
    assert rc == 0, capsys.readouterr().err
    assert set(_files(out)) == {".arw"}


def test_unknown_format_is_refused(tmp_path, capsys) -> None:
    rc = main(["capture", "bracket", str(tmp_path / "s"), "--camera", "sim:", "--format", "tiff"])
    assert rc == 2
    assert "--format 'tiff': choose one of auto, raw+jpeg, raw, jpeg" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()


def test_standard_body_left_on_jpeg_fails_a_raw_jpeg_session_loudly() -> None:
    """A standard body (no format table hdrig may set) keeps its own image quality for
    RAW+JPEG: a shot without the RAW file is refused, not silently merged from JPEG."""
    sim = SimulatedCamera(clock=Clock(0.0))
    ptp = open_camera("sim:", simulator=sim)
    ptp.set_raw_property(0x5004, 2)  # the operator left it on JPEG fine
    camera = PtpCamera(ptp)  # as a real body: hdrig does not know its 0x5004 codes
    try:
        assert camera.set_image_format("auto") == "raw+jpeg"  # it lists DNG
        camera.apply(Exposure(camera.allowed_exposure_times()[30]))
        with pytest.raises(LimitError, match=r"wrote IMG_0001\.JPG for a RAW\+JPEG session"):
            camera.trigger()
        camera.set_image_format("raw")  # InitiateCapture asks for the DNG itself
        kinds = sorted(o.filename.rsplit(".", 1)[1] for o in camera.trigger())
        assert kinds == ["DNG"]
    finally:
        camera.close()


def test_srgb_response_is_the_iec_curve() -> None:
    curve = srgb_response()
    lut = curve.lut(0)
    assert lut[0] == 0 and lut[255] == pytest.approx(1.0)
    assert lut[10] == pytest.approx(10 / 255 / 12.92)
    assert lut[128] == pytest.approx(((128 / 255 + 0.055) / 1.055) ** 2.4)
    assert session_response("auto") == "auto" and session_response("linear") == "linear"


def test_response_file_and_bad_response(tmp_path) -> None:
    table = tmp_path / "gamma.npy"
    np.save(table, (np.arange(256) / 255.0) ** 2.2)
    curve = session_response(str(table))
    assert curve.lut(2)[255] == pytest.approx(1.0)
    from rig.errors import ConfigError

    with pytest.raises(ConfigError, match="not one of auto, srgb, linear and not a file"):
        session_response("gamma2")
    bad = tmp_path / "bad.csv"
    bad.write_text("1,2\n3\n")
    with pytest.raises(ConfigError, match="cannot use it as a response"):
        session_response(str(bad))


@pytest.mark.slow
def test_single_exposure_jpeg_light_field_processes_with_response_srgb(tmp_path, capsys) -> None:
    out = tmp_path / "lf"
    args = [
        "capture", "lightfield", str(out), "--camera", "sim:", "--motion", "sim://grbl",
        "--profile", str(GANTRY), "--nx", "3", "--ny", "2", "--spacing", "10",
        "--times", "1/60", "--format", "jpeg", *SIM,
    ]  # fmt: skip
    assert main(args) == 0, capsys.readouterr().err
    capsys.readouterr()
    refocused = tmp_path / "near.exr"
    refocus = ["lightfield", "refocus", str(out), "--alpha", "0.5", "-o", str(refocused)]
    # one exposure, JPEG only: no response can be recovered, and the message says what to do
    assert main(refocus) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "has one exposure and no raw file" in err and "--response srgb" in err
    assert main([*refocus, "--response", "srgb"]) == 0, capsys.readouterr().err
    assert refocused.exists()
    info = json.loads((out / "derived" / "merged" / "r00c00.json").read_text())
    assert info["response"].startswith("srgb")
    # the report's processing takes the same option
    assert main(["report", str(out), "--response", "srgb"]) == 2  # without --process
    assert "add --process" in capsys.readouterr().err
    for p in (out / "derived" / "merged").iterdir():
        p.unlink()
    assert main(["report", str(out), "--process", "--response", "srgb"]) == 0
    assert (out / "derived" / "lightfield" / "refocus_near.exr").exists()


@pytest.mark.slow
def test_default_raw_jpeg_session_merges_from_raw(tmp_path, capsys) -> None:
    out = tmp_path / "b"
    rc = main(["capture", "bracket", str(out), "--camera", "sim:", "--times", "1/1000,1/60", *SIM])
    assert rc == 0, capsys.readouterr().err
    assert main(["report", str(out), "--process"]) == 0, capsys.readouterr().err
    info = json.loads((out / "derived" / "merged" / "here.json").read_text())
    assert info["response"] == "linear (raw)"

"""Capture sessions (the runner, metering, the journal) through each vendor personality.

``rig capture bracket --camera sim:VENDOR`` runs the session code unchanged on a Canon
EOS, Nikon and Sony body: every frame's files are saved once, hashed, and match the
files on disk; a metering shot's leftovers (a Sony RAW left in camera RAM) never end up
in the next shot.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from rig.cli.main import main

RAW_EXT = {"canon-eos": ".cr2", "nikon": ".nef", "sony": ".arw"}


def _saved(session: Path) -> list[dict]:
    lines = (session / "journal.jsonl").read_text().splitlines()
    return [e for e in map(json.loads, lines) if e.get("kind") == "saved"]


@pytest.mark.parametrize("vendor", ["canon-eos", "nikon", "sony"])
def test_bracket_session_through_each_vendor(vendor: str, tmp_path: Path) -> None:
    out = tmp_path / "s"
    args = ["capture", "bracket", str(out), "--camera", f"sim:{vendor}",
            "--times", "1/250,1/60,1/15", "--time-scale", "0"]  # fmt: skip
    assert main(args) == 0
    saved = _saved(out)
    assert [e["exposure"]["exposure_time"] for e in saved] == ["1/250", "1/60", "1/15"]
    files = [f for e in saved for f in e["files"]]
    assert len(files) == 6  # RAW + JPEG per frame
    assert {Path(f["file"]).suffix for f in files} == {RAW_EXT[vendor], ".jpg"}
    on_disk = sorted((out / "frames").rglob("*.*"))
    assert len(on_disk) == 6
    for f in files:
        assert hashlib.sha256((out / f["file"]).read_bytes()).hexdigest() == f["sha256"]
    session = json.loads((out / "session.json").read_text())
    assert session["devices"]["camera"]["vendor_key"] == vendor


@pytest.mark.parametrize("vendor", ["canon-eos", "nikon", "sony"])
def test_metered_bracket_leaves_nothing_behind(vendor: str, tmp_path: Path) -> None:
    out = tmp_path / "auto"
    args = ["capture", "bracket", str(out), "--camera", f"sim:{vendor}", "--time-scale", "0"]
    assert main(args) == 0
    saved = _saved(out)
    names = [f["camera_name"] for e in saved for f in e["files"]]
    stems = {n.rsplit(".", 1)[0] for n in names}
    assert len(names) == 2 * len(saved) and len(stems) == len(saved)  # one shot per frame
    assert len(sorted((out / "frames").rglob("*.*"))) == len(names)

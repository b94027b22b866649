"""The README's "In the field" commands, run as written against ``rig sim rig``.

The README's code blocks are the script: each command is taken from README.md, the
device names of the text (``usb:``, ``/dev/ttyACM0``, ``/dev/ttyUSB0``) are replaced by
the URLs ``rig sim rig`` prints, and ``RIG_TRUTH`` points ``rig report`` at the
simulator's truth. The probe must come out with a small error against the truth the
simulator rendered (two different views, not one picture twice); the light field must
have different views whose depth from focus finds the scene's three planes.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.support import SUBPROCESS_TIMEOUT

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}
#: the simulated rig's frame size and speed in these tests (small, instant)
SIM_ARGS = ["--ptpip", "127.0.0.1:0", "--time-scale", "0", "--width", "320", "--height", "240",
            "--json"]  # fmt: skip


def readme_blocks() -> list[str]:
    """The ``sh`` code blocks of the README's "In the field" section, in order."""
    text = README.read_text(encoding="utf-8")
    section = text.split("## In the field", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```sh\n(.*?)```", section, flags=re.S)


def commands(block: str) -> list[list[str]]:
    """Each command of a block as argv: continuations joined, comments dropped."""
    out: list[list[str]] = []
    pending = ""
    for line in block.splitlines():
        code = re.split(r"\s#\s|^\s*#", line, maxsplit=1)[0].rstrip()
        if not code.strip():
            continue
        pending += code
        if pending.endswith("\\"):
            pending = pending[:-1] + " "
            continue
        out.append(shlex.split(pending))
        pending = ""
    return out


def _argv(cmd: list[str], devices: dict[str, str]) -> list[str]:
    assert cmd[0] == "rig", cmd
    args = []
    for word in cmd[1:]:
        token = devices.get(word, word)
        args.append(str(ROOT / token) if token.startswith("examples/") else token)
    return [sys.executable, "-m", "rig.cli.main", *args]


def _run(argv: list[str], cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    r = subprocess.run(argv, capture_output=True, text=True, cwd=cwd, env=env,
                       timeout=SUBPROCESS_TIMEOUT, check=False)  # fmt: skip
    assert r.returncode == 0, f"{shlex.join(argv[3:])} failed ({r.returncode}):\n{r.stderr}"
    assert "Traceback" not in r.stderr and "Warning:" not in r.stderr, r.stderr
    return r


class SimRig:
    """``rig sim rig ARGS`` in a child process; its printed URLs."""

    def __init__(self, args: list[str], cwd: Path) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "rig.cli.main", *args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=cwd, env=ENV,
        )  # fmt: skip
        line = self.proc.stdout.readline()
        if not line:
            self.proc.wait(timeout=SUBPROCESS_TIMEOUT)
            raise AssertionError(f"rig sim rig printed nothing: {self.proc.stderr.read()}")
        self.where = json.loads(line)

    def stop(self) -> str:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            _, err = self.proc.communicate(timeout=SUBPROCESS_TIMEOUT)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, err = self.proc.communicate()
        return err


def _sim_line(blocks: list[str], scene: str) -> list[str]:
    """The README's ``rig sim rig --scene SCENE ...`` line as arguments after ``rig``."""
    for cmd in commands(blocks[2]):
        if cmd[:3] == ["rig", "sim", "rig"] and f"--scene={scene}" in "=".join(cmd):
            return cmd[1:]
    raise AssertionError(f"the README shows no `rig sim rig --scene {scene}`")


def _relative_difference(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).mean() / max(float(np.abs(a).mean()), 1e-12))


@pytest.mark.slow
def test_readme_probe_flow_on_the_simulated_rig(tmp_path: Path) -> None:
    from pipeline.io import read_image

    blocks = readme_blocks()
    assert len(blocks) >= 3, "In the field: probe, light-field and simulated-rig blocks"
    sim_args = _sim_line(blocks, "probe")
    rig = SimRig([*sim_args, *SIM_ARGS], tmp_path)
    try:
        truth = Path(rig.where["truth"])
        devices = {"usb:": rig.where["camera"], "/dev/ttyACM0": rig.where["motion"]}
        env = {**ENV, "RIG_TRUTH": str(truth)}
        for cmd in commands(blocks[0]):
            _run(_argv(cmd, devices), tmp_path, env)
        # the simulated-rig block's report line, as written
        report = next(c for c in commands(blocks[2]) if c[1] == "report")
        truth_arg = report[report.index("--truth") + 1]
        assert Path(tmp_path / truth_arg).resolve() == truth.resolve()
        _run(_argv(report, devices), tmp_path, ENV)
    finally:
        err = rig.stop()
    assert rig.proc.returncode == 0 and "stopping the simulated rig" in err, err
    derived = tmp_path / "SHOOT1" / "derived"
    az0, _ = read_image(derived / "merged" / "az000.exr")
    az90, _ = read_image(derived / "merged" / "az090.exr")
    # two views of one world: the turntable turned between them
    assert _relative_difference(az0[..., :3], az90[..., :3]) > 0.05
    probe = json.loads((derived / "probe" / "probe.json").read_text())
    err = probe["truth_error"]
    assert err["coverage"] > 0.9
    assert err["median_stops"] < 0.15 and err["p95_stops"] < 1.0, err
    stages = {s["name"]: s for s in json.loads((derived / "stages.json").read_text())}
    assert "median |log2|" in stages["probe"]["error"]
    page = (derived / "report.html").read_text()
    assert "Against the simulator&#x27;s truth" in page or "Against the simulator's truth" in page
    assert "merge az090" in page and (derived / "viewer.html").is_file()


@pytest.mark.slow
def test_readme_lightfield_flow_on_the_simulated_rig(tmp_path: Path) -> None:
    from pipeline.io import read_image

    blocks = readme_blocks()
    rig = SimRig([*_sim_line(blocks, "lightfield"), *SIM_ARGS], tmp_path)
    try:
        devices = {"usb:": rig.where["camera"], "/dev/ttyUSB0": rig.where["motion"]}
        env = {**ENV, "RIG_TRUTH": rig.where["truth"]}
        ran = [_run(_argv(cmd, devices), tmp_path, env) for cmd in commands(blocks[1])]
    finally:
        err = rig.stop()
    assert rig.proc.returncode == 0, err
    assert any("refocus" in r.args for r in ran)
    grid = tmp_path / "GRID1"
    merged = grid / "derived" / "merged"
    views = {p.stem: read_image(p)[0][..., :3] for p in sorted(merged.glob("r*c*.exr"))}
    assert len(views) == 9
    # different views: the gantry moved the camera between them
    assert _relative_difference(views["r00c00"], views["r02c02"]) > 0.05
    assert _relative_difference(views["r00c00"], views["r00c02"]) > 0.05
    # depth from focus finds the scene's three planes (0.6, 1 and 2 m)
    depth, _ = read_image(grid / "derived" / "lightfield" / "depth.exr")
    d = depth[..., 0][depth[..., 1] > 0] if depth.shape[-1] > 1 else depth[..., 0].ravel()
    for plane in (600.0, 1000.0, 2000.0):
        near = np.abs(d / plane - 1) < 0.1
        assert near.mean() > 0.05, f"no depth near the {plane:g} mm plane"
    refocus = grid / "refocus_1m.json"
    info = json.loads(refocus.read_text())
    assert info["views"] == 9 and info["depth_mm"] == pytest.approx(1000.0)


def test_readme_blocks_parse() -> None:
    """The three blocks exist and name only devices the flow tests replace."""
    blocks = readme_blocks()
    probe, grid, sim = (commands(b) for b in blocks[:3])
    assert [c[:3] for c in probe if c[1] == "capture"] == [["rig", "capture", "probe"]] * 2
    assert any(c[:3] == ["rig", "capture", "lightfield"] for c in grid)
    assert any(c[:3] == ["rig", "lightfield", "refocus"] for c in grid)
    assert [c[3:5] for c in sim if c[1:3] == ["sim", "rig"]] == [
        ["--scene", "probe"],
        ["--scene", "lightfield"],
    ]
    for cmd in probe + grid:
        for token in cmd:
            assert not token.startswith("/dev/") or token in ("/dev/ttyACM0", "/dev/ttyUSB0")

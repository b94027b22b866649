"""What a demanding new user hit in the device and tone-mapping commands (QA pass).

Each test pins one fix: one clear error line with exit status 2 and nothing written,
names printed as they are, and the simulators' options spelled like the rest of ``rig``.
"""

import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rig.cli.main import main
from tests.support import SUBPROCESS_TIMEOUT

ROOT = Path(__file__).resolve().parents[2]
TURNTABLE = str(ROOT / "examples" / "profiles" / "turntable.toml")
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


def _squash(text: str) -> str:
    """Text without whitespace: rich wraps long lines at spaces when not on a terminal."""
    return "".join(text.split())


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ---------------------------------------------------------------- rig sim motion


@pytest.mark.parametrize("addr", ["127.0.0.1:99999", "127.0.0.1:-1", "abc", "host:http"])
def test_sim_motion_bad_socket_is_one_line(capsys, addr):
    assert main(["sim", "motion", "--socket", addr]) == 2
    err = capsys.readouterr().err
    assert "--socket" in err and "HOST:PORT" in err and "Traceback" not in err


def test_sim_motion_negative_time_scale_is_one_line(capsys):
    assert main(["sim", "motion", "--time-scale", "-1"]) == 2
    assert "--time-scale must be >= 0" in capsys.readouterr().err


def test_sim_motion_link_needs_a_pty(capsys, tmp_path):
    args = ["sim", "motion", "--socket", "127.0.0.1:0", "--link", str(tmp_path / "tty")]
    assert main(args) == 2
    assert "cannot go with --socket" in capsys.readouterr().err


def test_sim_motion_port_taken_is_one_line(capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert main(["sim", "motion", "--socket", f"127.0.0.1:{port}"]) == 2
    err = capsys.readouterr().err
    assert f"cannot listen on 127.0.0.1:{port}" in err and "port 0" in err


def test_sim_motion_port_zero_prints_the_real_port_and_takes_time_scale():
    """``--time-scale`` (as in ``rig sim camera`` and ``rig capture``) and port 0."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "rig.cli.main", "sim", "motion", "--socket", "127.0.0.1:0",
         "--time-scale", "0.01", "--profile", TURNTABLE],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=ENV,
    )  # fmt: skip
    try:
        line = proc.stdout.readline().strip()
        assert line.startswith("simulated GRBL on socket://127.0.0.1:"), line
        url = line.split()[-1]
        assert not url.endswith(":0")
        r = subprocess.run(
            [sys.executable, "-m", "rig.cli.main", "motion", "info", "--motion", url,
             "--profile", TURNTABLE],
            capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT, cwd=ROOT, check=False,
        )  # fmt: skip
        assert r.returncode == 0, r.stderr
        assert "state:     Idle" in r.stdout
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=SUBPROCESS_TIMEOUT)
        assert f"--motion {url}" in err and "stopping" in err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


# ---------------------------------------------------------------- rig sim camera


@pytest.mark.parametrize("speed", ["0", "-3"])
def test_sim_camera_bad_link_speed(capsys, speed):
    assert main(["sim", "camera", "--ptpip", "127.0.0.1:0", "--link-speed", speed]) == 2
    assert "--link-speed must be > 0 MB/s" in capsys.readouterr().err


def test_sim_camera_port_taken_has_no_errno_prefix(capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert main(["sim", "camera", "--ptpip", f"127.0.0.1:{port}", "--scene", "pattern"]) == 2
    err = capsys.readouterr().err
    assert "[Errno" not in err and "127.0.0.1:0 picks a free port" in err


def test_slow_link_camera_serves_and_a_shot_downloads(tmp_path):
    """``--link-speed`` models a slow link; a shot still arrives whole."""
    port = _free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "rig.cli.main", "sim", "camera", "--ptpip",
         f"127.0.0.1:{port}", "--time-scale", "0", "--width", "64", "--height", "48",
         "--link-speed", "5"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=ENV,
    )  # fmt: skip
    try:
        url = proc.stdout.readline().strip()
        assert url == f"ptpip://127.0.0.1:{port}", proc.stderr.read()
        out = tmp_path / "shots"
        r = subprocess.run(
            [sys.executable, "-m", "rig.cli.main", "camera", "shoot", "--camera", url,
             "--times", "1/250", "-o", str(out)],
            capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT, cwd=ROOT, check=False,
        )  # fmt: skip
        assert r.returncode == 0, r.stderr
        files = list(out.iterdir())
        assert len(files) == 1 and files[0].stat().st_size > 0
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=SUBPROCESS_TIMEOUT)


# ---------------------------------------------------------------- rig camera


def test_camera_shoot_bad_times_names_the_option_and_writes_nothing(capsys, tmp_path):
    out = tmp_path / "never"
    assert main(["camera", "shoot", "--camera", "sim:", "--times", "1/60,abc", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--times '1/60,abc'" in err and "'abc'" in err
    assert not out.exists()


def test_camera_shoot_prints_file_names_verbatim(capsys, tmp_path):
    out = tmp_path / "a :x: [b]dir[/b]"
    assert main(["camera", "shoot", "--camera", "sim:", "--times", "1/250", "-o", str(out)]) == 0
    text = _squash(capsys.readouterr().out)
    assert "saved" in text and _squash(":x: [b]dir[/b]") in text


# ---------------------------------------------------------------- rig tonemap


def test_tonemap_prints_output_names_verbatim(capsys, tmp_path):
    from pipeline.io import write_image

    src = tmp_path / "in.exr"
    ramp = np.linspace(0.01, 50.0, 16 * 8 * 3, dtype=np.float32).reshape(8, 16, 3)
    write_image(src, ramp)
    out = tmp_path / "tone :x: [b]map[/b].png"
    assert main(["tonemap", str(src), "-o", str(out)]) == 0
    assert out.exists()
    assert _squash(f"wrote {out}") in _squash(capsys.readouterr().out)


def test_tonemap_list_has_no_markup(capsys):
    assert main(["tonemap", "--list"]) == 0
    text = capsys.readouterr().out
    assert "reinhard-global" in text and "[bold]" not in text


# ---------------------------------------------------------------- rig capture progress


@pytest.mark.parametrize("width", [50, 60, 80, 120])
def test_capture_progress_never_folds_a_column(monkeypatch, width):
    """On an 80-column terminal "412.3/825.2 kB" was folded onto two lines; now the
    bar and the note give way (cut), every row stays one line, the byte count whole."""
    import io

    from rich.console import Console

    import rig.cli.capture as capture

    buf = io.StringIO()
    monkeypatch.setattr(capture, "_console", Console(file=buf, width=width, color_system=None))
    with capture._Display(as_json=False, total_positions=2, shots_hint=14) as display:
        display({"event": "move", "position": "probe-az090", "target": "A=90.000"})
        display({"event": "expose", "position": "probe-az090", "index": 3, "exposure": "1/250"})
        display({"event": "download", "total": 825_165, "done": 412_300,
                 "frame": "probe-az090/b03-1_250s.dng"})  # fmt: skip
    lines = [line for line in buf.getvalue().splitlines() if line.strip()]
    final = lines[-3:]  # the last frame of the three bars
    assert [line.split()[0] for line in final] == ["frames", "positions", "download"]
    assert all(len(line) <= width for line in final)
    assert "412.3/825.2 kB" in final[2]

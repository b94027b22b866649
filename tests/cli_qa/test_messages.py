"""Errors point to real things: every message that names a command or a flag is checked.

The walk reads every string the product code can print (the string constants and
f-string texts of ``rig``, ``drivers``, ``pipeline`` and ``simulators``, docstrings left
out), finds each ``rig COMMAND ...`` it names and each ``--flag``, and checks them
against the real command tree: the command exists, and a flag named after it is one of
its options (a flag named alone exists on some command). Then the three messages the
field found wrong are run for real.
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rig.cli.main import main
from tests.cli_qa.cli_tree import all_options, find, options, rig_command
from tests.support import SUBPROCESS_TIMEOUT

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("rig", "drivers", "pipeline", "simulators")
#: other programs whose flags messages quote (gphoto2 for the simulated camera, pip, dask)
FOREIGN = ("gphoto2", "pip ", "apt-get", "python ", "dask ")
#: where one alternative of a message ends and the next begins: a flag after one of
#: these belongs to no command named before it ("rig motion set-origin, or --accept-...")
CLAUSE = re.compile(r";|, or |\bor\b|\(|\)|: ")
#: the pipeline's own no-ball hint, which it cannot know the command of: every rig path
#: that can meet it replaces it (rig.stages.ball_advice; checked below)
REPLACED = {"--center", "--radius"}

_COMMAND = re.compile(r"\brig ((?:[a-z][a-z-]*)(?: [a-z][a-z-]*)*)")
_FLAG = re.compile(r"(?<![\w-])(--[a-z][a-z0-9-]*)")


def _texts(tree: ast.AST) -> list[tuple[int, str]]:
    """Every string constant and f-string (placeholders as ``{}``), docstrings left out."""
    docstrings = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = getattr(node, "body", [])
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                docstrings.add(id(body[0].value))
    out = []
    inner = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.JoinedStr):
            parts = []
            for v in node.values:
                if isinstance(v, ast.Constant):
                    inner.add(id(v))
                    parts.append(str(v.value))
                else:
                    parts.append("{}")
            out.append((node.lineno, "".join(parts)))
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Constant)
            and isinstance(node.value, str)
            and id(node) not in docstrings
            and id(node) not in inner
        ):
            out.append((node.lineno, node.value))
    return out


def messages() -> list[tuple[str, str]]:
    found = []
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"))
            rel = path.relative_to(ROOT)
            for line, text in _texts(tree):
                if "rig " in text or "--" in text:
                    found.append((f"{rel}:{line}", text))
    return found


def problems_in(text: str) -> list[str]:
    """What in one message names a command or flag that does not exist."""
    out = []
    top = set(rig_command().commands)
    refs = []
    for m in _COMMAND.finditer(text):
        words = m.group(1).split()
        quoted = m.start() > 0 and text[m.start() - 1] == "`"
        if words[0] not in top:
            if quoted:
                out.append(f"`rig {words[0]}` is no command")
            continue
        path, cmd = find(words)
        if getattr(cmd, "commands", None) and len(words) > len(path) - 1:
            nxt = words[len(path) - 1]
            out.append(f"{' '.join(path)} has no command {nxt!r}")
        refs.append((m.start(), path, cmd))
    everything = all_options() | {"--help"}
    for m in _FLAG.finditer(text):
        flag = m.group(1)
        before = text[: m.start()]
        if any(before.rfind(prog) > before.rfind("rig ") for prog in FOREIGN):
            continue
        if flag in REPLACED:
            continue
        owner = [r for r in refs if r[0] < m.start() and not CLAUSE.search(text[r[0] : m.start()])]
        if owner:
            path, cmd = owner[-1][1], owner[-1][2]
            if not getattr(cmd, "commands", None) and flag not in options(cmd) | {"--help"}:
                out.append(f"{' '.join(path)} has no {flag}")
        elif flag not in everything:
            out.append(f"no command has {flag}")
    return out


def test_every_message_names_real_commands_and_flags():
    bad = []
    for where, text in messages():
        for problem in problems_in(text):
            bad.append(f"{where}: {problem}: {text[:120]!r}")
    assert not bad, "\n".join(bad)


def test_the_walk_catches_a_wrong_flag():
    """The check is not vacuous: the field's own mistakes are caught."""
    assert problems_in("give the ball by hand: rig probe unwrap A B --centre 1,2")
    assert problems_in("run `rig resmue S1`")
    assert problems_in("no such flag --nonexistent-flag here")
    assert not problems_in("rig probe unwrap a.exr --azimuths 0,90 --ball 1,2,3 -o p.exr")


# ---------------------------------------------------------------- the three from the field


def test_no_ball_error_names_the_ball_flag(capsys, tmp_path):
    from pipeline.io import write_image

    noise = tmp_path / "noise.exr"  # texture everywhere, no ball's outline
    rng = np.random.default_rng(3)
    write_image(noise, rng.uniform(0.1, 1.0, (96, 128, 3)).astype(np.float32))
    assert main(["probe", "unwrap", str(noise), "-o", str(tmp_path / "p.exr")]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "no mirror ball found" in err and "--ball X,Y,R" in err
    assert "--center" not in err and "--radius" not in err
    assert not problems_in(err)


@pytest.mark.slow  # a capture, then a report that fails in a child process
def test_no_ball_in_a_session_names_a_command_that_runs(tmp_path):
    """A probe session shot at a sky with no ball: the advice is a real command."""
    session = tmp_path / "noball"
    cap = subprocess.run(
        [sys.executable, "-m", "rig.cli.main", "capture", "bracket", str(session),
         "--camera", "sim:", "--times", "1/2000,1/250", "--time-scale", "0",
         "--sim-size", "96x64"],
        capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT, check=False,
    )  # fmt: skip
    assert cap.returncode == 0, cap.stderr
    import json

    info = json.loads((session / "session.json").read_text())
    info["plan"] = {"name": "probe", "policy": {"times": ["1/2000", "1/250"]},
                    "azimuths": [0.0]}  # fmt: skip
    (session / "session.json").write_text(json.dumps(info))
    r = subprocess.run(
        [sys.executable, "-m", "rig.cli.main", "report", str(session), "--process"],
        capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT, check=False,
    )  # fmt: skip
    assert r.returncode == 2
    err = " ".join(r.stderr.split())
    assert "no mirror ball found" in err and "rig probe unwrap" in err and "--ball X,Y,R" in err
    assert "the report shows what was done and what failed" in err
    assert not problems_in(err.split("error:", 1)[1])
    page = (session / "derived" / "report.html").read_text()
    assert "A processing stage failed" in page and "no mirror ball found" in page


def test_read_only_output_says_nothing_was_started(capsys, tmp_path):
    import os

    parent = tmp_path / "ro"
    parent.mkdir()
    out = parent / "S1"
    out.mkdir()
    os.chmod(out, 0o555)
    try:
        if os.access(out, os.W_OK):
            pytest.skip("running as a user who can write anywhere (root)")
        code = main(["capture", "bracket", str(out), "--camera", "sim:", "--times", "1/60",
                     "--time-scale", "0", "--sim-size", "32x24"])  # fmt: skip
    finally:
        os.chmod(out, 0o755)
    err = " ".join(capsys.readouterr().err.split())
    assert code == 2
    assert "rig resume" not in err and "no session was started" in err


def test_read_only_advice_when_the_session_cannot_be_created(capsys, tmp_path, monkeypatch):
    """As root a read-only directory is writable; a create that fails is the same case."""
    from rig.errors import StorageError
    from rig.journal import CaptureDir

    def refuse(self, info):
        raise StorageError(f"cannot write {self.root}/session.json: read-only file system")

    monkeypatch.setattr(CaptureDir, "create", refuse)
    out = tmp_path / "S1"
    code = main(["capture", "bracket", str(out), "--camera", "sim:", "--times", "1/60",
                 "--time-scale", "0", "--sim-size", "32x24"])  # fmt: skip
    err = " ".join(capsys.readouterr().err.split())
    assert code == 2 and "read-only" in err
    assert "rig resume" not in err and "no session was started" in err


def test_tampered_frame_resume_names_the_frame_and_the_file(tmp_path):
    session = tmp_path / "b"
    base = [sys.executable, "-m", "rig.cli.main"]
    opts = ["--time-scale", "0"]
    cap = subprocess.run(
        [*base, "capture", "bracket", str(session), "--camera", "sim:", "--times",
         "1/1000,1/250", "--sim-size", "48x32", *opts],
        capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT, check=False,
    )  # fmt: skip
    assert cap.returncode == 0, cap.stderr
    victim = session / "frames" / "here" / "1.jpg"
    data = bytearray(victim.read_bytes())
    data[len(data) // 2] ^= 0xFF
    victim.write_bytes(bytes(data))
    r = subprocess.run([*base, "resume", str(session), *opts], capture_output=True, text=True,
                       timeout=SUBPROCESS_TIMEOUT, check=False)  # fmt: skip
    assert r.returncode == 0, r.stderr
    err = " ".join(r.stderr.split())
    assert "reshoot here/1: frames/here/1.jpg does not match the sha256" in err
    assert "was frames/here/1.jpg, which does not match" in err
    assert "not in the journal" not in err and "reshoot: " not in err
    assert "1 shot, 1 already there" in err

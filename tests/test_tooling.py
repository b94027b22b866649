"""The tree stays lint-clean, formatted and within its layer contracts."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(args, cwd=ROOT, capture_output=True, text=True, check=False)


def test_ruff_lint() -> None:
    r = _run(sys.executable, "-m", "ruff", "check", ".")
    assert r.returncode == 0, r.stdout + r.stderr


def test_ruff_format() -> None:
    r = _run(sys.executable, "-m", "ruff", "format", "--check", ".")
    assert r.returncode == 0, r.stdout + r.stderr


def test_import_contracts() -> None:
    exe = Path(sys.executable).with_name("lint-imports")
    if not exe.exists():
        pytest.fail("lint-imports not found next to the interpreter: pip install -e '.[test]'")
    r = _run(str(exe))
    assert r.returncode == 0, r.stdout + r.stderr


def test_cli_help() -> None:
    r = _run(sys.executable, "-m", "rig.cli.main", "--help")
    assert r.returncode == 0, r.stderr
    assert "rig" in r.stdout

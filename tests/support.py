"""Helpers shared by the tests (not fixtures: plain functions)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

IN_CI = os.environ.get("CI", "").lower() == "true"

#: wall seconds a child process (a ``rig`` command, a benchmark smoke run) may take before
#: a test calls it hung. Generous on purpose: on a loaded 2-core machine with a cold kernel
#: cache a 30 s child can take minutes, and a slow child is not a failure; a hang is.
SUBPROCESS_TIMEOUT = 300


def require_tool(name: str, *, install: str) -> str:
    """Return the path of system tool ``name``, or skip (fail when ``CI=true``).

    CI never skips silently: a missing tool there is a broken install step.
    """
    path = shutil.which(name)
    if path:
        return path
    message = f"{name} is not installed (install it with: {install})"
    if IN_CI:
        pytest.fail(f"CI=true but {message}", pytrace=False)
    pytest.skip(message)
    raise AssertionError("unreachable")


def require_module(name: str, *, install: str) -> object:
    """Import and return optional module ``name``, or skip (fail when ``CI=true``)."""
    import importlib

    try:
        return importlib.import_module(name)
    except ImportError:
        message = f"Python module {name} is not installed (install it with: {install})"
        if IN_CI:
            pytest.fail(f"CI=true but {message}", pytrace=False)
        pytest.skip(message)
        raise AssertionError("unreachable") from None


def shared_dir(name: str) -> Path:
    """A data set of the workplace's shared/ folder: beside the checkout (as CI lays it
    out), else /work/shared; the first that exists (the checkout-relative one if none).
    """
    root = Path(__file__).resolve().parents[1]
    candidates = [root.parent / "shared" / "data" / name, Path("/work/shared/data") / name]
    return next((c for c in candidates if c.is_dir()), candidates[0])


GANTRY_PROFILE = Path(__file__).resolve().parents[1] / "examples" / "profiles" / "gantry_xy.toml"


def lightfield_capture_cmd(
    out: Path, *, nx: int, ny: int, times: str, time_scale: float, json: bool = False
) -> list[str]:
    """``rig capture lightfield`` on the simulated camera and GRBL gantry, as a command.

    A 160x120 sensor and 10 mm spacing: small and fast enough to kill and resume often.
    """
    import sys

    cmd = [sys.executable, "-m", "rig.cli.main", "capture", "lightfield", str(out),
           "--camera", "sim:", "--motion", "sim://grbl", "--profile", str(GANTRY_PROFILE),
           "--nx", str(nx), "--ny", str(ny), "--spacing", "10", "--times", times,
           "--time-scale", str(time_scale), "--sim-size", "160x120"]  # fmt: skip
    return [*cmd, "--json"] if json else cmd

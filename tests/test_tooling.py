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


def test_cli_version_and_short_help() -> None:
    from importlib.metadata import version

    r = _run(sys.executable, "-m", "rig.cli.main", "--version")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"hdrig {version('hdrig')}"
    r = _run(sys.executable, "-m", "rig.cli.main", "-h")
    assert r.returncode == 0 and "Usage:" in r.stdout and "--version" in r.stdout, r.stderr


def _quick_start() -> list[str]:
    """The README's quick-start commands, found the way .ci/run finds them."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = text.split("## Quick start", 1)[1].split("```sh", 1)[1].split("```", 1)[0]
    return [line for line in block.splitlines() if line.strip()]


def test_readme_quick_start_is_two_venv_commands_that_ci_runs() -> None:
    demo, tests = _quick_start()
    for cmd in (demo, tests):  # PEP 668: never the system interpreter's pip
        assert cmd.startswith("python3 -m venv .venv && .venv/bin/pip install -e ")
        assert "python3 -m pip" not in cmd and " pip install" not in cmd.replace(
            ".venv/bin/pip install", ""
        )
    assert demo.endswith("&& .venv/bin/rig demo")
    assert "'.[test]' -c requirements-test.txt" in tests and "-m pytest" in tests
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert "README.md" in ci and "rm -rf .venv" in ci and "bash .ci/newest" in ci


def _requirement_names(specs: list[str]) -> set[str]:
    import re

    return {re.sub(r"[-_.]+", "-", re.match(r"[A-Za-z0-9_.-]+", s)[0]).lower() for s in specs}


def test_lock_pins_every_declared_dependency() -> None:
    import re
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    declared = _requirement_names(
        project["dependencies"] + project["optional-dependencies"]["test"]
    )
    lock = (ROOT / "requirements-test.txt").read_text(encoding="utf-8")
    pinned = _requirement_names(re.findall(r"^([A-Za-z0-9_.-]+)==", lock, flags=re.M))
    missing = declared - pinned
    assert not missing, f"requirements-test.txt is stale: re-run pip-compile (missing {missing})"


@pytest.mark.parametrize(
    "path", ["hdrig-demo/report.html", ".venv/bin/python", ".venv-newest/x", "bench/out/t.txt"]
)
def test_gitignore_covers_what_the_tools_write(path: str) -> None:
    r = _run("git", "check-ignore", "-q", path)
    if r.returncode == 128:
        pytest.skip("not a git checkout")
    assert r.returncode == 0, f"{path} is not ignored by .gitignore"

"""The docs inside the project stay true: every command documented, every example runs.

- ``docs/cli.md`` has a heading for every ``rig`` command and subcommand of the real
  command tree, names none that does not exist, and every ``rig ...`` line of its
  examples starts with a real command;
- every ```` ```python ```` block of ``docs/scripting.md`` runs, in order, in one
  namespace, against the simulators in a temporary directory;
- no product file cites the workplace's notes (``DESIGN.md``, ``REFERENCES.md``,
  ``STYLE.md``, ``../shared``), which are not in the repository: they cite
  ``docs/design.md`` or the outside source instead.
"""

from __future__ import annotations

import contextlib
import os
import re
from pathlib import Path

import pytest

from tests.cli_qa.cli_tree import rig_command, walk

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"

#: a heading of docs/cli.md that documents one command: ## `rig capture` / ### `rig capture probe`
_HEADING = re.compile(r"^#{2,4}\s+`(rig(?: [a-z][a-z0-9-]*)*)`\s*$", re.M)
_FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.M | re.S)


def _cli_paths() -> set[str]:
    return {" ".join(path) for path, _ in walk() if len(path) > 1}


def _documented(text: str) -> list[str]:
    return _HEADING.findall(text)


def test_cli_md_documents_every_command() -> None:
    documented = set(_documented((DOCS / "cli.md").read_text()))
    missing = sorted(_cli_paths() - documented)
    assert not missing, f"docs/cli.md has no section for: {', '.join(missing)}"


def test_cli_md_names_no_command_that_does_not_exist() -> None:
    headings = _documented((DOCS / "cli.md").read_text())
    unknown = sorted(set(headings) - _cli_paths())
    assert not unknown, f"docs/cli.md describes commands rig does not have: {unknown}"
    twice = sorted({h for h in headings if headings.count(h) > 1})
    assert not twice, f"docs/cli.md describes these twice: {twice}"


def _bad_command_lines(text: str) -> list[str]:
    """Lines of ``sh`` blocks and ``rig ...`` code spans that do not start with a command."""
    root = rig_command()
    lines = [
        line.strip()
        for lang, body in _FENCE.findall(text)
        if lang in ("sh", "bash", "")
        for line in body.splitlines()
    ]
    lines += re.findall(r"`(rig [^`]+)`", text)
    bad = []
    for line in lines:
        words = line.split()
        if not words or words[0] != "rig":
            continue
        cmd, rest = root, words[1:]
        while rest and rest[0] in getattr(cmd, "commands", {}):
            cmd, rest = cmd.commands[rest[0]], rest[1:]
        word = rest[0] if rest else ""
        is_group = bool(getattr(cmd, "commands", None))
        # a group followed by a word that is neither an option nor a placeholder
        # (COMMAND, SESSION) names a subcommand that does not exist
        if is_group and word and not word.startswith("-") and not word.isupper():
            bad.append(line)
    return bad


@pytest.mark.parametrize("name", ["cli.md", "design.md", "scripting.md"])
def test_docs_examples_start_with_real_commands(name: str) -> None:
    bad = _bad_command_lines((DOCS / name).read_text())
    assert not bad, f"docs/{name} names commands rig does not have: {bad}"


def test_command_checker_catches_a_made_up_command() -> None:
    """The checks above can fail: a made-up command and subcommand are caught."""
    text = "## `rig nosuch`\n\n```sh\nrig camera nosuch --camera sim:\nrig nosuch\n```\n"
    assert _documented(text) == ["rig nosuch"]
    assert "rig nosuch" not in _cli_paths()
    assert set(_bad_command_lines(text)) == {"rig camera nosuch --camera sim:", "rig nosuch"}
    assert _bad_command_lines("```sh\nrig capture probe S1 --camera sim:\n```\n") == []


def python_blocks(path: Path) -> list[str]:
    """The ```` ```python ```` blocks of a Markdown file, in order."""
    return [body for lang, body in _FENCE.findall(path.read_text()) if lang == "python"]


@contextlib.contextmanager
def _inside(path: Path):
    old = Path.cwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(old)


def test_scripting_md_blocks_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Every Python block of docs/scripting.md runs as written, from a checkout's root.

    The blocks run in a temporary directory that holds a link to the checkout's
    ``examples/`` (the blocks name ``examples/profiles/...`` as a user in a checkout
    would), one after the other in one namespace, against the simulators.
    """
    blocks = python_blocks(DOCS / "scripting.md")
    assert len(blocks) >= 8, "docs/scripting.md lost its examples"
    (tmp_path / "examples").symlink_to(ROOT / "examples", target_is_directory=True)
    namespace: dict[str, object] = {"__name__": "__scripting_md__"}
    with _inside(tmp_path):
        for k, code in enumerate(blocks, 1):
            try:
                exec(compile(code, f"docs/scripting.md block {k}", "exec"), namespace)
            except Exception as exc:  # name the block that failed
                raise AssertionError(f"docs/scripting.md block {k} failed: {exc!r}") from exc
    out = capsys.readouterr().out
    assert "refused:" in out  # the LimitError block printed its message
    assert (tmp_path / "probe1" / "derived" / "report.html").is_file()
    assert (tmp_path / "ring" / "derived" / "process.jsonl").is_file()


#: product files: code, examples, user docs and project files that ship in the repository
_PRODUCT = ("rig", "drivers", "pipeline", "simulators", "bench", "examples", "docs")
_TEXT = {".py", ".md", ".toml", ".txt", ".html", ".js", ".glsl", ".csv", ".json", ".rst"}
_NOTES = re.compile(r"DESIGN\.md|REFERENCES\.md|STYLE\.md|\.\./shared")


def _product_files() -> list[Path]:
    files = [ROOT / name for name in ("README.md", "CONTRIBUTING.md", "pyproject.toml")]
    for top in _PRODUCT:
        files += [
            p
            for p in (ROOT / top).rglob("*")
            if p.is_file() and p.suffix in _TEXT and "__pycache__" not in p.parts
        ]
    return files


def test_no_product_file_cites_notes_outside_the_repository() -> None:
    hits = []
    for path in _product_files():
        text = path.read_text(encoding="utf-8", errors="replace")
        for n, line in enumerate(text.splitlines(), 1):
            if _NOTES.search(line):
                hits.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
    assert not hits, "cite docs/design.md or the outside source instead:\n" + "\n".join(hits)


def test_docs_link_each_other_and_readme_links_them() -> None:
    readme = (ROOT / "README.md").read_text()
    for name in ("design.md", "cli.md", "scripting.md"):
        assert (DOCS / name).is_file()
        assert f"docs/{name}" in readme, f"README.md does not link docs/{name}"

"""The real ``rig`` command tree, for tests that check every command (help, flags, envs)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any


def rig_command() -> Any:
    """The click command ``rig`` runs (every family registered)."""
    import typer

    from rig.cli.main import _register_all, app

    _register_all()
    return typer.main.get_command(app)


def walk(
    cmd: Any = None, path: tuple[str, ...] = ("rig",)
) -> Iterator[tuple[tuple[str, ...], Any]]:
    """``(("rig", "capture", "probe"), click command)`` for the root, every group and command."""
    cmd = cmd if cmd is not None else rig_command()
    yield path, cmd
    for name, sub in sorted(getattr(cmd, "commands", {}).items()):
        yield from walk(sub, (*path, name))


def find(words: list[str]) -> tuple[tuple[str, ...], Any] | None:
    """The deepest command a word list names (``["capture", "probe", "S1"]`` -> probe)."""
    cmd = rig_command()
    path: tuple[str, ...] = ("rig",)
    for w in words:
        subs = getattr(cmd, "commands", None)
        if not subs or w not in subs:
            break
        cmd = subs[w]
        path = (*path, w)
    return (path, cmd) if len(path) > 1 else None


def options(cmd: Any) -> set[str]:
    """Every option string a command takes (``--camera``, ``-c``, ``--half``, ``--float``)."""
    out: set[str] = set()
    for p in getattr(cmd, "params", []):
        out.update(getattr(p, "opts", []))
        out.update(getattr(p, "secondary_opts", []))
    return out


def all_options() -> set[str]:
    """Every option string of every command."""
    out: set[str] = set()
    for _, cmd in walk():
        out |= options(cmd)
    return out

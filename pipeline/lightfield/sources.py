"""Where light fields come from: a small registry of sources.

A source knows how to recognise a path and load it into a :class:`LightField`. The
Stanford Light Field Archive folder is registered here; a captured grid session
(``session.json`` + journal, positions from the journal, brackets merged per position)
becomes one more entry once the session layout exists, through :func:`register_source`
and without touching the refocus code.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from pipeline.lightfield.container import LightField
from pipeline.lightfield.errors import LightFieldError, LightFieldOptionError
from pipeline.lightfield.stanford import is_stanford_folder, load_stanford


class LightFieldSource(Protocol):
    """Something that recognises a path and loads it as a light field."""

    name: str

    def accepts(self, path: Path) -> bool:
        """True when this source can load ``path``."""
        ...

    def load(self, path: Path, **options: Any) -> LightField:
        """Load ``path``; options are source-specific (response, geometry, units)."""
        ...


@dataclass(frozen=True)
class StanfordSource:
    """Stanford Light Field Archive folders (``out_{row}_{col}_{y}_{x}[_].png``)."""

    name: str = "stanford"

    def accepts(self, path: Path) -> bool:
        """A directory with Stanford view names."""
        return is_stanford_folder(path)

    def load(self, path: Path, **options: Any) -> LightField:
        """See :func:`pipeline.lightfield.stanford.load_stanford`."""
        return load_stanford(path, **options)


SOURCES: dict[str, LightFieldSource] = {"stanford": StanfordSource()}


def register_source(source: LightFieldSource) -> None:
    """Add (or replace) a source; ``open_lightfield`` tries sources in insertion order."""
    SOURCES[source.name] = source


def open_lightfield(
    path: str | os.PathLike[str], *, source: str = "auto", **options: Any
) -> LightField:
    """Load a light field from ``path`` with the named source, or the first that accepts.

    Raises
    ------
    LightFieldOptionError
        For an unknown source name.
    LightFieldError
        When no registered source recognises ``path``.
    """
    p = Path(path)
    if source != "auto":
        if source not in SOURCES:
            raise LightFieldOptionError(
                f"unknown light-field source {source!r}; have {list(SOURCES)}"
            )
        return SOURCES[source].load(p, **options)
    if not p.exists():
        raise LightFieldError(f"{p}: no such file or directory")
    for src in SOURCES.values():
        if src.accepts(p):
            return src.load(p, **options)
    hint = ""
    if (p / "session.json").exists():
        hint = (
            " It looks like a capture session: the pipeline does not read session "
            "directories; `rig lightfield` does (rig.stages.session_lightfield)."
        )
    raise LightFieldError(
        f"{p}: not a light field this version can read (sources: {', '.join(SOURCES)}).{hint}"
    )


__all__ = ["SOURCES", "LightFieldSource", "StanfordSource", "open_lightfield", "register_source"]

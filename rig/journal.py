"""The capture directory and its append-only journal.

Layout (``docs/design.md``, "The capture directory")::

    SESSION/
      session.json        plan, rig profile, devices, software versions
      journal.jsonl       append-only, fsynced: one record per step; the truth for resume
      frames/<pos>/<k>.<ext>   written to a temporary name, fsynced, renamed
      derived/            outputs of the processing stages
      orphans/            files found on disk that the journal did not vouch for

A frame is journaled only after its bytes are on disk, fsynced and hashed, so a
``saved`` record always names a complete file. A crash can leave three things behind,
and each is handled on resume: a torn last journal line (ignored, then cut off before
the next append), a temporary file (removed: it was never journaled), and a complete
frame whose ``saved`` record never made it (moved to ``orphans/`` and shot again:
it is never trusted, and never deleted).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import hashlib
import json
import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rig.errors import DataError, StorageError

FORMAT = "hdrig-session/1"
SESSION_FILE = "session.json"
JOURNAL_FILE = "journal.jsonl"
FRAMES_DIR = "frames"
DERIVED_DIR = "derived"
ORPHANS_DIR = "orphans"
TEMP_SUFFIX = ".part"


def now_iso() -> str:
    """UTC time stamp with milliseconds, ISO 8601."""
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds")


def fsync_dir(path: Path) -> None:
    """Make a rename or create inside ``path`` durable (no-op where unsupported)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def sha256_file(path: Path, *, chunk: int = 1 << 20) -> str:
    """Hex SHA-256 of a file, read in 1 MiB chunks."""
    h = hashlib.sha256()
    with path.open("rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def write_json_atomic(path: Path, data: Any) -> None:
    """Write JSON to a temporary name, fsync, rename, fsync the directory."""
    tmp = path.with_name(path.name + TEMP_SUFFIX)
    try:
        with tmp.open("w", encoding="utf-8") as f:
            json.dump(data, f, indent=2, sort_keys=True, default=str)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise _storage_error(exc, path) from exc
    fsync_dir(path.parent)


def _storage_error(exc: OSError, path: Path) -> StorageError:
    if exc.errno == errno.ENOSPC:
        return StorageError(
            errno.ENOSPC,
            f"disk full while writing {path}; everything journaled so far is kept. "
            f"Free some space, then run `rig resume {path.parent}` to continue",
        )
    return StorageError(exc.errno or 0, f"cannot write {path}: {exc.strerror or exc}")


@dataclass
class Journal:
    """Append-only JSON-lines journal, one fsync per record.

    Parameters
    ----------
    path : Path
        The ``journal.jsonl`` file.
    """

    path: Path
    records: list[dict[str, Any]] = field(default_factory=list)
    torn_tail: bool = False

    @classmethod
    def open(cls, path: Path) -> Journal:
        """Read every complete record; note (and later cut) a torn last line."""
        journal = cls(Path(path))
        if not journal.path.exists():
            return journal
        raw = journal.path.read_bytes()
        good_end = 0
        lines = raw.split(b"\n")
        for i, line in enumerate(lines):
            is_last = i == len(lines) - 1
            if not line.strip():
                good_end += len(line) + (0 if is_last else 1)
                continue
            try:
                record = json.loads(line)
                if not isinstance(record, dict) or "kind" not in record:
                    raise ValueError("not a journal record")
            except ValueError:
                if is_last or all(not rest.strip() for rest in lines[i + 1 :]):
                    journal.torn_tail = True  # a crash mid-append: drop the fragment
                    break
                raise DataError(
                    f"{journal.path}: line {i + 1} is not a journal record and is followed by "
                    "more records; the journal was edited or damaged. Move the session aside "
                    "and start a new one, or repair that line by hand"
                ) from None
            if is_last:
                journal.torn_tail = True  # complete JSON but no newline: keep, then newline
                journal.records.append(record)
                good_end = len(raw)
                break
            journal.records.append(record)
            good_end += len(line) + 1
        if journal.torn_tail:
            journal._repair(raw[:good_end])
        return journal

    def _repair(self, good: bytes) -> None:
        if good and not good.endswith(b"\n"):
            good += b"\n"
        with self.path.open("r+b") as f:
            f.truncate(0)
            f.write(good)
            f.flush()
            os.fsync(f.fileno())

    def append(self, kind: str, **data: Any) -> dict[str, Any]:
        """Append one record and fsync it before returning."""
        record = {"kind": kind, "seq": len(self.records), "t": now_iso(), **data}
        line = json.dumps(record, sort_keys=True, default=str) + "\n"
        try:
            with self.path.open("a", encoding="utf-8") as f:
                f.write(line)
                f.flush()
                os.fsync(f.fileno())
        except OSError as exc:
            raise _storage_error(exc, self.path) from exc
        self.records.append(record)
        return record

    def of_kind(self, kind: str) -> Iterator[dict[str, Any]]:
        """Records of one kind, in order."""
        return (r for r in self.records if r["kind"] == kind)


@dataclass
class CaptureDir:
    """A session directory on disk (see the module docstring for the layout)."""

    root: Path

    @property
    def session_file(self) -> Path:
        """``session.json``."""
        return self.root / SESSION_FILE

    @property
    def journal_file(self) -> Path:
        """``journal.jsonl``."""
        return self.root / JOURNAL_FILE

    @property
    def frames(self) -> Path:
        """``frames/``."""
        return self.root / FRAMES_DIR

    @property
    def derived(self) -> Path:
        """``derived/`` (made on first use)."""
        d = self.root / DERIVED_DIR
        d.mkdir(parents=True, exist_ok=True)
        return d

    def exists(self) -> bool:
        """Whether a session was started here."""
        return self.session_file.exists()

    def create(self, session: dict[str, Any]) -> None:
        """Start a new session: refuse a directory that already holds one."""
        if self.exists():
            raise DataError(
                f"{self.root} already holds a session; run `rig resume {self.root}` to finish "
                "it, or choose another output directory"
            )
        try:
            self.frames.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise _storage_error(exc, self.frames) from exc
        write_json_atomic(self.session_file, {"format": FORMAT, "created": now_iso(), **session})

    def read_session(self) -> dict[str, Any]:
        """Read ``session.json`` (a clear error when it is missing or not a session)."""
        try:
            data = json.loads(self.session_file.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise DataError(
                f"{self.root} is not an hdrig session (no {SESSION_FILE}); give the directory "
                "that `rig capture` wrote"
            ) from None
        except ValueError as exc:
            raise DataError(f"{self.session_file} is not valid JSON: {exc}") from None
        if data.get("format") != FORMAT:
            raise DataError(f"{self.session_file}: format {data.get('format')!r} is not {FORMAT!r}")
        return data

    def frame_path(self, position: str, index: int, ext: str) -> Path:
        """Where frame ``index`` of ``position`` lives, e.g. ``frames/az090/2.dng``."""
        return self.frames / position / f"{index}{ext.lower()}"

    def sweep(
        self, vouched: set[Path], moved: dict[Path, Path] | None = None
    ) -> tuple[list[Path], list[Path]]:
        """Clean up after a crash before resuming.

        Temporary files are removed (they were never journaled); complete files the
        journal does not vouch for are moved to ``orphans/`` (never trusted, never lost).
        ``moved``, when given, receives ``{orphan path: the path it was moved from}``.

        Returns
        -------
        removed, orphaned : list of Path
        """
        removed: list[Path] = []
        orphaned: list[Path] = []
        if not self.frames.exists():
            return removed, orphaned
        for path in sorted(self.frames.rglob("*")):
            if not path.is_file():
                continue
            if path.name.endswith(TEMP_SUFFIX) or path.name.startswith(".tmp"):
                path.unlink()
                removed.append(path)
            elif path.resolve() not in vouched:
                dest = self.root / ORPHANS_DIR / path.relative_to(self.frames)
                dest = _unique(dest)
                dest.parent.mkdir(parents=True, exist_ok=True)
                shutil.move(str(path), dest)
                orphaned.append(dest)
                if moved is not None:
                    moved[dest] = path.resolve()
        return removed, orphaned


def _unique(path: Path) -> Path:
    if not path.exists():
        return path
    for n in range(1, 10_000):
        candidate = path.with_name(f"{path.stem}.{n}{path.suffix}")
        if not candidate.exists():
            return candidate
    raise StorageError(errno.EEXIST, f"too many orphans named like {path}")


def free_bytes(path: Path) -> int:
    """Free bytes on the file system holding ``path`` (or its nearest existing parent)."""
    p = Path(path).resolve()
    while not p.exists():
        p = p.parent
    return shutil.disk_usage(p).free

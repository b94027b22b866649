"""Exposure times: parse list files and ``--times`` strings, match them to frames.

Accepted list-file grammar (one frame per line), covering the HDRShop / Debevec
``.hdr_image_list.txt`` files and the simpler ``name time`` lists other tools write:

* ``#`` starts a comment (whole line or trailing); blank lines are ignored;
* each entry is ``NAME TIME``: the last whitespace-separated token is the time, the
  rest is the file name (names may contain spaces);
* a time is a decimal (``0.004``, ``4e-3``), a fraction (``1/250``, ``1/2.5``) or a
  whole-seconds camera notation (``2"``, ``2s``); it must be finite and positive;
* the HDRShop header ``# Number of Images`` followed by ``#N`` is checked against the
  number of entries.

Names are matched to frames by exact file name first, then by stem: Debevec's
Memorial list names ``memorial0061.ppm`` while the distributed files are PNG.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence
from fractions import Fraction
from pathlib import Path

from pipeline.io.errors import ExposureListError

_COUNT = re.compile(r"#\s*(\d+)\s*$")


def parse_time(text: str) -> float:
    """Parse one exposure time in seconds (``1/250``, ``0.004``, ``2"``, ``2s``).

    Raises
    ------
    ExposureListError
        If the text is not a finite positive time.
    """
    raw = text.strip()
    token = raw.rstrip('"s').strip()
    try:
        if "/" in token:
            num, den = token.split("/", 1)
            value = float(Fraction(num.strip())) / float(Fraction(den.strip()))
        else:
            value = float(token)
    except (ValueError, ZeroDivisionError) as exc:
        raise ExposureListError(f"{raw!r} is not an exposure time (try 1/250 or 0.004)") from exc
    if not math.isfinite(value) or value <= 0:
        raise ExposureListError(f"exposure time {raw!r} must be a positive number of seconds")
    return value


def parse_times(text: str) -> list[float]:
    """Parse a ``--times`` list: comma- and/or space-separated times."""
    tokens = [t for t in re.split(r"[,\s]+", text.strip()) if t]
    if not tokens:
        raise ExposureListError("empty exposure-time list")
    return [parse_time(t) for t in tokens]


def read_exposure_list(path: str | os.PathLike[str]) -> list[tuple[str, float]]:
    """Read a list file into ``[(name, seconds), ...]`` in file order.

    Raises
    ------
    ExposureListError
        On a missing file, a malformed line (the line number is given), or an image
        count header that disagrees with the entries.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig", errors="replace")
    except OSError as exc:
        raise ExposureListError(f"{path}: cannot read exposure list ({exc})") from exc
    entries: list[tuple[str, float]] = []
    declared: int | None = None
    expect_count = False
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if stripped.startswith("#"):
            if expect_count and (m := _COUNT.match(stripped)):
                declared = int(m.group(1))
            expect_count = "number of images" in stripped.lower()
            continue
        expect_count = False
        body = stripped.split("#", 1)[0].strip()
        if not body:
            continue
        parts = body.rsplit(None, 1)
        if len(parts) != 2:
            raise ExposureListError(f"{path}:{lineno}: expected 'NAME TIME', got {body!r}")
        try:
            seconds = parse_time(parts[1])
        except ExposureListError as exc:
            raise ExposureListError(f"{path}:{lineno}: {exc}") from None
        entries.append((parts[0].strip(), seconds))
    if not entries:
        raise ExposureListError(f"{path}: no 'NAME TIME' entries")
    if declared is not None and declared != len(entries):
        raise ExposureListError(
            f"{path}: header says {declared} images but {len(entries)} entries follow"
        )
    return entries


def match_exposure_list(
    entries: Sequence[tuple[str, float]], frames: Sequence[str | os.PathLike[str]]
) -> list[float]:
    """Times for ``frames`` from list entries, matched by file name, then by stem.

    Raises
    ------
    ExposureListError
        If a frame has no entry, or its stem matches more than one entry.
    """
    by_name = {Path(name).name: t for name, t in entries}
    by_stem: dict[str, list[float]] = {}
    for name, t in entries:
        by_stem.setdefault(Path(name).stem, []).append(t)
    times = []
    for frame in frames:
        p = Path(frame)
        if p.name in by_name:
            times.append(by_name[p.name])
            continue
        hits = by_stem.get(p.stem, [])
        if len(hits) != 1:
            why = "no entry" if not hits else f"{len(hits)} entries"
            raise ExposureListError(f"{p.name}: {why} in the exposure list for this frame")
        times.append(hits[0])
    return times


def resolve_times(
    frames: Sequence[str | os.PathLike[str]],
    times: str | os.PathLike[str] | Sequence[float] | None,
    exif_times: Sequence[float | None],
) -> list[float]:
    """Decide each frame's exposure time: explicit list, list file, or EXIF.

    Parameters
    ----------
    frames : sequence of path-like
        The frames, in the order the user gave them.
    times : path-like, str, sequence of float, or None
        A list-file path, a ``--times`` string, a sequence of seconds, or None to use
        EXIF (a ``*.hdr_image_list.txt`` beside the frames is never consulted
        implicitly: pass it).
    exif_times : sequence of float or None
        Each frame's EXIF exposure time in seconds (None where the file has none).

    Raises
    ------
    ExposureListError
        When the count differs from the number of frames, or a frame has no time.
    """
    if times is None:
        missing = [Path(f).name for f, t in zip(frames, exif_times, strict=True) if not t]
        if missing:
            raise ExposureListError(
                f"no exposure time in the metadata of {', '.join(missing[:3])}"
                + (" ..." if len(missing) > 3 else "")
                + "; pass --times '1/250,1/60,...' or --times LISTFILE"
            )
        return [float(t) for t in exif_times]  # type: ignore[arg-type]
    if isinstance(times, str | os.PathLike) and Path(times).is_file():
        return match_exposure_list(read_exposure_list(times), frames)
    values = parse_times(times) if isinstance(times, str) else [float(t) for t in times]
    for v in values:
        if not math.isfinite(v) or v <= 0:
            raise ExposureListError(f"exposure time {v!r} must be a positive number of seconds")
    if len(values) != len(frames):
        raise ExposureListError(f"{len(values)} exposure times given for {len(frames)} frames")
    return values


__all__ = [
    "match_exposure_list",
    "parse_time",
    "parse_times",
    "read_exposure_list",
    "resolve_times",
]

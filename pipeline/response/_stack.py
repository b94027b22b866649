"""Shared preparation of an LDR bracket for the response solvers."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pipeline.response.curve import ResponseError

#: Solvers work on at most this many levels; 16-bit codes are binned to it.
MAX_LEVELS = 1024


def check_frames(
    frames: Sequence[np.ndarray] | np.ndarray,
    times: Sequence[float],
    valid: Sequence[np.ndarray] | np.ndarray | None = None,
) -> None:
    """The checks of :func:`as_code_stack`, with the same messages, without the stack."""
    frames = [np.asarray(f) for f in frames]
    if not frames:
        raise ResponseError("no frames given")
    shapes = {f.shape for f in frames}
    if len(shapes) != 1:
        raise ResponseError(f"frames differ in size: {sorted(shapes)}")
    t = np.asarray(times, dtype=np.float64)
    if t.shape != (len(frames),):
        raise ResponseError(f"{t.size} exposure times for {len(frames)} frames")
    if not np.all(np.isfinite(t)) or np.any(t <= 0):
        raise ResponseError("exposure times must be finite and positive")
    if frames[0].dtype not in (np.uint8, np.uint16) or len({f.dtype for f in frames}) != 1:
        raise ResponseError(
            f"response recovery needs 8- or 16-bit code values, not {frames[0].dtype}; float "
            "frames are linear: use the linear response"
        )
    if valid is not None and np.asarray(valid).size != len(frames) * int(
            np.prod(frames[0].shape[:2])):  # fmt: skip
        raise ResponseError("the valid mask must be (frames, height, width)")


def as_code_stack(
    frames: Sequence[np.ndarray] | np.ndarray,
    times: Sequence[float],
    valid: Sequence[np.ndarray] | np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, int, int, np.ndarray | None]:
    """Stack frames into (P, H, W, C) integer levels.

    Returns
    -------
    levels : ndarray, int32, shape (P, H, W, C)
    times : ndarray, float64, shape (P,)
    code_max : int  (255 or 65535)
    shift : int  (levels = codes >> shift)
    valid : ndarray of bool, shape (P, H, W) or None
    """
    frames = [np.asarray(f) for f in frames]
    if not frames:
        raise ResponseError("no frames given")
    shapes = {f.shape for f in frames}
    if len(shapes) != 1:
        raise ResponseError(f"frames differ in size: {sorted(shapes)}")
    times = np.asarray(times, dtype=np.float64)
    if times.shape != (len(frames),):
        raise ResponseError(f"{times.size} exposure times for {len(frames)} frames")
    if not np.all(np.isfinite(times)) or np.any(times <= 0):
        raise ResponseError("exposure times must be finite and positive")
    dtype = frames[0].dtype
    if dtype == np.uint8:
        code_max = 255
    elif dtype == np.uint16:
        code_max = 65535
    else:
        raise ResponseError(
            f"response recovery needs 8- or 16-bit code values, not {dtype}; float "
            "frames are linear: use the linear response"
        )
    stack = np.stack([f if f.ndim == 3 else f[:, :, None] for f in frames])
    shift = 0
    while (code_max + 1) >> shift > MAX_LEVELS:
        shift += 1
    levels = (stack >> shift).astype(np.int32) if shift else stack.astype(np.int32)
    v = None if valid is None else np.asarray(valid, dtype=bool).reshape(stack.shape[:3])
    return levels, times, code_max, shift, v


def hat(levels: int, margin: float = 0.0) -> np.ndarray:
    """Debevec & Malik 1997 eq. 4 hat weight over levels 0..L-1 (zero at both ends).

    ``margin`` (a fraction of the range) also zeroes the levels within that distance of
    either end: in the toe and shoulder a code says little about the exposure.
    """
    z = np.arange(levels, dtype=np.float64)
    zmax = levels - 1
    w = np.minimum(z, zmax - z)
    if margin > 0:
        cut = margin * zmax
        w[(z < cut) | (z > zmax - cut)] = 0.0
    return w


def monotone(g: np.ndarray, anchor: int) -> np.ndarray:
    """Make a log curve non-decreasing, keeping its value at ``anchor``."""
    out = g.copy()
    out[anchor:] = np.maximum.accumulate(out[anchor:])
    out[: anchor + 1] = np.minimum.accumulate(out[: anchor + 1][::-1])[::-1]
    return out

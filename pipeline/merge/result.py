"""What a merge returns: radiance plus the per-pixel record of how it was obtained."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Flag bits of :attr:`MergeResult.flags`.
SATURATED = 1  #: clipped in every frame: value is a lower bound from the shortest frame
DARK = 2  #: below the noise floor / black in every frame: value from the longest frame
GHOST = 4  #: frames disagreed beyond their noise: reference-consistent frames used
INVALID = 8  #: no finite sample at all (NaN/Inf input): value 0

FLAG_NAMES = {SATURATED: "saturated", DARK: "dark", GHOST: "ghost", INVALID: "invalid"}


@dataclass
class MergeResult:
    """Merged radiance and its per-pixel quality.

    Attributes
    ----------
    radiance : ndarray, float32, shape (H, W, C)
        Relative linear radiance (exposure per second of the response's unit); finite.
    variance : ndarray, float32, shape (H, W, C)
        Estimated variance of each value (same units squared); finite, >= 0.
    flags : ndarray, uint8, shape (H, W)
        OR of :data:`SATURATED`, :data:`DARK`, :data:`GHOST`, :data:`INVALID`.
    ghost_mask : ndarray, float32, shape (H, W)
        Feathered weight (0..1) with which the reference-consistent merge replaced
        the all-frames merge; all zero when no motion was found.
    shifts : list of (dy, dx)
        Alignment applied to each frame, pixels (0, 0 where none was applied).
    info : dict
        Method, weights, noise model, counts of flagged pixels, timings.
    """

    radiance: np.ndarray
    variance: np.ndarray
    flags: np.ndarray
    ghost_mask: np.ndarray
    shifts: list[tuple[float, float]] = field(default_factory=list)
    info: dict = field(default_factory=dict)

    @property
    def confidence(self) -> np.ndarray:
        """Per-pixel confidence in [0, 1]: SNR^2 / (1 + SNR^2), 0 where flagged.

        SNR is the mean radiance over channels divided by the root mean variance.
        """
        r, v, f = self.radiance, self.variance, self.flags
        if (r.dtype == v.dtype == np.float32 and r.flags.c_contiguous and v.flags.c_contiguous
                and f.dtype == np.uint8 and r.shape[:2] == f.shape):  # fmt: skip
            from pipeline.merge import _kernels

            out = np.empty(f.shape, np.float32)
            _kernels.confidence(r, v, np.ascontiguousarray(f), np.uint8(SATURATED | DARK | INVALID),
                                out)  # fmt: skip
            return out
        x2 = np.square(self.radiance.mean(axis=2, dtype=np.float32))
        v = self.variance.mean(axis=2, dtype=np.float32)
        conf = x2 / np.maximum(x2 + v, np.finfo(np.float32).tiny)
        conf[(self.flags & (SATURATED | DARK | INVALID)) != 0] = 0.0
        return conf.astype(np.float32)

    def count(self, flag: int) -> int:
        """Number of pixels carrying ``flag``."""
        return int(np.count_nonzero(self.flags & flag))


__all__ = ["DARK", "FLAG_NAMES", "GHOST", "INVALID", "SATURATED", "MergeResult"]

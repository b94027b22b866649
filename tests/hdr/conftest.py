"""Shared brackets for the HDR tests (simulator truth; small images)."""

from __future__ import annotations

import numpy as np
import pytest

TIMES = [1 / 1000, 1 / 250, 1 / 60, 1 / 15, 1 / 4]


@pytest.fixture(scope="session")
def sky_bracket():
    """A static 5-frame DNG + JPEG bracket of the simulated sky, with its truth."""
    from simulators.scenes import SkyEnvironment
    from simulators.shoot import shoot_bracket

    return shoot_bracket(SkyEnvironment(seed=0), TIMES, width=192, height=128, seed=1)


def log2_error(est: np.ndarray, truth: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Mean |log2 est - log2 truth| after a per-channel scale fit (median), stops."""
    ok = (truth > 0).all(2) & (est > 0).all(2)
    if mask is not None:
        ok &= mask
    d = np.log2(est[ok]) - np.log2(truth[ok])
    d -= np.median(d, axis=0)
    return float(np.mean(np.abs(d)))

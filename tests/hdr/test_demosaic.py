"""Malvar-He-Cutler demosaic on HDR edges: clamped, so no rings next to a sun."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.merge.demosaic import demosaic


@pytest.mark.parametrize("cfa", [[[0, 1], [1, 2]], [[1, 2], [0, 1]]])
@pytest.mark.parametrize("axis", [0, 1])
def test_a_1e4_step_edge_stays_inside_its_two_levels(cfa, axis):
    m = np.ones((16, 16), np.float32)
    if axis:
        m[:, 7:] = 1e4
    else:
        m[7:, :] = 1e4
    rgb = demosaic(m, np.array(cfa))
    # unclamped Malvar undershoots to about -1e3 next to the edge (and overshoots)
    assert rgb.min() >= 1.0 and rgb.max() <= 1e4


def test_a_bright_disc_leaves_no_dark_ring():
    y, x = np.mgrid[0:40, 0:40]
    m = np.where((y - 20) ** 2 + (x - 20) ** 2 < 36, 5e4, 2.0).astype(np.float32)
    rgb = demosaic(m, np.array([[0, 1], [1, 2]]))
    ring = ((y - 20) ** 2 + (x - 20) ** 2 >= 36) & ((y - 20) ** 2 + (x - 20) ** 2 < 100)
    assert rgb[ring].min() >= 2.0 - 1e-3


def test_smooth_colour_gradients_are_still_exact():
    # Malvar is exact on linear ramps; the clamp must not touch them.
    y, x = np.mgrid[0:24, 0:24].astype(np.float32)
    planes = np.stack([1 + 0.5 * x, 2 + 0.25 * y, 3 + 0.1 * (x + y)], -1)
    cfa = np.array([[0, 1], [1, 2]])
    m = np.empty((24, 24), np.float32)
    for sy in (0, 1):
        for sx in (0, 1):
            m[sy::2, sx::2] = planes[sy::2, sx::2, cfa[sy, sx]]
    rgb = demosaic(m, cfa)
    np.testing.assert_allclose(rgb[3:-3, 3:-3], planes[3:-3, 3:-3], rtol=1e-5, atol=1e-4)

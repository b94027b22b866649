"""Shared geometry of shift-and-add refocusing: per-view shifts, row groups, coverage.

Refocusing at ``alpha`` averages the views after translating view ``v`` by
``alpha * d_v`` pixels (``d_v`` its offset from the grid centre, ``(u, v)`` along the
image column / row axes): ``E_alpha(p) = sum_v w_v L_v(p - alpha d_v)``
(Isaksen, McMillan & Gortler 2000, "Dynamically reparameterized light fields";
Vaish et al. 2004 for the synthetic aperture weights ``w_v``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ViewPlan:
    """Which views take part, their weights and their pixel shifts at every alpha.

    Views are gathered into *row groups* that share one vertical offset ``v``: on a
    rectilinear grid a group is a grid row and the vertical shift can be applied once
    per group instead of once per view. ``index[g, k]`` is a flat view index;
    ``weight[g, k]`` is 0 for padding entries of short groups.
    """

    index: np.ndarray  # (G, K) int, flat view indices
    weight: np.ndarray  # (G, K) float64, aperture weights (sum 1 over real entries)
    dx: np.ndarray  # (D, G, K) float64: column shift in pixels
    dy: np.ndarray  # (D, G) float64: row shift in pixels

    @property
    def max_shift(self) -> float:
        """Largest |shift| in pixels over views that take part."""
        live = self.weight > 0
        mx = np.abs(self.dx[:, live]).max() if live.any() else 0.0
        my = np.abs(self.dy).max() if self.dy.size else 0.0
        return float(max(mx, my))

    @property
    def rectilinear(self) -> bool:
        """True when the groups are few (grid rows), not one per view."""
        return self.index.shape[1] > 1


def plan_views(
    offsets: np.ndarray, weights: np.ndarray, alphas: np.ndarray, *, tol: float = 1e-9
) -> ViewPlan:
    """Group views by vertical offset and compute their shifts (pixels) at each alpha.

    Parameters
    ----------
    offsets : (rows, cols, 2) array
        ``(u, v)`` view offsets from the refocus centre (position units).
    weights : (rows, cols) array
        Aperture weights (views with weight 0 are left out).
    alphas : (D,) array
        Refocus parameters (pixels per position unit).
    tol : float
        Two views share a row group when their ``v`` differ by less than
        ``tol * spacing``.
    """
    off = offsets.reshape(-1, 2)
    w = weights.ravel()
    live = np.flatnonzero(w > 0)
    scale = max(float(np.abs(off).max()), 1e-300)
    v = off[live, 1]
    order = np.argsort(v, kind="stable")
    groups: list[list[int]] = []
    last = None
    for i in order:
        if last is None or abs(v[i] - last) > tol * scale:
            groups.append([])
            last = v[i]
        groups[-1].append(int(live[i]))
    k = max(len(g) for g in groups)
    index = np.zeros((len(groups), k), dtype=np.intp)
    weight = np.zeros((len(groups), k))
    for gi, g in enumerate(groups):
        index[gi, : len(g)] = g
        index[gi, len(g) :] = g[0]
        weight[gi, : len(g)] = w[g]
    alphas = np.asarray(alphas, dtype=np.float64).reshape(-1)
    u_off = off[index, 0]  # (G, K)
    v_off = off[index[:, 0], 1]  # (G,)
    dx = alphas[:, None, None] * u_off[None]
    dy = alphas[:, None] * v_off[None]
    return ViewPlan(index=index, weight=weight / weight.sum(), dx=dx, dy=dy)


def coverage(plan: ViewPlan, height: int, width: int) -> np.ndarray:
    """Fraction of aperture weight whose sample falls inside its view, shape (D, H, W).

    View ``v`` contributes to output pixel ``p`` with the sample ``p - alpha d_v``; when
    that lies outside ``[0, H-1] x [0, W-1]`` the value there is an extrapolation. The
    map is ``sum_g 1[y - dy_g in range] * sum_k w_gk 1[x - dx_gk in range]``, one small
    matrix product per alpha.
    """
    ys = np.arange(height, dtype=np.float64)
    xs = np.arange(width, dtype=np.float64)
    eps = 1e-6
    out = np.empty((plan.dx.shape[0], height, width), dtype=np.float32)
    for d in range(plan.dx.shape[0]):
        sy = ys[:, None] - plan.dy[d][None, :]  # (H, G)
        iy = ((sy >= -eps) & (sy <= height - 1 + eps)).astype(np.float64)
        sx = xs[None, None, :] - plan.dx[d][:, :, None]  # (G, K, W)
        ix = ((sx >= -eps) & (sx <= width - 1 + eps)) * plan.weight[:, :, None]
        out[d] = iy @ ix.sum(axis=1)
    np.clip(out, 0.0, 1.0, out=out)
    return out


__all__ = ["ViewPlan", "coverage", "plan_views"]

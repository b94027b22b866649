"""Fourier slice refocusing (Ng 2005) for many depths at once.

Ng's Fourier Slice Photography theorem (ACM TOG 24(3), 2005): a
photograph refocused at ``alpha`` is, up to scale, a 2D slice of the light field's 4D
Fourier transform, ``F[E_alpha](f) = L^(alpha f, f)`` in our disparity
parameterisation: the angular frequency sampled is ``alpha`` times the spatial one.

The 4D transform factors into a 2D FFT of every view (spatial axes) and a transform
over the view positions (angular axes). Ng resamples the angular axes of a zero-padded
4D FFT with a Kaiser-Bessel kernel; here the angular transform is instead evaluated
exactly at the slice frequencies, as the non-uniform DFT
``F[E_alpha](fy, fx) = sum_g e^(-2 pi i fy alpha v_g) sum_k w_gk V^_gk(fy, fx)
e^(-2 pi i fx alpha u_gk)`` (``g`` a row group of views sharing ``v``, ``k`` a view in
it). On a rectilinear grid every row holds the same column offsets, so per horizontal
frequency the inner sum for all rows and all depths is one complex matrix product
(``depths x views-per-row`` phases times ``views-per-row x rows*Hp`` spectra); off the
grid it is one smaller product per row group. There is no angular resampling error: the
result equals shift-and-add with ideal band-limited (sinc) interpolation of each view.
The flip side: content that is not band-limited (hard occlusion edges, aliased
textures) rings, with an error decaying as 1 / distance from the edge.

Each view is mirror-padded by the largest shift plus a taper margin and its deviation
from its mean faded to zero across the margin, so the periodic FFT sees no jump at the
border; FFT sizes are odd 3-5-7-smooth numbers, so no Nyquist bin needs a convention.
The coverage map reports where mirror-extended samples were used.

Cost: ``views`` real 2D FFTs per channel, then ``views x depths`` complex
multiply-adds per frequency inside BLAS ``cgemm``, then ``depths`` inverse FFTs. Memory:
one channel's spectra (``views x Hp x Wp / 2`` complex64) plus the output stack.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.lightfield._geometry import plan_views

#: width (pixels) of the raised-cosine fade in the padding
TAPER = 16


def odd_fast_len(n: int) -> int:
    """Smallest odd ``m >= n`` whose only prime factors are 3, 5 and 7."""
    m = max(int(n), 1)
    if m % 2 == 0:
        m += 1
    while True:
        r = m
        for p in (3, 5, 7):
            while r % p == 0:
                r //= p
        if r == 1:
            return m
        m += 2


def _fade(total: int, start: int, length: int, inner: int) -> np.ndarray:
    """1 on ``[start - inner, start + length + inner)``, raised-cosine to 0 at the seam."""
    idx = np.arange(total)
    lo, hi = start - inner, start + length + inner  # flat region [lo, hi)
    # distance from the flat region, going around through the periodic seam
    gap = total - (hi - lo)
    d_right = np.where(idx >= hi, idx - hi + 1, 0)
    d_left = np.where(idx < lo, lo - idx, 0)
    d = np.maximum(d_right, d_left).astype(np.float64)
    half = max(gap / 2.0, 1.0)
    w = np.where(d <= 0, 1.0, 0.5 * (1 + np.cos(np.pi * np.minimum(d / half, 1.0))))
    return w


def fourier_slice_stack(
    views: np.ndarray,
    offsets: np.ndarray,
    weights: np.ndarray,
    alphas: np.ndarray,
    *,
    workers: int | None = None,
) -> np.ndarray:
    """Refocus a light field at every alpha through Fourier slices.

    Parameters
    ----------
    views : ndarray, float32, shape (rows, cols, H, W, C)
        Linear radiance.
    offsets : ndarray, shape (rows, cols, 2)
        ``(u, v)`` offsets of the views from the refocus centre (position units).
    weights : ndarray, shape (rows, cols)
        Synthetic-aperture weights, summing to 1.
    alphas : ndarray, shape (D,)
        Refocus parameters, pixels of shift per unit of offset.
    workers : int, optional
        Threads for the FFTs (scipy.fft ``workers``).

    Returns
    -------
    ndarray, float32, shape (D, H, W, C)
    """
    import scipy.fft as sfft

    rows, cols, height, width, channels = views.shape
    plan = plan_views(offsets, weights, alphas)
    depths = plan.dx.shape[0]
    groups, per = plan.index.shape
    inner = math.ceil(plan.max_shift) + 2
    pad = inner + TAPER
    hp = odd_fast_len(height + 2 * pad)
    wp = odd_fast_len(width + 2 * pad)
    kx_n = wp // 2 + 1
    fy = np.fft.fftfreq(hp)  # cycles per pixel
    fx = np.arange(kx_n) / wp
    fade = _fade(hp, pad, height, inner)[:, None] * _fade(wp, pad, width, inner)[None, :]
    fade = fade.astype(np.float32)
    live = plan.weight > 0
    # On a rectilinear grid every row group holds the same column offsets: one phase
    # matrix per horizontal frequency serves all groups and the product is one GEMM of
    # (groups * Hp) x views-per-row by views-per-row x depths.
    shared = all(
        np.allclose(plan.dx[:, live[:, k], k], plan.dx[:, live[:, k], k][:, :1], rtol=0, atol=1e-6)
        for k in range(per)
        if live[:, k].any()
    )
    if shared:
        first = np.argmax(live, axis=0)  # a live group per column
        dx = plan.dx[:, first, np.arange(per)]  # (D, K)
        bx = np.exp(-2j * np.pi * fx[:, None, None] * dx[None]).astype(np.complex64)  # (Kx,D,K)
    else:
        bx = np.exp(-2j * np.pi * fx[:, None, None, None] * plan.dx.transpose(1, 0, 2)[None])
        bx = bx.astype(np.complex64)  # (Kx, G, D, K)
    # (G, D, Hp): vertical phase per row group
    by = np.exp(-2j * np.pi * plan.dy.T[:, :, None] * fy[None, None, :]).astype(np.complex64)
    flat = views.reshape(rows * cols, height, width, channels)
    out = np.empty((depths, height, width, channels), dtype=np.float32)
    # Spectra stored (Kx, K, G, Hp) so that, per horizontal frequency, the views of a row
    # form the contraction axis of one GEMM and every write below is row-contiguous.
    # Aperture weights are folded in; weight-0 padding entries stay zero.
    spectra = np.zeros((kx_n, per, groups, hp), dtype=np.complex64)
    slab = np.empty((kx_n, depths, hp), dtype=np.complex64)
    tmp = np.empty((depths, hp), dtype=np.complex64)
    widths = ((pad, hp - height - pad), (pad, wp - width - pad))
    for ch in range(channels):
        for g in range(groups):
            for k in range(per):
                if not live[g, k]:
                    continue
                img = flat[int(plan.index[g, k]), :, :, ch]
                padded = np.pad(img, widths, "symmetric")
                mean = np.float32(img.mean())
                padded -= mean
                padded *= fade
                padded += mean
                # transform the transpose: the spectrum comes out as (Kx, Hp)
                spec = sfft.rfft2(padded.T, axes=(1, 0), workers=workers)
                spec *= np.float32(plan.weight[g, k])
                spectra[:, k, g, :] = spec
        for kx in range(kx_n):
            if shared:
                t = (bx[kx] @ spectra[kx].reshape(per, groups * hp)).reshape(depths, groups, hp)
            else:
                t = np.stack([bx[kx, g] @ spectra[kx, :, g, :] for g in range(groups)], axis=1)
            acc = slab[kx]
            np.multiply(t[:, 0], by[0], out=acc)
            for g in range(1, groups):
                np.multiply(t[:, g], by[g], out=tmp)
                acc += tmp
        for d in range(depths):
            img = sfft.irfft2(slab[:, d, :], s=(hp, wp), axes=(1, 0), workers=workers)
            out[d, :, :, ch] = img.T[pad : pad + height, pad : pad + width]
    return out


__all__ = ["TAPER", "fourier_slice_stack", "odd_fast_len"]

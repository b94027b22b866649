"""Band-limited synthetic light fields with an exact answer (test data, not a simulator).

A texture layer is a random 1/f spectrum limited to ``|f| <= fmax`` cycles/px on a
period larger than the image, so every view is an exact sample of one continuous
band-limited function shifted by ``alpha_true * d_v``: refocusing at ``alpha_true``
must give back the centre view exactly (up to the interpolator).
"""

from __future__ import annotations

import numpy as np


def texture_spectrum(h: int, w: int, *, seed: int, fmax: float = 0.35, channels: int = 3):
    ph, pw = h + 64, w + 64
    rng = np.random.default_rng(seed)
    fy = np.fft.fftfreq(ph)[:, None]
    fx = np.fft.rfftfreq(pw)[None, :]
    f = np.hypot(fy, fx)
    amp = np.where((f <= fmax) & (f > 0), 1.0 / (f + 0.03), 0.0)
    shape = (ph, pw // 2 + 1)
    spec = np.empty((*shape, channels), dtype=np.complex128)
    base = rng.standard_normal(shape) + 1j * rng.standard_normal(shape)
    for c in range(channels):
        spec[..., c] = amp * (
            base + 0.3 * (rng.standard_normal(shape) + 1j * rng.standard_normal(shape))
        )
    rms = np.fft.irfft2(spec[..., 0], s=(ph, pw)).std()
    spec /= rms * 5
    spec[0, 0, :] = ph * pw  # mean radiance 1
    return spec, (ph, pw)


def render(spec, period, shift_yx, h: int, w: int) -> np.ndarray:
    """The texture translated by ``shift_yx`` pixels: ``T(p - shift)``, shape (h, w, C)."""
    ph, pw = period
    fy = np.fft.fftfreq(ph)[:, None, None]
    fx = np.fft.rfftfreq(pw)[None, :, None]
    phase = np.exp(-2j * np.pi * (fy * shift_yx[0] + fx * shift_yx[1]))
    return np.fft.irfft2(spec * phase, s=(ph, pw), axes=(0, 1))[:h, :w].astype(np.float32)


def grid_offsets(n: int, spacing: float = 1.0) -> np.ndarray:
    half = (n - 1) / 2
    rr, cc = np.meshgrid(np.arange(n) - half, np.arange(n) - half, indexing="ij")
    return np.stack([cc, rr], axis=-1) * spacing


def plane_lightfield(n: int, h: int, w: int, alpha_true: float, *, seed: int = 0, spacing=1.0):
    """Views of one textured fronto-parallel plane; returns (views, positions, centre view).

    A point seen at ``p`` from the centre appears at ``p - alpha d_v`` in view ``v``.
    """
    spec, period = texture_spectrum(h, w, seed=seed)
    pos = grid_offsets(n, spacing)
    views = np.empty((n, n, h, w, 3), dtype=np.float32)
    for r in range(n):
        for c in range(n):
            u, v = pos[r, c]
            views[r, c] = render(spec, period, (-alpha_true * v, -alpha_true * u), h, w)
    centre = render(spec, period, (0.0, 0.0), h, w)
    return views, pos, centre


def psnr(a: np.ndarray, b: np.ndarray, mask: np.ndarray | None = None) -> float:
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    if mask is not None:
        a, b = a[mask], b[mask]
    mse = np.mean((a - b) ** 2)
    peak = np.abs(b).max()
    return float("inf") if mse == 0 else float(10 * np.log10(peak * peak / mse))

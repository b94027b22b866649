"""Light-field refocus: speed against error, 17 x 17 views, a focal stack of 32 depths.

    python bench/lightfield.py            # 512 and 1024 px views (needs ~9 GB, minutes)
    python bench/lightfield.py --quick    # small, for CI
    python bench/lightfield.py --auto-only   # only the method="auto" table

First table: for several jobs (grid, view size, depths) both methods' times (fastest
of 3) beside the cost model's predictions (:mod:`pipeline.lightfield.cost`, unit costs
timed on this machine at the start) and what ``method="auto"`` picks: right when it
picks the faster one.

Data: a band-limited light field with an exact answer. Two additive textured layers
with random 1/f spectra (|f| <= 0.4 cycles/px) at disparities ALPHA_LAYERS, each view
sampled exactly from the continuous band-limited function (inverse FFT on a period
larger than the image), so the exact refocus ``E_alpha(p) = sum_v w_v L_v(p - alpha d_v)``
is known in closed form for every alpha and is computed in float64.

Methods, same data, same 32 alphas:
  naive loop      scipy.ndimage.shift (cubic spline, order 3, mirror) per view and per
                  channel (per channel is 8x faster than shifting the H x W x 3 array),
                  summed; at full size only a subset of depths runs and its time is
                  scaled to 32 depths (the table says so)
  shift-add       pipeline.lightfield.shift_add_stack, cubic and quintic B-splines
  fourier-slice   pipeline.lightfield.fourier_slice_stack (Ng 2005, exact angular DFT)

Error: PSNR (peak = max of the exact stack) over the image interior, excluding
``ceil(max shift) + 16`` px at every border, where every method extrapolates. Time:
median over repeats (1 run at full size). Memory: tracemalloc peak of numpy
allocations during the call, beyond the input views.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline.lightfield import fourier_slice_stack, shift_add_stack
from pipeline.lightfield._geometry import plan_views
from pipeline.lightfield.cost import costs_file, measured_costs, predict, timed_costs
from pipeline.lightfield.refocus import choose_method

ALPHA_LAYERS = (0.37, -0.61)  # disparity of the two texture layers, px per view step
ALPHA_RANGE = (-1.0, 1.5)  # focal-stack range, px per view step
FMAX = 0.4  # texture band limit, cycles per pixel


def _fast(n: int) -> int:
    from scipy.fft import next_fast_len

    return next_fast_len(n, real=True)


def layer_spectra(h: int, w: int, seed: int) -> tuple[np.ndarray, tuple[int, int]]:
    """Random 1/f spectra of the texture layers, shape (layers, Ph, Pw//2+1, 3)."""
    ph, pw = _fast(h + 160), _fast(w + 160)
    rng = np.random.default_rng(seed)
    fy = np.fft.fftfreq(ph)[:, None]
    fx = np.fft.rfftfreq(pw)[None, :]
    f = np.hypot(fy, fx)
    amp = np.where((f <= FMAX) & (f > 0), 1.0 / (f + 0.02), 0.0)
    out = np.empty((len(ALPHA_LAYERS), ph, pw // 2 + 1, 3), dtype=np.complex128)
    for layer in range(len(ALPHA_LAYERS)):
        base = rng.standard_normal((ph, pw // 2 + 1)) + 1j * rng.standard_normal((ph, pw // 2 + 1))
        for ch in range(3):
            tint = rng.standard_normal((ph, pw // 2 + 1)) + 1j * rng.standard_normal(
                (ph, pw // 2 + 1)
            )
            out[layer, :, :, ch] = amp * (base + 0.3 * tint) * (0.5 if layer else 1.0)
    # scale so the texture has unit RMS per pixel, plus a DC offset of 4 (positive radiance)
    spatial = np.fft.irfft2(out[0, :, :, 0], s=(ph, pw))
    out /= spatial.std() * 4
    out[:, 0, 0, :] = 0.0
    out[0, 0, 0, :] = 1.0 * ph * pw
    return out, (ph, pw)


def _phase_sum(fy, fx, offsets, weights, beta):
    """sum_v w_v exp(2 pi i f . beta d_v) on the frequency grid (rectilinear grid of views).

    ``u`` depends on the column and ``v`` on the row only, so the sum is the matrix
    product ``Ey (Ph x R) @ W (R x C) @ Ex (C x Kx)``.
    """
    u = offsets[0, :, 0]
    v = offsets[:, 0, 1]
    ey = np.exp(2j * np.pi * beta * fy[:, None] * v[None, :])
    ex = np.exp(2j * np.pi * beta * u[:, None] * fx[None, :])
    return ey @ weights @ ex


def make_lightfield(n_views: int, h: int, w: int, seed: int = 0):
    """Views (R, C, H, W, 3) float32, offsets, spectra and period."""
    spectra, (ph, pw) = layer_spectra(h, w, seed)
    fy = np.fft.fftfreq(ph)[:, None, None]
    fx = np.fft.rfftfreq(pw)[None, :, None]
    half = (n_views - 1) / 2
    views = np.empty((n_views, n_views, h, w, 3), dtype=np.float32)
    offsets = np.zeros((n_views, n_views, 2))
    for r in range(n_views):
        for c in range(n_views):
            u, v = c - half, r - half
            offsets[r, c] = (u, v)
            spec = np.zeros(spectra.shape[1:], dtype=np.complex128)
            for layer, a in enumerate(ALPHA_LAYERS):
                spec += spectra[layer] * np.exp(2j * np.pi * a * (fx * u + fy * v))
            views[r, c] = np.fft.irfft2(spec, s=(ph, pw), axes=(0, 1))[:h, :w]
    return views, offsets, spectra, (ph, pw)


def exact_stack(spectra, period, offsets, weights, alphas, h, w):
    """Closed-form refocus of the band-limited light field, float64 -> float32."""
    ph, pw = period
    fy = np.fft.fftfreq(ph)
    fx = np.fft.rfftfreq(pw)
    out = np.empty((len(alphas), h, w, 3), dtype=np.float32)
    for d, alpha in enumerate(alphas):
        spec = np.zeros(spectra.shape[1:], dtype=np.complex128)
        for layer, a in enumerate(ALPHA_LAYERS):
            spec += spectra[layer] * _phase_sum(fy, fx, offsets, weights, a - alpha)[..., None]
        out[d] = np.fft.irfft2(spec, s=(ph, pw), axes=(0, 1))[:h, :w]
    return out


def naive_stack(views, offsets, weights, alphas):
    """The loop a user writes first: ndimage.shift each view and channel, then sum."""
    from scipy.ndimage import shift

    rows, cols, h, w, ch = views.shape
    out = np.zeros((len(alphas), h, w, ch), dtype=np.float32)
    tmp = np.empty((h, w), dtype=np.float32)
    for d, alpha in enumerate(alphas):
        for r in range(rows):
            for c in range(cols):
                wt = np.float32(weights[r, c])
                u, v = offsets[r, c]
                for k in range(ch):
                    shift(views[r, c, :, :, k], (alpha * v, alpha * u), tmp, order=3, mode="mirror")
                    out[d, :, :, k] += wt * tmp
    return out


def psnr(test: np.ndarray, ref: np.ndarray, margin: int) -> float:
    sl = (slice(None), slice(margin, -margin), slice(margin, -margin))
    err = np.mean((test[sl].astype(np.float64) - ref[sl]) ** 2)
    peak = float(np.abs(ref[sl]).max())
    return float("inf") if err == 0 else 10 * math.log10(peak * peak / err)


def measure(fn, args, kwargs, repeats: int):
    """Median wall and CPU seconds (CPU: all threads of this process), peak MiB, output."""
    times, cpus, peak, out = [], [], 0, None
    for i in range(repeats):
        out = None
        tracemalloc.start()
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn(*args, **kwargs)
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        peak = max(peak, tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
        if i < repeats - 1:
            del out
    return (statistics.median(times), statistics.median(cpus)), peak / 2**20, out


METHODS = (
    ("shift-add cubic", shift_add_stack, {"order": 3}),
    ("shift-add quintic", shift_add_stack, {"order": 5}),
    ("fourier-slice", fourier_slice_stack, {}),
)


def bench_size(size, n_views, n_depths, naive_depths, repeats, methods=None, naive_row=False):
    """Yield one table row per method as soon as it is measured.

    ``naive_row``: the naive loop runs the centre row of views only (aperture = that
    row, compared with the exact refocus of the same aperture) and its time is scaled
    by views / row views.
    """
    views, offsets, spectra, period = make_lightfield(n_views, size, size, seed=size)
    weights = np.full((n_views, n_views), 1.0 / n_views**2)
    alphas = np.linspace(*ALPHA_RANGE, n_depths)
    max_shift = max(abs(a) for a in ALPHA_RANGE) * (n_views - 1) / 2
    margin = math.ceil(max_shift) + 16
    ref = exact_stack(spectra, period, offsets, weights, alphas, size, size)
    label = f"{n_views}x{n_views}x{size}x{size}x3"
    reps = repeats if size <= 256 else 1
    if naive_depths >= n_depths:
        sub = np.arange(n_depths)
    else:
        sub = np.linspace(0, n_depths - 1, naive_depths + 2)[1:-1].round().astype(int)
    scale = n_depths / len(sub)
    if naive_row:
        row_w = np.zeros_like(weights)
        row_w[n_views // 2] = 1.0 / n_views
        row_views = views[n_views // 2 : n_views // 2 + 1]
        row_off = offsets[n_views // 2 : n_views // 2 + 1]
        t, mem, out = measure(
            naive_stack,
            (row_views, row_off, row_w[n_views // 2 : n_views // 2 + 1], alphas[sub]),
            {},
            1,
        )
        naive_ref = exact_stack(spectra, period, offsets, row_w, alphas[sub], size, size)
        scale *= n_views
        views_note = f"centre row only (PSNR vs exact row aperture), time x{n_views}; "
    else:
        t, mem, out = measure(naive_stack, (views, offsets, weights, alphas[sub]), {}, 1)
        naive_ref = ref[sub]
        views_note = ""
    if len(sub) == n_depths and not naive_row:
        note = ""
    else:
        picked = ", ".join(f"{a:.3g}" for a in alphas[sub])
        note = f"{views_note}ran alpha {picked} only; time x{n_depths / len(sub):g}"
    p_sub = psnr(out, naive_ref, margin)
    yield (label, "naive ndimage.shift loop", (t[0] * scale, t[1] * scale), mem, p_sub, p_sub, note)
    del out
    for name, fn, kwargs in METHODS:
        if methods and name not in methods:
            continue
        t, mem, out = measure(fn, (views, offsets, weights, alphas), kwargs, reps)
        p_all, p_sub = psnr(out, ref, margin), psnr(out[sub], ref[sub], margin)
        yield (label, name, t, mem, p_all, p_sub, "")
        del out


def auto_rows(cases, repeats: int):
    """What ``method="auto"`` picks against what runs faster, per job (grid, size, depths).

    Both methods run on the same band-limited light field (fastest of ``repeats``); the
    cost model's predictions and its choice are printed beside the measured times.
    """
    t0 = time.perf_counter()
    costs = timed_costs()
    print(f"cost model timed now in {time.perf_counter() - t0:.2f} s: {costs.as_dict()}")
    print(f"auto uses this machine's kept costs ({costs_file()}): {measured_costs().as_dict()}")
    head = (
        f"{'job':<24} {'shift-add s':>12} {'pred':>7} {'fourier s':>10} {'pred':>7} "
        f"{'faster':>14} {'auto':>14}  verdict"
    )
    print(head)
    print("-" * len(head), flush=True)
    for n_views, size, n_depths in cases:
        views, offsets, _, _ = make_lightfield(n_views, size, size, seed=size)
        weights = np.full((n_views, n_views), 1.0 / n_views**2)
        alphas = np.linspace(*ALPHA_RANGE, n_depths)
        plan = plan_views(offsets, weights, alphas)
        pred = predict(plan, size, size, 3, costs=costs)
        choice = choose_method(plan, (size, size, 3))
        took = {}
        for name, fn in (("shift-add", shift_add_stack), ("fourier-slice", fourier_slice_stack)):
            best = math.inf
            for _ in range(repeats):
                t1 = time.perf_counter()
                fn(views, offsets, weights, alphas)
                best = min(best, time.perf_counter() - t1)
            took[name] = best
        faster = min(took, key=took.__getitem__)
        lost = took[choice.method] / took[faster]
        verdict = "right" if choice.method == faster else f"wrong: {lost:.2f}x the faster"
        print(
            f"{f'{n_views}x{n_views}x{size}^2, {n_depths} depths':<24} "
            f"{took['shift-add']:12.3f} {pred['shift-add']:7.3f} {took['fourier-slice']:10.3f} "
            f"{pred['fourier-slice']:7.3f} {faster:>14} {choice.method:>14}  {verdict}",
            flush=True,
        )
    print("auto: the method the cost model picks (times: fastest of repeats, wall seconds)")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small sizes (CI smoke run)")
    parser.add_argument("--sizes", type=int, nargs="*", help="view sizes in px")
    parser.add_argument("--naive-depths", type=int, help="depths the naive loop runs")
    parser.add_argument(
        "--naive-row",
        action="store_true",
        help="naive loop on the centre row of views only, time scaled (for 1024 px)",
    )
    parser.add_argument(
        "--methods", nargs="*", help="subset of: " + ", ".join(m[0] for m in METHODS)
    )
    parser.add_argument(
        "--auto-only", action="store_true", help="only the method=auto table (cost model)"
    )
    args = parser.parse_args(argv)
    auto_cases = (
        [(5, 64, 8), (9, 64, 32)]
        if args.quick
        else [(9, 128, 8), (9, 128, 32), (9, 256, 32), (17, 128, 32), (5, 256, 32),
              (17, 256, 8), (9, 512, 32)]
    )  # fmt: skip
    auto_rows(auto_cases, 1 if args.quick else 3)
    if args.auto_only:
        return 0
    if args.quick:
        sizes, n_views, n_depths, naive, repeats = [64], 5, 8, 8, 3
    else:
        sizes, n_views, n_depths, naive, repeats = [512, 1024], 17, 32, None, 1
    sizes = args.sizes or sizes
    naive = args.naive_depths or naive
    print(f"focal stack of {n_depths} depths, alpha {ALPHA_RANGE[0]}..{ALPHA_RANGE[1]} px/view")
    head = (
        f"{'size':<20} {'method':<26} {'wall s':>9} {'cpu s':>9} {'speed-up':>9} "
        f"{'peak MiB':>9} {'PSNR dB':>8} {'PSNR@naive':>10}  note"
    )
    print(head)
    print("-" * len(head), flush=True)
    for size in sizes:
        # the naive loop takes ~0.3 s per 1024 px channel shift: a subset of depths
        n_naive = naive or (2 if size <= 512 else 1)
        base = None
        for label, name, t, mem, p, ps, note in bench_size(
            size, n_views, n_depths, n_naive, repeats, args.methods, args.naive_row
        ):
            base = base or t
            p_txt = "" if name.startswith("naive") and note else f"{p:.2f}"
            print(
                f"{label:<20} {name:<26} {t[0]:9.3f} {t[1]:9.3f} {base[1] / t[1]:8.1f}x "
                f"{mem:9.0f} {p_txt:>8} {ps:10.2f}  {note}",
                flush=True,
            )
    print(
        "PSNR dB: all depths, interior; PSNR@naive: the depths the naive loop ran. "
        "speed-up: naive CPU time / CPU time (CPU seconds of all threads: robust to a "
        "shared, loaded machine; wall seconds are shown too)."
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Which refocus method runs faster here: a cost model timed on this machine.

Both methods compute the same focal stack (:mod:`pipeline.lightfield.refocus`); their
costs scale differently with the grid, the image, the shift range and the depths:

``"shift-add"`` (:mod:`pipeline.lightfield.shift_add`)
    ``a_s X_s + b_s Y_s``: ``X_s = views x padded pixels x channels`` (mirror padding and
    the B-spline prefilter of every view, once), ``Y_s = depths x taps x channels x
    (views x padded rows + row groups x rows) x columns`` (one pass per view and depth
    horizontally, per row group and depth vertically).
``"fourier-slice"`` (:mod:`pipeline.lightfield.fourier_slice`)
    ``a_f X_f + b_f Y_f``: ``X_f = views x channels x P log2 P`` (padding, fading and one
    real FFT of every view, ``P`` its padded pixels), ``Y_f = depths x channels x (Kx Hp
    (views + row groups) + P log2 P)`` (the spectra's multiply-adds per frequency, then
    one inverse FFT per depth).

:func:`timed_costs` finds ``a`` and ``b`` of each method by timing the methods
themselves on two small synthetic jobs that differ in their number of depths (about
0.3 s on an idle 2-core machine; the median of three runs each).
:func:`measured_costs` does that once per machine and keeps the result in the user
cache directory (``lightfield-costs-*.json`` beside the compiled kernels): the choice
of method then does not change from run to run, or between a serial run and a
cluster's workers on the same machine, so processing gives the same bits (the two
methods agree only to interpolation accuracy). Delete the file to re-time. Timing the real code, not
primitives, keeps what the counts leave out: BLAS threading on small products, strided
copies, Python overhead. On a 2-core machine under heavy load the Fourier method's
small BLAS products slow down by 3-10x from one run to the next (OpenBLAS threads
competing for the cores), and no model predicts that well.
:func:`predict` then gives each method's seconds for a job, and ``method="auto"`` runs
the cheaper one.
"""

from __future__ import annotations

import contextlib
import functools
import json
import math
import os
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.lightfield._geometry import ViewPlan, plan_views
from pipeline.lightfield.fourier_slice import TAPER, fourier_slice_stack, odd_fast_len
from pipeline.lightfield.shift_add import shift_add_stack


@dataclass(frozen=True)
class Costs:
    """Seconds per unit of the work counts of the module docstring, on this machine."""

    shift_add_fixed: float
    shift_add_per_depth: float
    fourier_fixed: float
    fourier_per_depth: float

    def as_dict(self) -> dict[str, float]:
        """JSON-ready form."""
        return {k: float(v) for k, v in self.__dict__.items()}


def work(
    plan: ViewPlan, height: int, width: int, channels: int, *, order: int = 3
) -> dict[str, tuple[float, float]]:
    """The work counts ``(X, Y)`` of each method for the job ``plan`` describes."""
    depths = plan.dx.shape[0]
    groups, per = plan.index.shape
    views = int((plan.weight > 0).sum())
    taps = order + 1
    pad = math.ceil(plan.max_shift) + order + 2
    hpad, wpad = height + 2 * pad, width + 2 * pad
    sa = (
        float(views * hpad * wpad * channels),
        float(depths * taps * channels * (views * hpad + groups * height) * width),
    )
    fpad = math.ceil(plan.max_shift) + 2 + TAPER
    hp, wp = odd_fast_len(height + 2 * fpad), odd_fast_len(width + 2 * fpad)
    kx = wp // 2 + 1
    fft = hp * wp * math.log2(hp * wp)
    fs = (
        float(views * channels * fft),
        float(depths * channels * (kx * hp * (per * groups + groups) + fft)),
    )
    return {"shift-add": sa, "fourier-slice": fs}


def _typical(fn: Callable[[], object], repeat: int = 3) -> float:
    """Median seconds of ``repeat`` runs: on a busy machine, what a run meets there."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def _solve(
    t1: float, t2: float, w1: tuple[float, float], w2: tuple[float, float]
) -> tuple[float, float]:
    """``(a, b)`` with ``a X + b Y = t`` at two jobs; never negative."""
    m = np.array([w1, w2])
    a, b = np.linalg.solve(m, np.array([t1, t2]))
    if a < 0 or b < 0:  # timing noise: charge everything to the per-depth part
        a, b = 0.0, t2 / w2[1]
    return float(a), float(b)


#: bump when :func:`work` or :func:`timed_costs` change meaning (old cached costs retire)
COST_MODEL_VERSION = 1


def costs_file() -> Path:
    """Where this machine's costs are kept (see the module docstring)."""
    from pipeline._jit import cache_dir

    key = f"{platform.machine()}-{os.cpu_count()}cpu-np{np.__version__}-v{COST_MODEL_VERSION}"
    return cache_dir().parent / f"lightfield-costs-{key}.json"


@functools.cache
def measured_costs() -> Costs:
    """Unit costs of this machine: timed once (:func:`timed_costs`), then read back.

    The first process to time them writes the file (created exclusively); every process,
    that one included, then uses what the file holds, so concurrent first runs agree.
    """
    path = costs_file()
    cached = _read_costs(path)
    if cached is not None:
        return cached
    costs = timed_costs()
    with contextlib.suppress(OSError):
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(costs.as_dict()))
        try:
            if path.exists():  # unreadable (damaged): replaced
                os.replace(tmp, path)
            else:
                os.link(tmp, path)  # exclusive: never replaces what another process wrote
        except FileExistsError:
            pass
        finally:
            tmp.unlink(missing_ok=True)
    return _read_costs(path) or costs


def _read_costs(path: Path) -> Costs | None:
    try:
        data = json.loads(path.read_text())
        return Costs(**{k: float(data[k]) for k in Costs.__dataclass_fields__})
    except (OSError, ValueError, KeyError, TypeError):
        return None


def timed_costs() -> Costs:
    """Time both methods on two small jobs (2 and 10 depths) and fit their unit costs."""
    rng = np.random.default_rng(0)
    n, size = 5, 96
    views = rng.random((n, n, size, size, 3), dtype=np.float32)
    offsets = np.stack(np.meshgrid(np.arange(n) - 2.0, np.arange(n) - 2.0), -1)
    weights = np.full((n, n), 1.0 / n**2)
    jobs = [np.linspace(-1.0, 1.0, d) for d in (2, 10)]
    shift_add_stack(views, offsets, weights, jobs[0])  # warm imports and caches
    fourier_slice_stack(views, offsets, weights, jobs[0])
    out = {}
    for name, fn in (("shift-add", shift_add_stack), ("fourier-slice", fourier_slice_stack)):
        times, counts = [], []
        for alphas in jobs:
            times.append(_typical(lambda a=alphas, f=fn: f(views, offsets, weights, a)))
            counts.append(work(plan_views(offsets, weights, alphas), size, size, 3)[name])
        out[name] = _solve(times[0], times[1], counts[0], counts[1])
    return Costs(*out["shift-add"], *out["fourier-slice"])


def predict(
    plan: ViewPlan,
    height: int,
    width: int,
    channels: int,
    *,
    order: int = 3,
    costs: Costs | None = None,
) -> dict[str, float]:
    """Predicted seconds of each method for the job ``plan`` describes.

    ``costs`` defaults to :func:`measured_costs` (timed once per machine).
    """
    c = costs or measured_costs()
    w = work(plan, height, width, channels, order=order)
    xs, ys = w["shift-add"]
    xf, yf = w["fourier-slice"]
    return {
        "shift-add": c.shift_add_fixed * xs + c.shift_add_per_depth * ys,
        "fourier-slice": c.fourier_fixed * xf + c.fourier_per_depth * yf,
    }


__all__ = ["Costs", "costs_file", "measured_costs", "predict", "timed_costs", "work"]

"""HDR merge: accuracy and speed against OpenCV and colour-hdri, same data, same run.

    python bench/merge.py            # every table (about 20 minutes on 2 cores)
    python bench/merge.py --quick    # small sizes, 4 Memorial folds (smoke test)
    python bench/merge.py --only endtoend   # one table: accuracy, speed, memorial,
                                            # endtoend, ghosts or colour

Rows (one table):

* ``accuracy``: simulator brackets (5 frames, 2 stops apart) of the sky scene, static /
  moving disc / camera shake / both, through the JPEG path (recovered response) and the
  raw path (DNG mosaics). Error against the simulator's truth radiance of the reference
  (middle) frame, after a per-channel scale fit (median log ratio): mean |log2| in
  stops, PSNR-L (linear, truth max = 1) and PSNR-mu (mu-law, mu = 5000, same scale).
  Peers: OpenCV CalibrateDebevec + MergeDebevec, CalibrateRobertson + MergeRobertson,
  colour-hdri camera_response_functions_Debevec1997 + image_stack_to_HDRI (for raw:
  on rawpy's linear 16-bit development of each frame).
* ``speed``: 7 frames of a synthetic 1e4:1 scene, 8-bit (given the true response to
  every method: merge only) and 14-bit raw mosaics. Median time, peak RSS growth, error;
  the memory-bandwidth floor (one read of every input byte + one write of the radiance
  output) and rawpy's decode of the same frames are measured in the same run; ratios
  printed. The floor is the faster of a one-thread numpy pass and a numba pass on every
  core (hdrig's kernels use every core, so the floor must too). hdrig also returns a
  variance image and flags: a second floor row writes those too (shown beside the
  radiance-only floor, which stays the goal's reference).
  hdrig's merge kernels are numba-compiled and cached on disk; the note gives the first
  call of the process (loading them), the median includes it as one of the runs.
* ``memorial``: leave-one-out re-exposure error on Debevec's Memorial Church (16 film
  frames), 8-bit levels on pixels 8..247 (blue border markers excluded), ours beside
  OpenCV CalibrateDebevec defaults and (samples=1000, lambda=10), + MergeDebevec; the
  first row is ``rig merge``'s full defaults (automatic response, align, deghost).
* ``endtoend``: whole-process ``rig merge`` with its defaults against a plain OpenCV
  script (read, MTB align, CalibrateDebevec, MergeDebevec, write EXR) on 7 JPEGs at 1,
  6 and 24 MP, median of 3 in the same run, wall and CPU seconds; the decode and EXR
  write both pay, and the start-up of each process, measured beside them.
* ``ghosts``: static brackets (Memorial subsets, brackets rendered from the Memorial
  radiance through steep curves and 4:2:0 JPEG, the simulator's sky through three
  curves): fraction of pixels flagged as ghosts (goal < 0.5%); the simulator's moving
  disc: recall and false flags away from its path.
* ``colour``: JPEG-only neutral wedges (worst channel deviation, goal 2%) and colour
  speckle in the darkest quarter against OpenCV on the same brackets.
"""

from __future__ import annotations

import os

# The machine is shared: a threaded BLAS would oversubscribe it (and time itself).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import gc
import io
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

TIMES5 = [1 / 1000, 1 / 250, 1 / 60, 1 / 15, 1 / 4]
TIMES7 = [1 / 4000, 1 / 1000, 1 / 250, 1 / 60, 1 / 15, 1 / 4, 1.0]
MEMORIAL = next(
    (
        p
        for p in (
            Path(__file__).resolve().parents[2] / "shared" / "data" / "memorial",
            Path("/work/shared/data/memorial"),
        )
        if p.is_dir()
    ),
    Path(__file__).resolve().parents[2] / "shared" / "data" / "memorial",
)
MU = 5000.0

ROWS: list[dict] = []
#: Seconds of each run of the last :func:`measure` call, in order.
LAST_TIMES: list[float] = []


# ----------------------------------------------------------------------------- metrics


def _status_kb(field: str) -> int:
    """A kB figure of /proc/self/status (``VmRSS``, ``VmHWM``), 0 if absent."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    return 0


def _rss_kb() -> int:
    return _status_kb("VmRSS")


def _peak_kb() -> int:
    return _status_kb("VmHWM")


def _reset_peak() -> None:
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
    except OSError:
        pass


def measure(fn, runs: int):
    """Median seconds, peak RSS growth (MB) and the last result of ``fn()``."""
    times, peaks, out = [], [], None
    for _ in range(runs):
        out = None
        gc.collect()
        base = _rss_kb()
        _reset_peak()
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
        peaks.append(max(0, _peak_kb() - base) / 1024.0)
    LAST_TIMES[:] = times
    return statistics.median(times), max(peaks), out


def scale_fit(est: np.ndarray, truth: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """est scaled per channel by the median ratio to truth over ``mask``."""
    est = np.nan_to_num(np.asarray(est, np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    ok = mask & (est > 0).all(2) & (truth > 0).all(2)
    if ok.sum() < 10:
        return est
    s = np.median(np.log2(truth[ok]) - np.log2(est[ok]), axis=0)
    return est * 2.0**s


def errors(est: np.ndarray, truth: np.ndarray, mask: np.ndarray | None = None):
    """(mean |log2| stops, PSNR-L dB, PSNR-mu dB) after a per-channel scale fit."""
    truth = np.asarray(truth, np.float64)
    m = np.ones(truth.shape[:2], bool) if mask is None else mask
    e = scale_fit(est, truth, m)
    ok = m & (e > 0).all(2) & (truth > 0).all(2)
    stops = float(np.mean(np.abs(np.log2(e[ok]) - np.log2(truth[ok])))) if ok.any() else np.inf
    peak = float(truth[m].max())
    a, b = np.clip(e[m] / peak, 0, None), truth[m] / peak
    mse_l = float(np.mean((a - b) ** 2))
    ta, tb = np.log1p(MU * a) / np.log1p(MU), np.log1p(MU * b) / np.log1p(MU)
    mse_mu = float(np.mean((ta - tb) ** 2))

    def psnr(x: float) -> float:
        return 10 * np.log10(1.0 / x) if x > 0 else np.inf

    return stops, psnr(mse_l), psnr(mse_mu)


def add(case, method, size, seconds=None, peak_mb=None, err=None, note=""):
    stops, pl, pm = err if isinstance(err, tuple) else (err, None, None)
    ROWS.append(dict(case=case, method=method, size=size, seconds=seconds, peak=peak_mb,
                     stops=stops, pl=pl, pm=pm, note=note))  # fmt: skip


# ----------------------------------------------------------------------------- peers


def opencv_debevec(frames8, times, samples=70, lam=10.0):
    import cv2

    bgr = [np.ascontiguousarray(f[..., ::-1]) for f in frames8]
    t = np.asarray(times, np.float32)
    resp = cv2.createCalibrateDebevec(samples, lam).process(bgr, t)
    hdr = cv2.createMergeDebevec().process(bgr, t, resp)
    return hdr[..., ::-1], resp[:, 0, ::-1]


def opencv_robertson(frames8, times):
    import cv2

    bgr = [np.ascontiguousarray(f[..., ::-1]) for f in frames8]
    t = np.asarray(times, np.float32)
    resp = cv2.createCalibrateRobertson().process(bgr, t)
    hdr = cv2.createMergeRobertson().process(bgr, t, resp)
    return hdr[..., ::-1]


def colour_hdri_ldr(frames8, times):
    import colour_hdri

    stack = colour_hdri.ImageStack()
    for f, t in zip(frames8, times, strict=True):
        img = colour_hdri.Image()
        img.data = f.astype(np.float64) / 255.0
        img.metadata = colour_hdri.Metadata(f_number=8.0, exposure_time=t, iso=100)
        stack.append(img)
    crf = colour_hdri.camera_response_functions_Debevec1997(stack)
    crf = crf[1:-1]
    crf = np.vstack([crf[0], crf, crf[-1]])  # colour's own examples pad the end codes
    return colour_hdri.image_stack_to_HDRI(stack, camera_response_functions=crf)


def colour_hdri_linear(images, times):
    import colour_hdri

    stack = colour_hdri.ImageStack()
    for f, t in zip(images, times, strict=True):
        img = colour_hdri.Image()
        img.data = f
        img.metadata = colour_hdri.Metadata(f_number=8.0, exposure_time=t, iso=100)
        stack.append(img)
    return colour_hdri.image_stack_to_HDRI(stack)


def rawpy_linear(dng: bytes) -> np.ndarray:
    import rawpy

    with rawpy.imread(io.BytesIO(dng)) as r:
        rgb = r.postprocess(gamma=(1, 1), no_auto_bright=True, output_bps=16, use_camera_wb=False,
                            user_wb=[1, 1, 1, 1], output_color=rawpy.ColorSpace.raw,
                            user_flip=0)  # fmt: skip
    return rgb.astype(np.float64) / 65535.0


# ----------------------------------------------------------------------------- accuracy


def accuracy(width: int, height: int, runs: int) -> None:
    from simulators.scenes import SkyEnvironment
    from simulators.scenes.variation import Moving, Shake
    from simulators.shoot import shoot_bracket

    ref = 2
    scenes = {
        "static": lambda: SkyEnvironment(seed=0),
        "shake": lambda: Shake(SkyEnvironment(seed=0), 1.5, reference_frame=ref),
        "moving": lambda: Moving(SkyEnvironment(seed=0), velocity=(0.15, 0.0)),
        "moving+shake": lambda: Shake(
            Moving(SkyEnvironment(seed=0), velocity=(0.15, 0.0)), 1.5, reference_frame=ref
        ),
    }
    size = f"{width}x{height}x5"
    for name, make in scenes.items():
        b = shoot_bracket(make(), TIMES5, width=width, height=height, seed=1)
        accuracy_case(name, b, ref, size, runs)


def accuracy_case(name: str, b, ref: int, size: str, runs: int) -> None:
    from pipeline.io import read_raw
    from pipeline.merge import merge, merge_raw

    truth_cam = b.truth.per_frame[min(ref, len(b.truth.per_frame) - 1)].radiance
    to_scene = np.linalg.inv(np.asarray(b.truth.camera_from_scene, np.float64))
    truth_srgb = truth_cam.astype(np.float64) @ to_scene.T
    truth_srgb = np.maximum(truth_srgb, 1e-12)
    inner = np.zeros(truth_cam.shape[:2], bool)
    inner[6:-6, 6:-6] = True  # shifted borders are nobody's data
    frames8 = [f.rgb8 for f in b.frames]
    case = f"accuracy jpeg {name}"
    t, p, r = measure(lambda: merge(frames8, TIMES5), runs)
    add(case, "hdrig noise", size, t, p, errors(r.radiance, truth_srgb, inner),
        f"resp {r.info['response']}; motion {r.info.get('motion_found')}")  # fmt: skip
    t, p, r = measure(lambda: merge(frames8, TIMES5, weights="hat", align="off",
                                    deghost="off"), runs)  # fmt: skip
    add(case, "hdrig hat, no align/deghost", size, t, p, errors(r.radiance, truth_srgb, inner))
    t, p, r = measure(lambda: opencv_debevec(frames8, TIMES5)[0], runs)
    add(case, "OpenCV Debevec", size, t, p, errors(r, truth_srgb, inner))
    t, p, r = measure(lambda: opencv_robertson(frames8, TIMES5), runs)
    add(case, "OpenCV Robertson", size, t, p, errors(r, truth_srgb, inner))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t, p, r = measure(lambda: colour_hdri_ldr(frames8, TIMES5), runs)
    add(case, "colour-hdri Debevec", size, t, p, errors(r, truth_srgb, inner))

    raws = [read_raw(f.dng) for f in b.frames]
    case = f"accuracy raw {name}"
    t, p, r = measure(lambda: merge_raw(raws, TIMES5, white_balance=False), runs)
    add(case, "hdrig raw noise", size, t, p, errors(r.radiance, truth_cam, inner),
        f"motion {r.info.get('motion_found')}; "
        f"aligned {r.info.get('align_detected')}")  # fmt: skip
    t, p, r = measure(lambda: merge_raw(raws, TIMES5, white_balance=False, weights="hat",
                                        align="off", deghost="off"), runs)  # fmt: skip
    add(case, "hdrig raw hat, no align/deghost", size, t, p,
        errors(r.radiance, truth_cam, inner))  # fmt: skip
    lin = [rawpy_linear(f.dng) for f in b.frames]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t, p, r = measure(lambda: colour_hdri_linear(lin, TIMES5), runs)
    add(case, "rawpy + colour-hdri", size, t, p, errors(r, truth_cam, inner),
        "time excludes rawpy")  # fmt: skip


# ----------------------------------------------------------------------------- speed


def synthetic_scene(h: int, w: int, seed: int = 0) -> np.ndarray:
    """Smooth random radiance, about 1e4:1, grey-ish with colour variation."""
    import cv2

    rng = np.random.default_rng(seed)
    small = rng.standard_normal((max(4, h // 64), max(4, w // 64), 3)).astype(np.float32)
    big = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    return np.exp2(2.2 * big[..., :1] + 0.3 * big).astype(np.float32)


def gamma_frames(rad: np.ndarray, times, rng) -> list[np.ndarray]:
    out = []
    for t in times:
        v = np.clip(rad * (t * 8.0), 0, 1)
        v = np.clip(v + 0.004 * rng.standard_normal(v.shape, dtype=np.float32), 0, 1)
        out.append(np.round(255 * v ** (1 / 2.2)).astype(np.uint8))
    return out


def raw_frames(rad: np.ndarray, times, rng):
    """14-bit RGGB mosaics of ``rad`` (Poisson-Gaussian), as pipeline RawFrames."""
    from pipeline.io.raw import RawFrame

    h, w = rad.shape[:2]
    cfa = np.array([[0, 1], [1, 2]])
    chan = np.tile(cfa, (h // 2, w // 2))
    lin = np.take_along_axis(rad, chan[..., None], axis=2)[..., 0]
    black, white, full = 512.0, 16383.0, 20000.0
    out = []
    for t in times:
        e = np.clip(lin * (t * 8.0), 0, None) * full
        e = rng.poisson(np.minimum(e, 4 * full)).astype(np.float32)
        dn = black + e * ((white - black) / full) + 2.0 * rng.standard_normal((h, w), np.float32)
        out.append(RawFrame(
            mosaic=np.clip(np.round(dn), 0, white).astype(np.uint16), cfa=cfa,
            black_level=np.full((2, 2), black), white_level=np.full((2, 2), white),
            wb_multipliers=np.ones(3), color_matrix=np.eye(3), exposure_time=t,
        ))  # fmt: skip
    return out


def _floor_kernels():
    """numba kernel of the floor: every core reads each input row and writes its outputs."""
    import numba as nb

    @nb.njit(parallel=True, nogil=True, cache=False)
    def read_write(inputs, floats, flags):  # pragma: no cover - compiled
        h = inputs[0].shape[0]
        acc = np.zeros(h, np.int64)
        for y in nb.prange(h):
            m = 0
            for j in range(len(inputs)):
                m = max(m, np.int64(inputs[j][y].ravel().max()))
            for k in range(len(floats)):
                floats[k][y].ravel()[:] = np.float32(1.0)
            if flags.shape[0] == h:
                flags[y].ravel()[:] = np.uint8(1)
            acc[y] = m
        return acc.max()

    return read_write


def _floor(inputs, outs, runs: int) -> tuple[float, float]:
    """Seconds of one read of ``inputs`` and one write of ``outs``: (numpy, numba).

    numpy runs on one thread, numba on every core.

    Every output is written once already (its pages are mapped), as a reused buffer's
    are. ``outs`` are float32 arrays of the inputs' height, and at most one uint8 flags.
    """
    for o in outs:
        o.fill(0)

    def run_numpy():
        for f in inputs:
            f.max()  # SIMD reduction: reads every byte once
        for o in outs:
            o.fill(1)  # writes every output byte once

    kernel = _floor_kernels()
    floats = tuple(o for o in outs if o.dtype == np.float32)
    flags = next((o for o in outs if o.dtype == np.uint8), np.zeros((0, 0), np.uint8))
    ins = tuple(inputs)
    if ins[0].shape[0] != floats[0].shape[0]:  # raw mosaics: two rows per output row
        ins = tuple(f.reshape(floats[0].shape[0], -1) for f in ins)

    def run_numba():
        kernel(ins, floats, flags)

    run_numba()  # compile
    t_np, _, _ = measure(run_numpy, runs)
    t_nb, _, _ = measure(run_numba, runs)
    return t_np, t_nb


#: the last floor's (numpy one thread, numba every core) seconds, for the notes
FLOOR_PARTS: dict[str, tuple[float, float]] = {}


def _floor_note(which: str) -> str:
    t_np, t_nb = FLOOR_PARTS[which]
    return f"numpy 1 thread {t_np:.3f} s, numba {os.cpu_count()} cores {t_nb:.3f} s"


def bandwidth_floor(inputs, out_shape, runs: int) -> float:
    """One read of every input byte plus one write of the radiance: the faster of two.

    A single-threaded numpy pass (``max`` reads each byte with SIMD, ``fill`` writes)
    and a numba pass on every core, which is what hdrig's kernels use: on a machine
    where one core cannot saturate memory the second is the lower, honest floor.
    """
    parts = _floor(inputs, [np.empty(out_shape, np.float32)], runs)
    FLOOR_PARTS["radiance"] = parts
    return min(parts)


def bandwidth_floor_all_outputs(inputs, out_shape, runs: int) -> float:
    """:func:`bandwidth_floor` writing every output hdrig returns, not only radiance.

    hdrig also returns a per-pixel variance (same shape as the radiance) and uint8
    flags (H, W); this floor reads the inputs once and writes all three once. It is
    shown beside the radiance-only floor (the goal's definition), not instead of it.
    """
    outs = [np.empty(out_shape, np.float32), np.empty(out_shape, np.float32),
            np.empty(out_shape[:2], np.uint8)]  # fmt: skip
    parts = _floor(inputs, outs, runs)
    FLOOR_PARTS["all"] = parts
    return min(parts)


def _least_merge_kernel():
    """numba kernel of the least table merge: per sample one code load, one table load, one add."""
    import numba as nb

    @nb.njit(parallel=True, nogil=True, cache=False)
    def least_merge(frames, wl, out):  # pragma: no cover - compiled
        h, w, _ = out.shape
        t0, t1, t2 = wl[:, 0, :], wl[:, 1, :], wl[:, 2, :]
        for y in nb.prange(h):
            for x in range(w):
                a0 = np.complex64(0.0)
                a1 = np.complex64(0.0)
                a2 = np.complex64(0.0)
                for j in range(len(frames)):
                    px = frames[j][y, x]
                    a0 += t0[j, px[0]]
                    a1 += t1[j, px[1]]
                    a2 += t2[j, px[2]]
                out[y, x, 0] = a0.real / a0.imag
                out[y, x, 1] = a1.real / a1.imag
                out[y, x, 2] = a2.real / a2.imag

    return least_merge


def merge_floor_parts(frames, curve, runs: int) -> tuple[float, float]:
    """Seconds of the least table merge and of a fresh output's first touch.

    The least merge is hdrig's noise-weighted sum (the same ``(w x, w)`` tables) with
    everything else taken out: no flags, no variance, no finite checks, radiance only,
    written into an array whose pages are mapped. ``pages`` touches fresh radiance,
    variance and flags arrays once per 4 KiB, as every call that returns new arrays must.
    Together they bound what any fused table merge on this machine can reach.
    """
    from pipeline.merge import engine
    from pipeline.merge.weights import ldr_model

    models = [ldr_model(curve, t, weights="noise") for t in TIMES7]
    wl, _ = engine._lut_tables(models, 3, False)
    h, w, _ = frames[0].shape
    out = np.zeros((h, w, 3), np.float32)
    kernel = _least_merge_kernel()
    ins = tuple(frames)
    kernel(ins, wl, out)  # compile

    def pages():
        for shape, dtype in (((h, w, 3), np.float32), ((h, w, 3), np.float32), ((h, w), np.uint8)):
            np.empty(shape, dtype).reshape(-1)[::4096] = 0

    t_lut, _, _ = measure(lambda: kernel(ins, wl, out), runs)
    t_pages, _, _ = measure(pages, runs)
    return t_lut, t_pages


def dng_bytes(raws) -> list[bytes]:
    from simulators.dng import encode_dng
    from simulators.frames import ExposureSettings
    from simulators.sensor import SensorModel

    model = SensorModel()
    out = []
    for r in raws:
        m = SensorModel(**{**vars(model), "black_level": 512, "white_level": 16383}) \
            if hasattr(model, "__dict__") else model  # fmt: skip
        out.append(encode_dng(r.mosaic, m, ExposureSettings(r.exposure_time, 8.0, 100)))
    return out


def speed(sizes, runs: int) -> None:
    from pipeline.response import ResponseCurve

    rng = np.random.default_rng(0)
    z = np.arange(256, dtype=np.float64)
    curve = ResponseCurve(z, np.repeat(((z / 255) ** 2.2)[:, None], 3, 1), 255, "true")
    cv_resp = np.repeat(np.maximum((z / 255) ** 2.2, 1e-6)[:, None], 3, 1).astype(np.float32)
    cv_resp = cv_resp.reshape(256, 1, 3)
    for label, (w, h) in sizes.items():
        speed_ldr(label, w, h, runs, rng, curve, cv_resp)
        gc.collect()
        speed_raw(label, w, h, runs, rng)
        gc.collect()


def speed_ldr(label, w, h, runs, rng, curve, cv_resp) -> None:
    import cv2

    from pipeline.merge import merge

    rad = synthetic_scene(h, w)
    truth = rad * 8.0
    frames = gamma_frames(rad, TIMES7, rng)
    size = f"{label} 8-bit x7"
    floor = bandwidth_floor(frames, (h, w, 3), runs)
    add("speed 8-bit", "bandwidth floor", size, floor, None, None,
        "1 read in + 1 write of the radiance only; " + _floor_note("radiance"))  # fmt: skip
    floor_all = bandwidth_floor_all_outputs(frames, (h, w, 3), runs)
    add("speed 8-bit", "bandwidth floor, all hdrig outputs", size, floor_all, None, None,
        "1 read in + 1 write of radiance, variance, flags; " + _floor_note("all"))  # fmt: skip
    t_lut, t_pages = merge_floor_parts(frames, curve, runs)
    add("speed 8-bit", "  least table merge, radiance only", size, t_lut, None, None,
        f"{t_lut / floor:.1f}x floor, output mapped: a code load, a table load, an add "
        "per sample, then w x / w; nothing else")  # fmt: skip
    add("speed 8-bit", "  + first touch of fresh outputs", size, t_pages, None, None,
        f"{t_pages / floor:.1f}x floor: radiance, variance, flags; together "
        f"{(t_lut + t_pages) / floor:.1f}x")  # fmt: skip
    t, p, r = measure(lambda: merge(frames, TIMES7, response=curve, align="off",
                                    deghost="off"), runs)  # fmt: skip
    ours, first = t, LAST_TIMES[0]
    add("speed 8-bit", "hdrig noise (merge only)", size, t, p, errors(r.radiance, truth),
        f"{t / floor:.1f}x floor ({t / floor_all:.1f}x all-outputs floor); "
        f"+ variance, flags; 1st call {first:.2f} s")  # fmt: skip
    r = None
    t, p, r = measure(lambda: merge(frames, TIMES7, response=curve, weights="hat",
                                    align="off", deghost="off"), runs)  # fmt: skip
    add("speed 8-bit", "hdrig hat (merge only)", size, t, p, errors(r.radiance, truth),
        f"{t / floor:.1f}x floor ({t / floor_all:.1f}x all-outputs floor)")  # fmt: skip
    r = None
    t, p, r = measure(lambda: merge(frames, TIMES7, response=curve), runs)
    moved = any(dy or dx for dy, dx in r.shifts)
    add("speed 8-bit", "hdrig noise + align/deghost auto", size, t, p,
        errors(r.radiance, truth), f"{t / floor:.1f}x floor; shifts found: {moved} "
        f"({'numpy' if moved else 'kernel'} deghost path)")  # fmt: skip
    r = None
    t, p, r = measure(lambda: merge(frames, TIMES7, response=curve, align="off"), runs)
    add("speed 8-bit", "hdrig noise + deghost auto (align off)", size, t, p,
        errors(r.radiance, truth), f"{t / floor:.1f}x floor; fused consistency kernel")  # fmt: skip
    r = None
    bgr = [np.ascontiguousarray(f[..., ::-1]) for f in frames]
    tt = np.asarray(TIMES7, np.float32)
    mdeb = cv2.createMergeDebevec()
    t, p, r = measure(lambda: mdeb.process(bgr, tt, cv_resp), runs)
    add("speed 8-bit", "OpenCV MergeDebevec", size, t, p, errors(r[..., ::-1], truth),
        f"hdrig noise is {t / ours:.1f}x faster; radiance only")  # fmt: skip


def speed_raw(label, w, h, runs, rng) -> None:
    from pipeline.merge import merge_raw

    rad = synthetic_scene(h, w)
    truth = rad * 8.0
    raws = raw_frames(rad, TIMES7, rng)
    size = f"{label} 14-bit raw x7"
    floor = bandwidth_floor([r_.mosaic for r_ in raws], (h, w, 3), runs)
    add("speed raw", "bandwidth floor", size, floor, None, None,
        "1 read in + 1 write of the radiance only; " + _floor_note("radiance"))  # fmt: skip
    floor_all = bandwidth_floor_all_outputs([r_.mosaic for r_ in raws], (h, w, 3), runs)
    add("speed raw", "bandwidth floor, all hdrig outputs", size, floor_all, None, None,
        "1 read in + 1 write of radiance, variance, flags; " + _floor_note("all"))  # fmt: skip
    noise = (1.0 / 20000.0 * (16383 - 512) / 16383, (2.0 / (16383 - 512)) ** 2)
    t, p, r = measure(lambda: merge_raw(raws, TIMES7, white_balance=False, align="off",
                                        deghost="off", noise=noise), runs)  # fmt: skip
    ours, first = t, LAST_TIMES[0]
    add("speed raw", "hdrig raw (merge + demosaic)", size, t, p, errors(r.radiance, truth),
        f"{t / floor:.1f}x floor ({t / floor_all:.1f}x all-outputs floor); "
        f"+ variance, flags; 1st call {first:.2f} s")  # fmt: skip
    r = None
    t, p, r = measure(lambda: merge_raw(raws, TIMES7, white_balance=False), runs)
    moved = any(dy or dx for dy, dx in r.shifts)
    add("speed raw", "hdrig raw, noise est + align/deghost auto", size, t, p,
        errors(r.radiance, truth), f"{t / floor:.1f}x floor; shifts found: {moved} "
        f"({'numpy' if moved else 'kernel'} deghost path)")  # fmt: skip
    r = None
    dngs = dng_bytes(raws)
    raws = None
    gc.collect()

    def decode():
        import rawpy

        for d in dngs:
            with rawpy.imread(io.BytesIO(d)) as rp:
                rp.postprocess(gamma=(1, 1), no_auto_bright=True, output_bps=16)

    def unpack():
        import rawpy

        for d in dngs:
            with rawpy.imread(io.BytesIO(d)) as rp:
                np.asarray(rp.raw_image_visible).max()

    t, p, _ = measure(decode, runs)
    add("speed raw", "rawpy decode (postprocess) x7", size, t, p, None,
        f"hdrig merge adds {100 * ours / t:.0f}% of this")  # fmt: skip
    t2, p2, _ = measure(unpack, runs)
    add("speed raw", "rawpy unpack only x7", size, t2, p2, None,
        f"hdrig merge = {ours / t2:.1f}x unpack")  # fmt: skip


# ----------------------------------------------------------------------------- memorial


def memorial(step: int, folds) -> None:
    from pipeline.io import match_exposure_list, read_codes, read_exposure_list
    from pipeline.merge import merge
    from pipeline.response import recover_response

    files = sorted(MEMORIAL.glob("*.png"))
    times = np.array(match_exposure_list(
        read_exposure_list(MEMORIAL / "memorial.hdr_image_list.txt"), files))  # fmt: skip
    imgs = np.stack([read_codes(f)[0][::step, ::step] for f in files])
    valid = ~((imgs[..., 0] == 0) & (imgs[..., 1] == 0) & (imgs[..., 2] == 255))
    size = f"{imgs.shape[2]}x{imgs.shape[1]}x16"

    def loo(fit_merge):
        per_frame, pooled = [], []
        for k in folds:
            keep = np.arange(len(times)) != k
            hdr, to_codes = fit_merge(imgs[keep], times[keep], valid[keep])
            e = []
            for c in range(3):
                pred = to_codes(hdr[..., c] * times[k], c)
                zc = imgs[k, ..., c].astype(np.float64)
                m = (zc >= 8) & (zc <= 247) & valid[k]
                e.append(np.abs(pred - zc)[m])
            e = np.concatenate(e)
            per_frame.append(e.mean())
            pooled.append(e)
        return float(np.mean(per_frame)), float(np.concatenate(pooled).mean())

    def ours(**kw):
        def fit(st, tt, vv):
            curve = recover_response(list(st), tt, valid=vv, method="debevec1997", **kw)
            res = merge(list(st), tt, response=curve, align="off", deghost="off")
            return res.radiance, curve.to_codes

        return fit

    def cv(samples, lam):
        def fit(st, tt, vv):
            hdr, resp = opencv_debevec(list(st), tt, samples, lam)
            mono = np.maximum.accumulate(resp.astype(np.float64), axis=0)

            def to_codes(e, c):
                return np.interp(e, mono[:, c], np.arange(256))

            return hdr, to_codes

        return fit

    def defaults(st, tt, vv):
        # What `rig merge` does: the automatic response choice, align and deghost auto
        # (only the marker pixels are kept out of the response, as in every row).
        curve = recover_response(list(st), tt, valid=vv)
        res = merge(list(st), tt, response=curve)
        return res.radiance, curve.to_codes

    variants = [
        ("hdrig full defaults (auto response, align, deghost)", defaults),
        ("hdrig Debevec (defaults: histogram samples)", ours()),
        ("hdrig Debevec smoothness 1", ours(smoothness=1.0)),
        ("hdrig Debevec smoothness 10", ours(smoothness=10.0)),
        ("hdrig Debevec smoothness 30", ours(smoothness=30.0)),
        ("hdrig Debevec 512 quantiles", ours(quantiles=512)),
        ("hdrig Debevec 8192 quantiles", ours(quantiles=8192)),
        ("hdrig Debevec pixel samples", ours(sampling="pixels")),
        ("hdrig Debevec pixel samples, smoothness 30", ours(sampling="pixels", smoothness=30.0)),
        ("hdrig Debevec pixel samples 500", ours(sampling="pixels", samples=500)),
        ("hdrig Debevec pixel samples 5000", ours(sampling="pixels", samples=5000)),
        ("OpenCV Debevec defaults", cv(70, 10.0)),
        ("OpenCV Debevec 1000 samples, lambda 10", cv(1000, 10.0)),
    ]
    for name, fit in variants:
        t0 = time.perf_counter()
        per_frame, pooled = loo(fit)
        add("memorial leave-one-out", name, size, (time.perf_counter() - t0) / len(folds), None,
            per_frame, f"levels (frame mean); pooled {pooled:.2f}; {len(folds)} folds")  # fmt: skip


# ----------------------------------------------------------------------------- end to end

#: The peer of ``rig merge`` with its defaults: a plain OpenCV script (read, MTB align,
#: CalibrateDebevec, MergeDebevec, write EXR; EXR through OpenImageIO, ZIP, as this
#: OpenCV build has no EXR writer).
OPENCV_SCRIPT = r"""
import sys
import cv2
import numpy as np
import OpenImageIO as oiio
*files, times, out = sys.argv[1:]
t = np.array([float(eval(x)) for x in times.split(",")], np.float32)
imgs = [cv2.imread(f) for f in files]
cv2.createAlignMTB().process(imgs, imgs)
resp = cv2.createCalibrateDebevec().process(imgs, t)
hdr = cv2.createMergeDebevec().process(imgs, t, resp)
rgb = np.ascontiguousarray(hdr[..., ::-1])
spec = oiio.ImageSpec(rgb.shape[1], rgb.shape[0], 3, "float")
spec.attribute("compression", "zip")
o = oiio.ImageOutput.create(out)
o.open(out, spec)
o.write_image(rgb)
o.close()
"""


def _run(cmd) -> tuple[float, float]:
    """(wall seconds, CPU seconds of the child: user + system) of one process."""
    import resource
    import subprocess

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise RuntimeError(f"{cmd[0]} failed: {r.stderr[-500:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def _exr(path) -> np.ndarray:
    import OpenImageIO as oiio  # noqa: N813 - the library's own short name

    inp = oiio.ImageInput.open(str(path))
    img = inp.read_image(0, 0, 0, 3, "float")
    inp.close()
    return np.asarray(img, np.float64)


def _write_exr(path, image) -> None:
    from pipeline.io import write_image

    write_image(path, image)


def end_to_end(sizes_mp, runs: int) -> None:
    """Whole-process ``rig merge`` with its defaults against the OpenCV script.

    7 JPEG frames (quality 95) of the synthetic 1e4:1 scene, 2 stops apart, times
    given on the command line; both read the files, register, recover a response,
    merge and write a float EXR. Median of ``runs`` interleaved runs after one warm-up
    each (the warm-up is where numba loads or, the first time, compiles its kernels).
    CPU = user + system seconds of the process. Floors in the same run: decoding the
    7 files, and writing the result EXR (both tools do both).
    """
    import shutil
    import tempfile

    import cv2

    rig = shutil.which("rig", path=str(Path(sys.executable).parent))
    rig_cmd = [rig] if rig else [sys.executable, "-m", "rig.cli.main"]
    times = ",".join(f"1/{round(1 / t)}" if t < 1 else "1" for t in TIMES7)
    for mp in sizes_mp:
        w = round((mp * 1e6 * 1.5) ** 0.5)
        h = round(w / 1.5)
        size = f"{w}x{h} JPEG x7"
        d = Path(tempfile.mkdtemp(prefix="hdrig-e2e-"))
        try:
            rng = np.random.default_rng(0)
            rad = synthetic_scene(h, w)
            truth = rad * 8.0
            files = []
            for j, f in enumerate(gamma_frames(rad, TIMES7, rng)):
                p = d / f"f{j}.jpg"
                cv2.imwrite(str(p), np.ascontiguousarray(f[..., ::-1]),
                            [cv2.IMWRITE_JPEG_QUALITY, 95])  # fmt: skip
                files.append(str(p))
            del rad
            ours = [*rig_cmd, "merge", *files, "--times", times, "-o", str(d / "ours.exr")]
            peer = [sys.executable, "-c", OPENCV_SCRIPT, *files, times, str(d / "cv.exr")]
            warm, _ = _run(ours)
            _run(peer)
            got = {"ours": [], "cv": []}
            for _ in range(runs):
                got["ours"].append(_run(ours))
                got["cv"].append(_run(peer))
            med = {k: (statistics.median(a for a, _ in v), statistics.median(c for _, c in v))
                   for k, v in got.items()}  # fmt: skip
            err_ours = errors(_exr(d / "ours.exr"), truth)
            err_cv = errors(_exr(d / "cv.exr"), truth)
            t_dec, _, _ = measure(lambda paths=files: [cv2.imread(f) for f in paths], runs)
            img = np.ascontiguousarray(_exr(d / "cv.exr"), np.float32)
            t_wr, _, _ = measure(lambda im=img, out=d / "floor.exr": _write_exr(out, im), runs)
            ratio = med["cv"][0] / med["ours"][0]
            case = f"end to end {mp:g} MP"
            add(case, "rig merge (defaults), whole process", size, med["ours"][0], None, err_ours,
                f"CPU {med['ours'][1]:.2f} s; {ratio:.2f}x the OpenCV script's speed; "
                f"warm-up {warm:.1f} s")  # fmt: skip
            add(case, "OpenCV script (read, MTB, Debevec, EXR)", size, med["cv"][0], None, err_cv,
                f"CPU {med['cv'][1]:.2f} s")  # fmt: skip
            add(case, "  floor: decode the 7 JPEGs (cv2, serial)", size, t_dec, None, None,
                "both tools pay it")  # fmt: skip
            add(case, "  floor: write the float EXR (zip:1)", size, t_wr, None, None,
                "both tools pay it (OpenCV's at the default zip level)")  # fmt: skip
        finally:
            shutil.rmtree(d, ignore_errors=True)
    _startup_floor(runs)


def _startup_floor(runs: int) -> None:
    """What a process pays before any pixel: Python + imports, and numba's first call."""
    code = ("import numpy as np\nfrom pipeline.merge import _kernels\n"
            "a = np.zeros((8, 8, 3), np.uint8)\ng = np.empty((8, 8), np.float32)\n"
            "_kernels.grey_mean((a[..., 0], a[..., 1], a[..., 2]), g)")  # fmt: skip
    root = str(Path(__file__).resolve().parents[1])
    env_cmd = [sys.executable, "-c", f"import sys; sys.path.insert(0, {root!r})\n{code}"]
    cv_cmd = [sys.executable, "-c", "import cv2, numpy, OpenImageIO"]
    ours = [_run(env_cmd) for _ in range(runs)]
    peer = [_run(cv_cmd) for _ in range(runs)]
    add("end to end start-up", "python + merge kernels + numba's first call", "-",
        statistics.median(w for w, _ in ours), None, None,
        f"CPU {statistics.median(c for _, c in ours):.2f} s: a bound at small sizes")  # fmt: skip
    add("end to end start-up", "python + import cv2, numpy, OpenImageIO", "-",
        statistics.median(w for w, _ in peer), None, None,
        f"CPU {statistics.median(c for _, c in peer):.2f} s")  # fmt: skip


# ----------------------------------------------------------------------------- ghosts

#: Memorial rows and columns no frame's blue marker border touches.
MARKER_FREE = (slice(32, 748), slice(4, 505))


def _ghost_fraction(result) -> float:
    from pipeline.merge import GHOST

    return float(np.mean((result.flags & GHOST) != 0))


def _steep(x: np.ndarray, g: float) -> np.ndarray:
    x0 = 0.18
    xg = np.power(np.clip(x, 0, 1), g)
    return (xg / (xg + x0**g)) * (1 + x0**g)


def _jpeg(rgb: np.ndarray, quality: int) -> np.ndarray:
    import cv2

    params = [cv2.IMWRITE_JPEG_QUALITY, quality, cv2.IMWRITE_JPEG_SAMPLING_FACTOR,
              cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420]  # fmt: skip
    _, buf = cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., ::-1]), params)
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1].copy()


def ghosts(quick: bool) -> None:
    """False ghosts on static brackets (fraction flagged; goal < 0.5%) and recall on
    the simulator's moving disc, hdrig defaults (OpenCV's merge has no deghosting)."""
    import cv2

    from pipeline.io import match_exposure_list, read_codes, read_exposure_list, read_raw
    from pipeline.merge import GHOST, merge, merge_raw
    from simulators.scenes import SkyEnvironment
    from simulators.scenes.variation import Moving
    from simulators.shoot import shoot_bracket

    files = sorted(MEMORIAL.glob("*.png"))
    times = np.array(match_exposure_list(
        read_exposure_list(MEMORIAL / "memorial.hdr_image_list.txt"), files))  # fmt: skip
    imgs = [np.ascontiguousarray(read_codes(f)[0][MARKER_FREE]) for f in files]
    picks = {"all 16": slice(None), "every other (8)": slice(None, None, 2),
             "2 s .. 1/32 s (7)": slice(4, 11)}  # fmt: skip
    if quick:
        picks = {"2 s .. 1/32 s (7)": slice(4, 11)}
    for name, pick in picks.items():
        t0 = time.perf_counter()
        res = merge(imgs[pick], times[pick])
        note = f"{100 * _ghost_fraction(res):.3f}% flagged; motion {res.info['motion_found']}"
        add("static: false ghosts", f"Memorial {name}", "501x716",
            time.perf_counter() - t0, None, None, note)  # fmt: skip
    # Rendered here from the Memorial radiance: steep curves, noise, 4:2:0 JPEG, a
    # reference dark over most of the frame.
    rad = merge([im[::2, ::2] for im in imgs], times, align="off", deghost="off").radiance
    rad = rad.astype(np.float64) / np.percentile(rad, 99.5)
    rtimes = [1 / 64, 1 / 16, 1 / 4, 1.0, 4.0, 16.0, 64.0]
    for contrast in (1.5, 3.0, 5.0) if not quick else (3.0,):
        for quality in (75, 95):
            rng = np.random.default_rng(int(10 * contrast) + quality)
            frames = []
            for t in rtimes:
                v = rad * t * 0.5
                v = v + rng.standard_normal(v.shape) * np.sqrt(v / 2000 + 1e-6)
                frames.append(_jpeg(np.clip(np.rint(255 * _steep(v, contrast)), 0, 255)
                                    .astype(np.uint8), quality))  # fmt: skip
            dark = float(np.mean(frames[3].max(axis=2) < 16))
            t0 = time.perf_counter()
            res = merge(frames, rtimes)
            add("static: false ghosts", f"rendered, contrast {contrast:g}, JPEG q{quality}",
                "250x358x7", time.perf_counter() - t0, None, None,
                f"{100 * _ghost_fraction(res):.3f}% flagged; reference {100 * dark:.0f}% "
                "below code 16")  # fmt: skip
    for resp in ("srgb", "film", "measured"):
        b = shoot_bracket(SkyEnvironment(seed=0), TIMES5, width=384, height=256, seed=1,
                          formats=("jpeg",), response=resp, jpeg_quality=85)  # fmt: skip
        frames = [cv2.imdecode(np.frombuffer(f.jpeg, np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
                  for f in b.frames]  # fmt: skip
        t0 = time.perf_counter()
        res = merge(frames, TIMES5)
        add("static: false ghosts", f"simulator sky, {resp} curve, JPEG q85", "384x256x5",
            time.perf_counter() - t0, None, None,
            f"{100 * _ghost_fraction(res):.3f}% flagged")  # fmt: skip
    for velocity in ((0.15, 0.0), (0.05, 0.02)):
        b = shoot_bracket(Moving(SkyEnvironment(seed=0), velocity=velocity), TIMES5, width=192,
                          height=128, seed=1)  # fmt: skip
        masks = [r.layers["object_mask"] for r in b.truth.per_frame]
        moved = np.logical_or.reduce(masks)
        region = moved & ~masks[2]
        near = cv2.dilate(moved.astype(np.uint8), np.ones((13, 13), np.uint8)).astype(bool)
        for path in ("raw", "jpeg"):
            t0 = time.perf_counter()
            if path == "raw":
                res = merge_raw([read_raw(f.dng) for f in b.frames], TIMES5, white_balance=False)
            else:
                res = merge([f.rgb8 for f in b.frames], TIMES5)
            ghost = (res.flags & GHOST) != 0
            add("moving: recall", f"disc {velocity}, {path}", "192x128x5",
                time.perf_counter() - t0, None, None,
                f"recall {100 * ghost[region].mean():.0f}% of where it moved; "
                f"{100 * ghost[~near].mean():.2f}% flagged away from its path")  # fmt: skip


def colour(quick: bool) -> None:
    """JPEG-only colour: neutral wedge patches (worst |R/G - 1|, |B/G - 1|, goal 2%) and
    colour speckle in the darkest quarter against OpenCV on the same brackets."""
    import cv2

    from pipeline.merge import merge
    from simulators.scenes import SkyEnvironment
    from simulators.scenes.probe import ProbeStudio
    from simulators.scenes.wedge import Wedge
    from simulators.shoot import shoot_bracket

    def dec(b):
        return cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_COLOR)[..., ::-1].copy()

    def neutral(res, frames, pid):
        worst = 0.0
        for k in np.unique(pid[pid >= 0]):
            m = cv2.erode((pid == k).astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
            m &= res.flags == 0
            if m.sum() < 20 or not any(32 <= f[m].mean() <= 224 for f in frames):
                continue
            rgb = np.median(res.radiance[m], axis=0)
            worst = max(worst, float(np.max(np.abs(rgb / rgb[1] - 1))))
        return worst

    def speckle(img):
        img = np.maximum(np.asarray(img, np.float32), 1e-12)
        lum = img.mean(2)
        dark = lum <= np.percentile(lum, 25)
        out = np.zeros(dark.shape, bool)
        for c in (0, 2):
            chroma = np.log(img[..., c] / img[..., 1])
            out |= np.abs(chroma - cv2.medianBlur(chroma, 5)) > np.log(1.5)
        return int((out & dark).sum())

    brackets = [[1 / 8000, 1 / 4000], [1 / 8000, 1 / 2000], [1 / 4000, 1 / 1000, 1 / 250],
                [1 / 2000, 1 / 500, 1 / 125, 1 / 30, 1 / 8]]  # fmt: skip
    for resp in ("srgb", "film", "measured") if not quick else ("srgb",):
        for t in brackets:
            b = shoot_bracket(Wedge(stops=14, max_radiance=2e4), t, width=320, height=240,
                              seed=1, formats=("jpeg",), response=resp)  # fmt: skip
            frames = [dec(f.jpeg) for f in b.frames]
            res = merge(frames, t)
            dev = neutral(res, frames, b.truth.extra["layers"]["patch_id"])
            add("colour: neutral wedge", f"{resp} curve, {len(t)} frames from 1/{round(1 / t[0])}",
                "320x240", None, None, None,
                f"worst channel/green - 1: {100 * dev:.1f}%; {res.info['response']}")  # fmt: skip
    probe = ProbeStudio(SkyEnvironment(seed=0))
    scenes = [("probe", probe, [1 / 8000, 1 / 2000, 1 / 500]),
              ("probe", probe, [1 / 4000, 1 / 1000, 1 / 250, 1 / 60]),
              ("sky", SkyEnvironment(seed=0), [*TIMES5[:4], 1 / 15])]  # fmt: skip
    for name, scene, t in scenes:
        b = shoot_bracket(scene, t, width=480, height=320, seed=1, formats=("jpeg",))
        frames = [dec(f.jpeg) for f in b.frames]
        ours = speckle(merge(frames, t).radiance)
        theirs = speckle(opencv_debevec(frames, t)[0])
        add("colour: dark speckle", f"{name}, {len(t)} frames", "480x320", None, None, None,
            f"hdrig {ours} px, OpenCV {theirs} px ({ours / max(theirs, 1):.2f}x)")  # fmt: skip
    files = sorted(MEMORIAL.glob("*.png"))
    from pipeline.io import match_exposure_list, read_codes, read_exposure_list

    times = np.array(match_exposure_list(
        read_exposure_list(MEMORIAL / "memorial.hdr_image_list.txt"), files))  # fmt: skip
    imgs = [np.ascontiguousarray(read_codes(f)[0][MARKER_FREE]) for f in files]
    for label, pick in (("all 16", slice(None)), ("every other (8)", slice(None, None, 2)),
                        ("2 s .. 1/32 s (7)", slice(4, 11))):  # fmt: skip
        ours = speckle(merge(imgs[pick], times[pick]).radiance)
        theirs = speckle(opencv_debevec(imgs[pick], times[pick])[0])
        add("colour: dark speckle", f"Memorial {label}", "501x716", None, None, None,
            f"hdrig {ours} px, OpenCV {theirs} px ({ours / max(theirs, 1):.2f}x)")  # fmt: skip


# ----------------------------------------------------------------------------- table


def print_table() -> None:
    def f(v, fmt):
        return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else fmt % v

    head = (f"{'case':<26} {'method':<42} {'size':<22} {'median s':>9} {'peak MB':>8} "
            f"{'error':>7} {'PSNR-L':>7} {'PSNR-mu':>7}  note")  # fmt: skip
    print(head)
    print("-" * len(head))
    for r in ROWS:
        print(f"{r['case']:<26} {r['method']:<42} {r['size']:<22} "
              f"{f(r['seconds'], '%.4f'):>9} {f(r['peak'], '%.0f'):>8} "
              f"{f(r['stops'], '%.3f'):>7} {f(r['pl'], '%.1f'):>7} {f(r['pm'], '%.1f'):>7}  "
              f"{r['note']}")  # fmt: skip
    print("error: accuracy/speed rows mean |log2| stops vs truth; memorial rows 8-bit levels.")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes, smoke test")
    tables = ["accuracy", "speed", "memorial", "endtoend", "ghosts", "colour"]
    ap.add_argument("--only", default=None, choices=tables)
    args = ap.parse_args(argv)
    if args.quick:
        acc, sizes, runs, mem = (96, 64), {"0.1MP": (384, 256)}, 1, (4, [0, 5, 10, 15])
    else:
        acc = (384, 256)
        sizes = {"12MP": (4240, 2832), "24MP": (6000, 4000)}
        runs, mem = 3, (1, list(range(16)))
    if args.only in (None, "accuracy"):
        accuracy(*acc, runs=1 if args.quick else 3)
    if args.only in (None, "memorial"):
        memorial(*mem)
    if args.only in (None, "speed"):
        speed(sizes, runs)
    if args.only in (None, "ghosts"):
        ghosts(args.quick)
    if args.only in (None, "colour"):
        colour(args.quick)
    if args.only in (None, "endtoend"):
        end_to_end((0.3,) if args.quick else (1, 6, 24), 1 if args.quick else 3)
    print_table()
    return 0


if __name__ == "__main__":
    sys.exit(main())

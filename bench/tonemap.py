"""Tone-mapping operators: time per 12 MP, peak memory and TMQI, with the peers.

    python bench/tonemap.py            # time at 12 MP (4000 x 3000), TMQI at ~0.5-0.7 MP
    python bench/tonemap.py --quick    # small images; s/12MP is extrapolated linearly

Rows are our operators (``pipeline.tonemap.METHODS``, default parameters) and the peers
that implement the same or a comparable method: OpenCV's Tonemap (gamma, normalised by
the maximum), TonemapReinhard (Reinhard & Devlin 2005), TonemapDrago, TonemapMantiuk,
xphoto.TonemapDurand and MergeMertens (on the same virtual bracket our ``mertens`` fuses),
and colour-hdri's Reinhard2004 (the same paper) and logarithmic operators.

Columns
-------
s/12MP      median wall time of the runs, scaled to 12 MP (measured at 12 MP without --quick)
x fastest   that time over the fastest row's
peak MB     peak resident memory of the timed runs above the process's resident size just
            before them (each method runs in its own process and the kernel's peak mark
            is reset first, so OpenCV's internal buffers count too)
robust      output finite and in [0, 1] for an input with NaN, +Inf, -Inf, a negative and
            a 1e30 hot pixel (peers get that raw input; "NO" = NaN/Inf or out of range)
Q, S, N     TMQI (Yeganeh & Wang 2013, pipeline.tonemap.quality.tmqi): overall quality,
            structural fidelity, statistical naturalness; higher is better. Scored on two
            scenes: "sky" (the simulator's SkyEnvironment lat-long, sun included, range
            ~1e6:1) and "room" (a synthetic interior with a sunlit window, ~1e9:1).
            Peers are scored on the clean input, clipped to [0, 1].

Every method sees the same data. Peers run with their defaults (gamma 2.2 added where
their output is linear); OpenCV's TonemapReinhard defaults to full light adaptation
(``light_adapt=1``), so it also runs with ``light_adapt=0`` (the global form our
``photoreceptor`` defaults to). OpenCV's xphoto Durand operator is "non-free" and missing
from the pip wheels; its row says so when the build lacks it.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

PEERS = [
    "opencv-gamma",
    "opencv-reinhard2005",
    "opencv-reinhard2005-a0",
    "opencv-drago",
    "opencv-mantiuk",
    "opencv-durand",
    "opencv-mertens",
    "colour-reinhard2004",
    "colour-log",
]


# ----------------------------------------------------------------------------- scenes


def window_room(width: int, height: int, seed: int = 0) -> np.ndarray:
    """Interior lit through a window: textured walls and floor, a deep corner, a lamp,
    clouds, window bars and the sun (about 1e9:1 from the corner to the sun)."""
    import cv2

    rng = np.random.default_rng(seed)
    h, w = height, width
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    u, v = xx / w, yy / h

    def noise(cells: float) -> np.ndarray:
        n = rng.normal(0, 1, (max(2, int(h / cells)), max(2, int(w / cells)))).astype(np.float32)
        return cv2.resize(cv2.GaussianBlur(n, (0, 0), 1.0), (w, h), interpolation=cv2.INTER_CUBIC)

    tex = 0.5 * noise(w / 8) + 0.3 * noise(w / 40) + 0.2 * noise(w / 200)
    refl = np.clip(0.25 + 0.12 * tex, 0.02, 0.9)
    albedo = np.stack([refl * 0.9, refl * 0.8, refl * 0.65], axis=2)
    floor = v > 0.72
    albedo[floor] = np.stack([refl * 0.5, refl * 0.35, refl * 0.2], axis=2)[floor]
    wx0, wx1, wy0, wy1 = 0.55, 0.85, 0.15, 0.6
    cx, cy = (wx0 + wx1) / 2, (wy0 + wy1) / 2
    illum = 3.0 / (0.02 + 4 * ((u - cx) ** 2 + (v - cy) ** 2))
    illum *= np.clip(u * 1.5, 0.002, 1.0) ** 3
    rad = albedo * illum[..., None]
    window = (u > wx0) & (u < wx1) & (v > wy0) & (v < wy1)
    clouds = np.clip(0.5 + 0.6 * noise(w / 30), 0, 1)
    sky = np.stack([200 + 800 * clouds, 300 + 800 * clouds, 600 + 700 * clouds], axis=2)
    rad[window] = sky[window]
    aspect = w / h
    rad[((u - 0.75) ** 2 * aspect**2 + (v - 0.3) ** 2) < 0.012**2] = 2e6
    bars = window & ((np.abs(u - cx) < 0.006) | (np.abs(v - cy) < 0.008))
    rad[bars] = albedo[bars] * 0.3
    lamp = ((u - 0.2) ** 2 * aspect**2 + (v - 0.35) ** 2) < 0.02**2
    rad[lamp] = np.array([5e3, 4e3, 2.5e3], np.float32)
    return rad.astype(np.float32)


def sky(width: int, height: int) -> np.ndarray:
    from simulators.scenes import SkyEnvironment

    env = SkyEnvironment(sun_elevation_deg=35, sun_azimuth_deg=120, dynamic_range=1e6, seed=0)
    return env.latlong(width, height)


def nasty_input() -> np.ndarray:
    rng = np.random.default_rng(9)
    img = np.exp(rng.normal(0, 2, (24, 32, 3))).astype(np.float32)
    img[2, 3] = np.nan
    img[5, 7, 1] = np.inf
    img[9, 9, 2] = -np.inf
    img[11, 4] = -2.0
    img[15, 20] = 1e30
    return img


# ----------------------------------------------------------------------------- methods


def _bgr(img: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(img[..., ::-1], dtype=np.float32)


def run_method(name: str, img: np.ndarray) -> np.ndarray:
    """Tone-map ``img`` with our operator or a peer; returns display values (raw)."""
    from pipeline.tonemap import METHODS, srgb_encode, tonemap, virtual_bracket

    if name in METHODS:
        return tonemap(img, name)
    import cv2

    if name == "opencv-gamma":
        return cv2.createTonemap(gamma=2.2).process(_bgr(img))[..., ::-1]
    if name == "opencv-reinhard2005":
        return cv2.createTonemapReinhard(gamma=2.2).process(_bgr(img))[..., ::-1]
    if name == "opencv-reinhard2005-a0":
        op = cv2.createTonemapReinhard(gamma=2.2, light_adapt=0.0)
        return op.process(_bgr(img))[..., ::-1]
    if name == "opencv-drago":
        return cv2.createTonemapDrago(gamma=2.2).process(_bgr(img))[..., ::-1]
    if name == "opencv-mantiuk":
        return cv2.createTonemapMantiuk(gamma=2.2).process(_bgr(img))[..., ::-1]
    if name == "opencv-durand":
        return cv2.xphoto.createTonemapDurand(gamma=2.2).process(_bgr(img))[..., ::-1]
    if name == "opencv-mertens":
        frames = [np.ascontiguousarray(f[..., ::-1]) for f in virtual_bracket(img)]
        return cv2.createMergeMertens().process(frames)[..., ::-1]
    if name == "colour-reinhard2004":
        import colour_hdri

        return srgb_encode(colour_hdri.tonemapping_operator_Reinhard2004(img))
    if name == "colour-log":
        import colour_hdri

        return colour_hdri.tonemapping_operator_logarithmic(img)
    raise SystemExit(f"unknown method {name}")


def _status_mb(field: str) -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    return float("nan")


def _reset_peak() -> bool:
    """Reset the kernel's peak-RSS mark (Linux >= 4.0: write 5 to clear_refs)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        return False
    return True


def worker(args: argparse.Namespace) -> None:
    import warnings

    from pipeline.tonemap import sanitize
    from pipeline.tonemap.quality import tmqi

    warnings.simplefilter("ignore")  # peers warn on NaN input; the robust column reports it
    name = args.worker
    out: dict[str, object] = {"method": name}
    # timing first, so the peak memory is this method's on the timing image alone
    img = sanitize(np.load(args.timing))
    run_method(name, img[:64, :64])  # warm-up (imports, tables) outside the timing
    base = _status_mb("VmRSS")
    reset = _reset_peak()
    times = []
    for _ in range(args.runs):
        t0 = time.perf_counter()
        with np.errstate(all="ignore"):
            run_method(name, img)
        times.append(time.perf_counter() - t0)
    if reset:
        peak = _status_mb("VmHWM")
    else:  # lifetime peak: may include the loading phase
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    out["median_s"] = statistics.median(times)
    out["peak_mb"] = max(0.0, peak - base)
    out["pixels"] = int(img.shape[0] * img.shape[1])
    del img
    try:
        with np.errstate(all="ignore"):
            raw = np.asarray(run_method(name, nasty_input()), dtype=np.float64)
        out["robust"] = bool(np.isfinite(raw).all() and raw.min() >= 0 and raw.max() <= 1)
    except Exception:  # a peer that raises on bad pixels is not robust either
        out["robust"] = False
    scores = {}
    for scene in args.eval:
        hdr = sanitize(np.load(scene))
        with np.errstate(all="ignore"):
            disp = np.clip(np.nan_to_num(np.asarray(run_method(name, hdr))), 0, 1)
        s = tmqi(hdr, disp)
        scores[Path(scene).stem] = [s.q, s.s, s.n]
    out["tmqi"] = scores
    print(json.dumps(out))


# ----------------------------------------------------------------------------- driver


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small images, few runs")
    parser.add_argument("--runs", type=int, default=None, help="timed runs per method")
    parser.add_argument("--only", nargs="*", default=None, help="methods to run")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--timing", help=argparse.SUPPRESS)
    parser.add_argument("--eval", nargs="*", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args)
        return

    from pipeline.tonemap import METHODS

    if args.quick:
        timing_size, sky_size, room_size, runs = (480, 320), (512, 256), (384, 256), 3
    else:
        timing_size, sky_size, room_size, runs = (4000, 3000), (1024, 512), (1024, 683), 3
    runs = args.runs or runs
    methods = args.only or [*METHODS, *PEERS]
    with tempfile.TemporaryDirectory() as tmp:
        timing_path = Path(tmp) / "timing.npy"
        np.save(timing_path, window_room(*timing_size, seed=1))
        evals = []
        try:
            np.save(Path(tmp) / "sky.npy", sky(*sky_size))
            evals.append(str(Path(tmp) / "sky.npy"))
        except ImportError:
            print("(simulators.scenes.SkyEnvironment not available: sky scene skipped)")
        np.save(Path(tmp) / "room.npy", window_room(*room_size))
        evals.append(str(Path(tmp) / "room.npy"))
        rows = []
        for name in methods:
            cmd = [
                sys.executable,
                __file__,
                "--worker",
                name,
                "--timing",
                str(timing_path),
                "--runs",
                str(runs),
                "--eval",
                *evals,
            ]
            proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
            if proc.returncode != 0:
                last = (proc.stderr.strip().splitlines() or ["no output"])[-1]
                if "patented" in last or "NONFREE" in last:
                    last = "not in this OpenCV build (needs OPENCV_ENABLE_NONFREE)"
                rows.append({"method": name, "error": last[:100]})
                continue
            rows.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    print_table(rows, timing_size, sky_size, room_size, runs, quick=args.quick)


def print_table(rows, timing_size, sky_size, room_size, runs, *, quick: bool) -> None:
    ok = [r for r in rows if "error" not in r]
    per12 = {r["method"]: r["median_s"] * 12e6 / r["pixels"] for r in ok}
    fastest = min(per12.values()) if per12 else 1.0
    scenes = sorted({s for r in ok for s in r["tmqi"]}, key=lambda s: s != "sky")
    w, h = timing_size
    print(
        f"tone mapping: time on a {w}x{h} room ({w * h / 1e6:.1f} MP, median of {runs}"
        f"{', extrapolated to 12 MP' if quick else ''}); TMQI on "
        + ", ".join(
            f"{s} {sz[0]}x{sz[1]}"
            for s, sz in (("sky", sky_size), ("room", room_size))
            if s in scenes
        )
    )
    head = f"{'method':<22}{'size':>11}{'s/12MP':>9}{'x fastest':>10}{'peak MB':>9}{'robust':>8}"
    for s in scenes:
        head += f"{'Q ' + s:>10}{'S':>7}{'N':>7}"
    print(head)
    print("-" * len(head))
    for r in rows:
        if "error" in r:
            print(f"{r['method']:<22} failed: {r['error']}")
            continue
        t = per12[r["method"]]
        line = (
            f"{r['method']:<22}{f'{w}x{h}':>11}{t:>9.2f}{t / fastest:>10.1f}"
            f"{r['peak_mb']:>9.0f}{'yes' if r['robust'] else 'NO':>8}"
        )
        for s in scenes:
            q, s_, n = r["tmqi"][s]
            line += f"{q:>10.3f}{s_:>7.3f}{n:>7.3f}"
        print(line)


if __name__ == "__main__":
    main()

"""The real-time viewer: frame time in headless Chromium against the floor, and its error.

    python bench/viewer.py             # 1280 x 720, the simulator's sky (sun at 1e6:1)
    python bench/viewer.py --quick     # 320 x 180, fewer frames (the test suite runs this)
    python bench/viewer.py --source SESSION_OR_PROBE.exr

Chromium runs headless with WebGL2 in software (SwiftShader: ``--use-angle=swiftshader
--enable-unsafe-swiftshader``), the same browser the tests use. Each row times ``N``
frames drawn back to back by the page's benchmark mode (``hdrig.bench``), each frame
waited for with a one-pixel read-back; rows are measured in turn, ``--reps`` rounds, and
the fastest round counts (the machine is shared: the minimum is the least disturbed).

Rows
----
floor       one full-screen textured quad (a 2-D RGBA8 texture, bilinear): the floor
cube        one cube-map read per pixel straight to the canvas, nothing else: the least
            any environment viewer draws
viewer env only, no bloom
            the least frame the HDR pipeline allows: the environment into a float target,
            then the tone-mapping pass to the canvas (spheres out of view, bloom off): the
            bound under the viewer's frame
viewer ...  the page's frame as shown: scene into a float target (environment, mirror and
            diffuse spheres), the blur pyramid (bloom > 0 or retinex), the tone-mapping pass
            to the canvas; ``16F`` rows use RGBA16F textures and targets (the fallback where
            float32 textures cannot be filtered), the others RGBA32F

Columns: ms (fastest round), median ms (of the rounds), x floor (ms over the floor's ms),
PSNR of the read-back frame against the CPU reference (``rig.viewer.reference``, made
with pipeline.panorama and pipeline.tonemap) on the background, the mirror and the diffuse
sphere, and cpu s (the CPU reference's time for the same frame: the naive renderer).
A second table splits the default look's frame into its passes (each waited for).
The goal is a viewer frame within 3x of the floor; the last lines say whether it is met,
and the bound that decides it.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

GOAL = 3.0


def _sky(width: int) -> tuple:
    """The simulator's daylight sky (not the pipeline's): sun at 1e6 times the darkest ground."""
    from simulators.scenes import SkyEnvironment

    env = SkyEnvironment(sun_elevation_deg=25, sun_azimuth_deg=-20, dynamic_range=1e6, seed=0)
    return env.latlong(width, width // 2), "simulator sky, 1e6:1"


def _environment(args: argparse.Namespace):
    from rig.viewer import load, prepare

    if args.source:
        return load(args.source), str(args.source)
    image, name = _sky(1024)
    return prepare(image, source=name), name


def _rows(default) -> list[tuple[str, str, dict, str]]:
    """(label, bench mode, look changes, page fragment)."""
    rows = [("floor", "floor", {}, ""), ("cube", "cube", {}, "")]
    away = {"mirror": (0.0, 1e3, 0.0, 0.5), "matte": (0.0, -1e3, 0.0, 0.5)}
    rows.append(("viewer env only, no bloom", "viewer", {"op": "linear", "bloom": 0.0, **away}, ""))
    rows.append(("viewer linear, no bloom", "viewer", {"op": "linear", "bloom": 0.0}, ""))
    for op in ("linear", "scurve", "retinex", "reinhard"):
        rows.append((f"viewer {op}", "viewer", {"op": op}, ""))
    rows.append((f"viewer {default.op} 16F", "viewer", {}, "#buffers=16"))
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="320x180, 4 frames, 2 rounds")
    ap.add_argument("--size", default=None, help="WxH (default 1280x720)")
    ap.add_argument("--frames", type=int, default=None, help="frames per measurement")
    ap.add_argument("--reps", type=int, default=None, help="rounds (the fastest counts)")
    ap.add_argument("--source", type=Path, default=None, help="a session or probe image")
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    ap.add_argument("--chromedriver", default="/usr/bin/chromedriver")
    args = ap.parse_args()
    size = args.size or ("320x180" if args.quick else "1280x720")
    w, h = (int(v) for v in size.lower().split("x"))
    frames = args.frames or (4 if args.quick else 12)
    reps = args.reps or (2 if args.quick else 3)
    for tool in (args.chromium, args.chromedriver):
        if not Path(tool).exists():
            print(f"{tool} is missing: apt-get install chromium chromium-driver")
            return 2

    from rig.viewer import default_state, write_viewer
    from rig.viewer import reference as ref
    from tests.viewer.browser import launch, open_viewer, read_frame

    env, name = _environment(args)
    look = default_state(env)
    tmp = Path(tempfile.mkdtemp(prefix="hdrig-bench-viewer-"))
    page = write_viewer(env, tmp / "viewer.html", look)
    rows = _rows(look)
    times: dict[str, list[float]] = {r[0]: [] for r in rows}
    psnr: dict[str, dict[str, float]] = {}
    cpu_s: dict[str, float] = {}
    driver = launch(tmp / "profile", chromium=args.chromium, chromedriver=args.chromedriver,
                    window=(max(w, 800) + 40, max(h, 600) + 160))  # fmt: skip
    renderer = ""
    passes: dict[str, float] = {}
    try:
        for rnd in range(reps):
            for label, mode, changes, fragment in rows:
                want = page.resolve().as_uri() + fragment
                if driver.current_url != want:
                    driver.get("about:blank")
                    open_viewer(driver, page, fragment)
                    errors = driver.execute_script("return hdrig.errors")
                    if errors:
                        print(f"the page failed: {errors}")
                        return 1
                    renderer = driver.execute_script("return hdrig.info.renderer")
                driver.execute_script("hdrig.setSize(arguments[0], arguments[1])", w, h)
                state = look.replace(**changes)
                driver.execute_script("hdrig.set(arguments[0])", state.as_json())
                r = driver.execute_script(
                    "return hdrig.bench(arguments[0], arguments[1])", frames, mode
                )
                times[label].append(float(r["mean_ms"]))
                if rnd == 0 and mode == "viewer":
                    gpu = read_frame(driver)
                    t0 = time.perf_counter()
                    cpu = ref.render(env, state, w, h)
                    cpu_s[label] = time.perf_counter() - t0
                    psnr[label] = {}
                    for region, code in (("bg", ref.BACKGROUND), ("mirror", ref.MIRROR),
                                         ("diffuse", ref.MATTE)):  # fmt: skip
                        mask = ref.interior(cpu.regions, code)
                        if mask.sum() > 0:
                            psnr[label][region] = ref.psnr(gpu, cpu.display, mask)
        open_viewer(driver, page)
        driver.execute_script("hdrig.setSize(arguments[0], arguments[1])", w, h)
        driver.execute_script("hdrig.set(arguments[0])", look.as_json())
        for _ in range(reps):
            for k, v in driver.execute_script("return hdrig.profile(2)").items():
                passes[k] = min(passes.get(k, float("inf")), float(v))
    finally:
        driver.quit()

    load = os.getloadavg()
    print(f"hdrig viewer: {name}, cube faces {env.face_size}^2, {w}x{h}, {frames} frames x "
          f"{reps} rounds; {renderer}")  # fmt: skip
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} CPUs "
          "(timings from a shared machine: compare ratios)")  # fmt: skip
    floor = min(times["floor"])
    head = (f"{'row':<28} {'ms':>8} {'median':>8} {'x floor':>8} {'PSNR bg':>8} "
            f"{'mirror':>8} {'diffuse':>8} {'cpu s':>7}")  # fmt: skip
    print()
    print(head)
    print("-" * len(head))
    for label, *_ in rows:
        t = times[label]
        p = psnr.get(label)
        if p is None:
            q = f"{'':>8} {'':>8} {'':>8} {'':>7}"
        else:
            q = " ".join(
                f"{p[r]:>8.1f}" if r in p else f"{'-':>8}" for r in ("bg", "mirror", "diffuse")
            )
            q += f" {cpu_s[label]:>7.2f}"
        print(f"{label:<28} {min(t):>8.2f} {statistics.median(t):>8.2f} {min(t) / floor:>8.2f} {q}")
    print()
    print(f"{'pass (default look)':<28} {'ms':>8} {'x floor':>8}")
    print("-" * 46)
    for k in ("scene", "pyramid", "final"):
        if k in passes:
            print(f"{k:<28} {passes[k]:>8.2f} {passes[k] / floor:>8.2f}")
    default_label = f"viewer {look.op}"
    ratio = min(times[default_label]) / floor
    least = min(times["viewer env only, no bloom"]) / floor
    cube = min(times["cube"]) / floor
    worst = min(min(v.values()) for v in psnr.values())
    verdict = "MET" if ratio <= GOAL else "MISSED"
    print()
    print(f"goal: the default look ({look.op}, bloom {look.bloom}) within {GOAL:g}x of the "
          f"floor: {verdict} ({ratio:.2f}x)")  # fmt: skip
    print(f"bound: the least HDR frame (environment into a float target, then the "
          f"tone-mapping pass) costs {least:.2f}x the floor here, one cube-map read per pixel "
          f"alone {cube:.2f}x; spheres, the pyramid and the operators add the rest (tables "
          f"above); lowest PSNR of any row {worst:.1f} dB")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())

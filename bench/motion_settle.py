"""Latency from the true stop to "settled" reported, and its cost in status polls.

One simulated GRBL gantry on a real pty, one list of random XY moves, every method in
the same run. Truth is the simulator's record of when each motion actually came to
rest (``GrblSim.stops``). Latency = time "settled" was reported minus the true stop
(simulated seconds, profile settle time 0 so only detection is measured); negative =
an early report, i.e. a shot taken while the rig still moves.

Methods:

* ``ok of move line``: what a naive streamer does, report on the motion line's ``ok``
  (GRBL sends it once the block is *planned*);
* ``ok of G4 dwell``: report on the ``G4 P0.01`` ``ok`` alone;
* ``hdrig poll=P``: this driver (dwell acknowledged **and** Idle at the target),
  polling every P seconds from the start of the move;
* ``hdrig poll=0.2 predicted``: first poll just after the move's predicted end (the
  driver's default).

Run: ``python bench/motion_settle.py [--quick] [--moves N] [--scale S]``. The clock is
scaled (default 20x faster than real time); OS scheduling jitter is multiplied by the
same factor, so absolute latencies are upper bounds: compare the ratios.
"""

from __future__ import annotations

import argparse
import random
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rig.motion_url import make_simulator, open_motion
from rig.profile import parse_profile
from simulators.clock import Clock
from simulators.grbl import PtyPort


def profile():
    axis = {
        "unit": "mm", "steps_per_unit": 80.0, "min": 0.0, "max": 200.0,
        "max_rate": 6000.0, "acceleration": 500.0, "tolerance": 0.02,
    }  # fmt: skip
    return parse_profile(
        {
            "name": "bench-gantry",
            "settle_time": 0.0,
            "axes": {"x": {"controller_axis": "X", **axis}, "y": {"controller_axis": "Y", **axis}},
        },
        "bench-gantry.toml",
    )


def run_method(method: str, targets, scale: float) -> dict:
    clock = Clock(scale)
    prof = profile()
    sim = make_simulator(prof, clock=clock, boot_delay=0.2)
    tmp = tempfile.mkdtemp(prefix="grbl-bench-")
    pty = PtyPort(sim, link_path=f"{tmp}/tty")
    poll = {"hdrig poll=0.5": 0.5, "hdrig poll=0.1": 0.1}.get(method, 0.2)
    first = "predicted" if method.endswith("predicted") else "now"  # the default is predicted
    m = open_motion(
        pty.path, prof, clock=clock, banner_timeout=1.0, poll_interval=poll, first_poll=first
    )
    m.set_origin()  # the simulated gantry starts at x=0, y=0: say so (no homing switches)
    c = m.controller
    lat, polls, errs = [], [], []
    t0 = time.perf_counter()
    try:
        for tgt in targets:
            before = len(sim.stops)
            letters = {"X": tgt["x"], "Y": tgt["y"]}
            words = f"X{tgt['x']:g} Y{tgt['y']:g}"
            if method == "ok of move line":
                c._command(f"G21 G90 G0 {words}")
                reported = clock.now()
                n_polls = 0
                m.move_to(tgt)  # wait for the real end before the next move (not timed)
            elif method == "ok of G4 dwell":
                c._command(f"G21 G90 G0 {words}")
                c._command("G4 P0.01", timeout=30.0)
                reported = clock.now()
                n_polls = 0
                m.move_to(tgt)
            else:
                r = c.move(letters, tolerance={"X": 0.02, "Y": 0.02})
                reported, n_polls = r.settled_at, r.polls
            stops = [s for s in sim.stops[before:] if s.kind == "run"]
            if not stops:
                continue
            lat.append(reported - stops[0].time)
            polls.append(n_polls)
            pos = sim.position
            errs.append(max(abs(pos[0] - tgt["x"]), abs(pos[1] - tgt["y"])))
    finally:
        m.close()
        pty.close()
        sim.close()
    lat.sort()
    p99 = lat[min(len(lat) - 1, round(0.99 * (len(lat) - 1)))]
    return {
        "method": method,
        "moves": len(lat),
        "median": statistics.median(lat),
        "p99": p99,
        "polls": statistics.mean(polls),
        "early": sum(1 for x in lat if x < 0),
        "err": max(errs),
        "wall": time.perf_counter() - t0,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="8 moves per method (CI smoke)")
    ap.add_argument("--moves", type=int, default=40)
    ap.add_argument("--scale", type=float, default=0.05, help="wall s per simulated s")
    args = ap.parse_args()
    n = 8 if args.quick else args.moves
    rng = random.Random(2024)
    targets = [
        {"x": round(rng.uniform(0, 200), 2), "y": round(rng.uniform(0, 200), 2)} for _ in range(n)
    ]
    methods = [
        "ok of move line",
        "ok of G4 dwell",
        "hdrig poll=0.5",
        "hdrig poll=0.2",
        "hdrig poll=0.1",
        "hdrig poll=0.2 predicted",
    ]
    rows = [run_method(mth, targets, args.scale) for mth in methods]
    ref = next(r for r in rows if r["method"] == "hdrig poll=0.2")
    print(
        f"GRBL settle detection: {n} random XY moves (0-200 mm, 6000 mm/min, 500 mm/s^2), "
        f"simulated clock x{1 / args.scale:g}, real pty"
    )
    head = (
        f"{'method':<26} {'moves':>5} {'median s':>9} {'p99 s':>8} {'vs 5Hz':>7} "
        f"{'polls/move':>10} {'early':>5} {'max err mm':>10}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        ratio = r["median"] / ref["median"] if ref["median"] > 0 else float("nan")
        print(
            f"{r['method']:<26} {r['moves']:>5} {r['median']:>9.3f} {r['p99']:>8.3f} "
            f"{ratio:>7.2f} {r['polls']:>10.1f} {r['early']:>5} {r['err']:>10.4f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

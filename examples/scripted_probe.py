"""The Python API end to end: connect devices from URLs, run a plan, read the session.

Shoots the three-view light probe of ``examples/plans/three_view_probe.py`` (each view
metered on its own) and prints what the session holds: every bracket with its exact
exposure times, the rig pose of each view and the files with their SHA-256. Run it
again on the same directory and it resumes: only what is missing is shot.

Against the simulators (the default)::

    python examples/scripted_probe.py /tmp/probe3
    python examples/scripted_probe.py /tmp/probe3 --sim-size 240x160 --time-scale 0.05

Against real hardware::

    python examples/scripted_probe.py /data/probe3 --camera usb: \\
        --motion /dev/ttyACM0 --profile examples/profiles/turntable.toml
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # run from a checkout without installing

from rig.devices import connect  # noqa: E402
from rig.errors import RigError  # noqa: E402
from rig.exposure import format_time  # noqa: E402
from rig.journal import sha256_file  # noqa: E402
from rig.session import Session, resume, start  # noqa: E402

PLAN = HERE / "plans" / "three_view_probe.py"


def main(argv: list[str] | None = None) -> int:
    """Shoot (or resume) the probe, then print the session."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, help="session directory")
    ap.add_argument("--camera", default="sim:", help="camera URL (usb:, ptpip://HOST, sim:)")
    ap.add_argument(
        "--motion", default="sim://grbl", help="motion URL (path, socket://, sim://grbl)"
    )
    ap.add_argument("--profile", type=Path, default=HERE / "profiles" / "turntable.toml")
    ap.add_argument("--azimuths", default="0,120,240", help="views in degrees")
    ap.add_argument("--snr", type=float, default=10.0, help="target shadow SNR")
    ap.add_argument("--time-scale", type=float, default=None, help="simulated clock scale")
    ap.add_argument("--sim-size", default="480x320", help="simulated frame size WxH")
    args = ap.parse_args(argv)
    width, height = (int(v) for v in args.sim_size.lower().split("x"))
    spec = {
        "name": "python",
        "ref": f"{PLAN}:plan",
        "kwargs": {
            "azimuths": [float(a) for a in args.azimuths.split(",")],
            "target_snr": args.snr,
        },
    }

    def show(event: dict) -> None:
        if event["event"] == "metered":
            print(f"{event['position']}: {', '.join(event['times'])} s")
        elif event["event"] == "saved":
            print(f"  saved {', '.join(event['files'])} ({event['exposure']})")

    try:
        # 1. connect devices from URLs (simulated ones share one world)
        with connect(
            args.camera,
            args.motion,
            args.profile,
            time_scale=args.time_scale,
            scene_hint="probe",
            sim_size=(width, height),
        ) as (camera, rig):
            devices = {"camera_url": args.camera, "motion_url": args.motion}
            # 2. run the plan (a new session, or finish an existing one)
            if (args.out / "session.json").exists():
                result = resume(args.out, camera, rig, on_event=show)
            else:
                result = start(args.out, spec, camera, rig, devices=devices, on_event=show)
    except RigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        print(f"the session is consistent; run this again to resume {args.out}", file=sys.stderr)
        return 2
    print(f"{result.shot} shot, {result.skipped} already there, complete={result.complete}")

    # 3. read the session: brackets, exposures, poses, files
    session = Session(args.out)
    for position, frames in session.brackets().items():
        pose = ", ".join(f"{k}={v:g}" for k, v in frames[0].target.items())
        times = ", ".join(format_time(f.exposure.exposure_time) for f in frames)
        print(f"{position} ({pose}): {len(frames)} frame(s) at {times} s")
        for frame in frames:
            for path, digest in zip(frame.files, frame.sha256, strict=True):
                ok = "ok" if sha256_file(path) == digest else "HASH MISMATCH"
                print(f"    {path.relative_to(session.root)}  {digest[:12]}  {ok}")
    return 0 if session.complete else 1


if __name__ == "__main__":
    raise SystemExit(main())

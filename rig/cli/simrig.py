"""``rig sim rig``: a simulated camera and motion controller that move together.

    rig sim rig                                   # a probe: chrome ball, turntable
    rig sim rig --scene lightfield --time-scale 0.1 --truth grid-truth
    rig sim rig --scene sky.hdr --vendor canon-eos --ptpip 127.0.0.1:0

One process, one world: the PTP/IP camera renders the scene from where the GRBL
controller (on a pseudo-terminal, or ``--socket``) has put it, so the README's field
commands, pointed at the printed URLs, shoot two different probe views or a grid of
different light-field views (``rig sim camera`` and ``rig sim motion`` started apart
never see each other). See :mod:`simulators.rig`.

stdout gets four lines, ``camera URL``, ``motion URL``, ``profile FILE`` and ``truth
DIR`` (``-`` without ``--truth``), or one JSON object with ``--json``; the rest goes to
stderr.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import typer

from rig.errors import ConfigError

#: the profile ``rig sim rig`` serves when none is given, per scene
DEFAULT_PROFILES = {"lightfield": "gantry_xy.toml"}
DEFAULT_PROFILE = "turntable.toml"


def builtin_profile(name: str) -> Path:
    """A rig profile shipped with hdrig (copies of ``examples/profiles``)."""
    return Path(__file__).resolve().parents[1] / "profiles" / name


def rig_command(
    scene: str = typer.Option(
        "probe",
        "--scene",
        help="probe (chrome ball in a sky), lightfield (planes at 0.6, 1 and 2 m), sky, "
        "wedge, or a lat-long .hdr/.exr the ball reflects.",
    ),
    profile: Path | None = typer.Option(
        None,
        "--profile",
        help="Rig profile (TOML) of the simulated controller [default: the built-in "
        "turntable, or the XY gantry for --scene lightfield; its path is printed].",
        envvar="RIG_PROFILE",
    ),
    vendor: str = typer.Option(
        "generic", "--vendor", help="Camera personality: generic, canon-eos, nikon or sony."
    ),
    ptpip: str = typer.Option(
        "127.0.0.1:15740", "--ptpip", help="HOST:PORT to serve PTP/IP on (port 0: any free)."
    ),
    socket_addr: str | None = typer.Option(
        None,
        "--socket",
        help="Serve the controller on HOST:PORT (socket://HOST:PORT) instead of a pty.",
    ),
    link: str | None = typer.Option(None, "--link", help="Keep a symlink to the pty here."),
    time_scale: float = typer.Option(
        1.0,
        "--time-scale",
        help="Wall seconds per simulated second (1 = real timings, 0.1 = ten times "
        "faster, 0 = instant).",
    ),
    width: int = typer.Option(1200, "--width", help="Frame width in pixels."),
    height: int = typer.Option(800, "--height", help="Frame height in pixels."),
    seed: int = typer.Option(0, "--seed", help="Seed of the scene and sensor noise."),
    truth: Path | None = typer.Option(
        None,
        "--truth",
        help="Write the simulator's ground truth here (for rig report --truth DIR: "
        "errors against it).",
    ),
    as_json: bool = typer.Option(
        False, "--json", help="Print the URLs as one JSON object on stdout."
    ),
) -> None:
    """Serve a PTP/IP camera and a GRBL controller that share one world, until Ctrl-C.

    It prints the camera URL, the controller's pty, the profile and the truth folder;
    the field commands take them (rig capture probe SHOOT1 --camera URL --motion PTY
    --profile PROFILE), and rig report SESSION --process --truth DIR adds the errors
    against the simulator's truth.

    Example: rig sim rig --scene probe --truth sim-truth
    """
    from rig.cli.simmotion import parse_socket

    if time_scale < 0:
        raise ConfigError(f"--time-scale must be >= 0, got {time_scale:g}")
    if width < 16 or height < 16:
        raise ConfigError(f"--width/--height must be at least 16, got {width}x{height}")
    if link and socket_addr:
        raise ConfigError("--link names a pty symlink; it cannot go with --socket")
    address = parse_socket(socket_addr) if socket_addr else None
    from simulators.ptp.ptpip import parse_hostport

    try:
        host, port = parse_hostport(ptpip)
    except ValueError as exc:
        raise ConfigError(f"--ptpip {exc}") from exc
    from simulators.ptp.personalities import personality_name

    try:
        personality = personality_name(vendor)
    except ValueError as exc:
        raise ConfigError(f"--vendor: {exc}") from None
    if scene == "pattern":
        raise ConfigError(
            "--scene pattern has nothing for a rig to move around; use probe, lightfield, "
            "sky, wedge or a lat-long .hdr/.exr (rig sim camera serves the pattern)"
        )
    from rig.profile import load_profile

    profile_path = profile or builtin_profile(DEFAULT_PROFILES.get(scene, DEFAULT_PROFILE))
    prof = load_profile(profile_path)
    sim_rig = _build(
        scene, prof, personality, (host, port), address, link, time_scale, width, height, seed,
        truth,
    )  # fmt: skip
    try:
        sim_rig.start()
    except OSError as exc:
        sim_rig.grbl.close()
        raise ConfigError(
            f"cannot serve the simulated rig: {exc.strerror or exc}; --ptpip 127.0.0.1:0 "
            "(and --socket 127.0.0.1:0) pick free ports"
        ) from exc
    where = {
        "camera": sim_rig.camera_url,
        "motion": sim_rig.motion_url,
        "profile": str(Path(profile_path).resolve()),
        "truth": str(truth.resolve()) if truth else None,
        "scene": scene,
        "vendor": personality,
    }
    from rig.cli.simcamera import stop_on_signals

    stop_on_signals()
    try:  # Ctrl-C is a clean stop from the moment the addresses are out
        if as_json:
            typer.echo(json.dumps(where))
        else:
            for key in ("camera", "motion", "profile", "truth"):
                typer.echo(f"{key} {where[key] or '-'}")
        cam = sim_rig.camera
        first = (
            "rig motion set-origin (the table stands at azimuth 0)"
            if not prof.homing_enabled
            else "nothing (a capture homes the rig before its first move)"
        )
        typer.echo(
            f"simulated rig: camera {cam.vendor} {cam.model} ({personality}, RAW+JPEG) and "
            f"GRBL 1.1 share one world (scene {scene}, time scale {time_scale:g}).\n"
            "In another shell:\n"
            f"  export RIG_CAMERA={where['camera']} RIG_MOTION={where['motion']} "
            f"RIG_PROFILE={where['profile']}\n"
            f"then the field commands (rig --help); before the first move: {first}."
            + (
                f"\n`rig report SESSION --process --truth {where['truth']}` adds the errors "
                "against the simulator's truth."
                if truth
                else ""
            )
            + "\nCtrl-C stops.",
            err=True,
        )
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        typer.echo("stopping the simulated rig", err=True)
    finally:
        sim_rig.stop()


def _build(
    scene: str,
    profile: object,
    personality: str,
    ptpip: tuple[str, int],
    socket: tuple[str, int] | None,
    link: str | None,
    time_scale: float,
    width: int,
    height: int,
    seed: int,
    truth: Path | None,
) -> object:
    """The simulated rig: one world, its camera (RAW+JPEG) and its controller."""
    from rig.cli.simcamera import _frame_source
    from rig.motion_url import make_simulator
    from simulators.clock import Clock
    from simulators.ptp.personalities import make_camera
    from simulators.rig import SimulatedRig, TruthRecorder, set_raw_plus_jpeg
    from simulators.world import World

    source = _frame_source(scene, width, height, seed)
    clock = Clock(time_scale)
    world = World(scene=source.scene, clock=clock, seed=seed)
    frames = source
    if truth is not None:
        if truth.exists() and not truth.is_dir():
            raise ConfigError(f"--truth {truth}: a file is there; give a directory")
        if truth.is_dir() and any(truth.iterdir()) and not (truth / "rig.json").exists():
            raise ConfigError(
                f"--truth {truth}: the directory holds other files; give a new or empty one"
            )
        frames = TruthRecorder(source, truth, {"scene": scene, "seed": seed, "vendor": personality})
    cam = make_camera(personality, world, frame_source=frames, clock=clock)
    set_raw_plus_jpeg(cam, personality)
    if truth is not None:
        frames.start(world)  # type: ignore[attr-defined]
    grbl = make_simulator(profile, world=world, clock=clock)  # type: ignore[arg-type]
    return SimulatedRig(world, cam, grbl, ptpip=ptpip, socket=socket, link=link)


def register(app: typer.Typer, sim: typer.Typer) -> None:
    """Add ``rig sim rig``."""
    sim.command("rig")(rig_command)


__all__ = ["builtin_profile", "register", "rig_command"]

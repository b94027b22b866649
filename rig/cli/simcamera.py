"""``rig sim camera``: serve the simulated PTP camera over PTP/IP until Ctrl-C.

    rig sim camera                                  # ptpip://127.0.0.1:15740, test pattern
    rig sim camera --ptpip 127.0.0.1:0 --scene probe --time-scale 0.1
    rig sim camera --vendor canon-eos               # a Canon EOS body (nikon, sony too)

It prints the camera URL (``ptpip://HOST:PORT``) that ``rig camera ... --camera`` takes,
and the matching gphoto2 port (``ptpip:HOST:PORT:PORT``: libgphoto2 reads the event port
from the fourth field and would otherwise use 15740). Port 0 picks a free port.

Vendors (``--vendor``): ``generic`` is a standard ISO 15740 body; ``canon-eos``,
``nikon`` and ``sony`` follow those makers' protocols as libgphoto2 records them (see
:mod:`simulators.ptp.personalities`), so gphoto2 and ``rig camera`` drive them through
their vendor paths.

Scenes: ``pattern`` is the built-in test pattern scaled by exposure
(:mod:`simulators.ptp.pattern`); every other name (``probe``, ``lightfield``, ``wedge``,
``sky``, a lat-long ``.hdr``/``.exr`` path...) goes to the physically based source
``simulators.camera_source.make_frame_source``.
"""

from __future__ import annotations

import signal
import time
from typing import Any

import typer

from rig.errors import ConfigError, RigError


def stop_on_signals() -> None:
    """Make Ctrl-C (SIGINT) and ``kill`` (SIGTERM) stop a simulator cleanly.

    A shell script that starts ``rig sim camera &`` hands it SIGINT ignored (POSIX: a
    non-interactive shell's background jobs ignore SIGINT), and Python keeps an
    ignored SIGINT ignored; ``kill -INT`` would then never stop it. Both signals
    raise KeyboardInterrupt here, which the serve loop turns into a clean stop.
    """

    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, interrupt)


def _frame_source(scene: str, width: int, height: int, seed: int) -> Any:
    if scene == "pattern":
        from simulators.ptp import TestPatternSource

        return TestPatternSource(width, height)
    try:
        from simulators.camera_source import make_frame_source
    except Exception as exc:  # ImportError, or a broken install failing at import
        raise ConfigError(
            f"scene {scene!r} needs the physically based camera source "
            f"(simulators.camera_source), which cannot be imported here: "
            f"{type(exc).__name__}: {exc}; use --scene pattern"
        ) from exc
    try:
        return make_frame_source(scene, width=width, height=height, seed=seed)
    except RigError:
        raise
    except (KeyError, ValueError, OSError) as exc:
        raise ConfigError(f"scene {scene!r}: {exc}") from exc


def camera_command(
    ptpip: str = typer.Option(
        "127.0.0.1:15740", "--ptpip", help="HOST:PORT to serve PTP/IP on (port 0: any free)."
    ),
    scene: str = typer.Option(
        "pattern", "--scene", help="pattern, probe, lightfield, wedge, sky or a .hdr/.exr file."
    ),
    time_scale: float = typer.Option(
        1.0,
        "--time-scale",
        help="Wall seconds per simulated second (1 = real timings, 0.1 = ten times "
        "faster, 0 = instant).",
    ),
    width: int = typer.Option(1200, "--width", help="Frame width in pixels."),
    height: int = typer.Option(800, "--height", help="Frame height in pixels."),
    seed: int = typer.Option(0, "--seed", help="Seed of the scene and sensor noise."),
    vendor: str = typer.Option(
        "generic", "--vendor", help="Camera personality: generic, canon-eos, nikon or sony."
    ),
    link_speed: float | None = typer.Option(
        None,
        "--link-speed",
        help="Link bandwidth to model, MB/s (default 35, USB 2.0; Wi-Fi bodies move 1-5); "
        "a slow link makes a pulled cable land mid-transfer.",
    ),
) -> None:
    """Serve the simulated camera over PTP/IP until Ctrl-C.

    Its world does not move: for a rig whose camera moves, use rig sim rig.

    Example: rig sim camera --ptpip 127.0.0.1:0 --scene probe --vendor canon-eos
    """
    from simulators.clock import Clock
    from simulators.ptp import PtpIpServer
    from simulators.ptp.personalities import make_camera, personality_name
    from simulators.ptp.ptpip import parse_hostport
    from simulators.world import World

    if time_scale < 0:
        raise ConfigError(f"--time-scale must be >= 0, got {time_scale}")
    if width < 16 or height < 16:
        raise ConfigError(f"--width/--height must be at least 16, got {width}x{height}")
    if link_speed is not None and not link_speed > 0:
        raise ConfigError(f"--link-speed must be > 0 MB/s, got {link_speed:g}")
    try:
        host, port = parse_hostport(ptpip)
    except ValueError as exc:
        raise ConfigError(f"--ptpip {exc}") from exc
    try:
        personality = personality_name(vendor)
    except ValueError as exc:
        raise ConfigError(f"--vendor: {exc}") from None
    source = _frame_source(scene, width, height, seed)
    clock = Clock(time_scale)
    world = World(scene=getattr(source, "scene", None), clock=clock, seed=seed)
    extra = {} if link_speed is None else {"link_bytes_per_s": link_speed * 1e6}
    cam = make_camera(personality, world, frame_source=source, clock=clock, **extra)
    server = PtpIpServer(cam, host, port)
    try:
        server.start()
    except OSError as exc:
        # the server's OSError carries the whole sentence; drop the "[Errno N]" prefix
        raise ConfigError(f"{exc.strerror or exc}; --ptpip 127.0.0.1:0 picks a free port") from exc
    host, port = server.address
    stop_on_signals()
    # Ctrl-C is a clean stop from the moment the address is out: a client that reads it
    # may interrupt before this process gets to its wait loop. The stderr line goes
    # first: whoever has read the URL has been given the gphoto2 port too.
    try:
        typer.echo(
            f"simulated camera {cam.vendor} {cam.model} ({personality}, scene {scene}, time "
            f"scale {time_scale:g}); "
            f"gphoto2: --port ptpip:{host}:{port}:{port} --camera 'PTP/IP Camera'; Ctrl-C stops",
            err=True,
        )
        typer.echo(server.url, color=False)
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        typer.echo("stopping the simulated camera", err=True)
    finally:
        server.stop()
        cam.wait_idle(5.0)


def register(app: typer.Typer, sim: typer.Typer) -> None:
    """Add ``rig sim camera``."""
    sim.command("camera")(camera_command)


__all__ = ["camera_command", "register"]

"""``rig sim motion``: serve a simulated GRBL 1.1 controller on a pty or a TCP socket.

    rig sim motion --profile examples/profiles/turntable.toml          # prints a pty path
    rig sim motion --socket 127.0.0.1:0 --time-scale 0.1               # socket://HOST:PORT

The one stdout line, ``simulated GRBL on WHERE``, ends with what ``--motion`` takes (the
pty path, or ``socket://HOST:PORT`` with the real port when port 0 asked for a free one);
the rest goes to stderr.

``--state FILE`` keeps the physical world apart from the controller: the axes' physical
position is written there as they move, and a simulator started again with the same
file finds the axes where the last one left them while its controller boots with a
machine position of 0, which is what killing it models: a power loss. ``--trace FILE``
appends one JSON line per motion start and stop (wall time, physical and logical
position): the truth tests check frames against.
"""

from __future__ import annotations

from typing import Annotated

import typer

from rig.errors import ConfigError


def parse_socket(text: str) -> tuple[str, int]:
    """``HOST:PORT`` or ``:PORT`` -> ``(host, port)``; the host defaults to 127.0.0.1."""
    host, sep, port_s = text.rpartition(":")
    try:
        port = int(port_s)
    except ValueError:
        port = -1
    if not sep or not 0 <= port <= 65535:
        raise ConfigError(
            f"--socket {text!r}: expected HOST:PORT with PORT in 0..65535 "
            "(0 picks a free port), e.g. 127.0.0.1:2323"
        )
    return host or "127.0.0.1", port


def register(app: typer.Typer, sim: typer.Typer) -> None:
    """Add ``rig sim motion``."""

    @sim.command("motion")
    def motion(
        profile: Annotated[
            str | None,
            typer.Option(
                "--profile",
                help="Rig profile (TOML) to configure it (axes, limits).",
                envvar="RIG_PROFILE",
            ),
        ] = None,
        socket_addr: Annotated[
            str | None,
            typer.Option(
                "--socket",
                help="Serve on HOST:PORT (open it as socket://HOST:PORT) instead of a pty; "
                "port 0 picks a free one.",
            ),
        ] = None,
        link: Annotated[
            str | None, typer.Option("--link", help="Keep a symlink to the pty at this path.")
        ] = None,
        time_scale: Annotated[
            float,
            typer.Option(
                "--time-scale",
                "--scale",
                help="Wall seconds per simulated second (1 = real timings, 0.1 = ten times "
                "faster, 0 = instant).",
            ),
        ] = 1.0,
        no_reset: Annotated[
            bool, typer.Option("--no-reset", help="Do not reset when the port is opened.")
        ] = False,
        buffered: Annotated[
            bool,
            typer.Option(
                "--buffered", help="Answer a line only after the next byte (grbl-sim's input)."
            ),
        ] = False,
        state: Annotated[
            str | None,
            typer.Option("--state", help="Keep the axes' physical position in this JSON file."),
        ] = None,
        trace: Annotated[
            str | None,
            typer.Option("--trace", help="Append each motion start and stop to this JSON file."),
        ] = None,
    ) -> None:
        """Serve a simulated GRBL 1.1 controller on a pty or a TCP socket until Ctrl-C.

        No camera sees it move: for a camera on the rig, use rig sim rig.

        Example: rig sim motion --profile examples/profiles/turntable.toml --time-scale 0.1
        """
        import threading

        if time_scale < 0:
            raise ConfigError(f"--time-scale must be >= 0, got {time_scale:g}")
        address = parse_socket(socket_addr) if socket_addr else None
        if link and address:
            raise ConfigError("--link names a pty symlink; it cannot go with --socket")

        from simulators.clock import Clock
        from simulators.grbl import GrblSim, PtyPort, SimConfig, SocketPort
        from simulators.world import World

        world = World(clock=Clock(time_scale))
        physical = _load_state(state)
        if profile:
            from rig.motion_url import make_simulator
            from rig.profile import load_profile

            prof = load_profile(profile)
            start = None
            if physical:
                start = {
                    a.name: physical[a.controller_axis] - a.origin
                    for a in prof.axes.values()
                    if a.controller_axis in physical
                }
            sim_ = make_simulator(
                prof,
                world=world,
                reset_on_open=not no_reset,
                buffered_input=buffered,
                start=start,
            )
        else:
            config = SimConfig(
                axis_map={"X": "x", "Y": "y", "Z": "z"},
                reset_on_open=not no_reset,
                buffered_input=buffered,
                start=physical or {},
            )
            sim_ = GrblSim(config, world=world)
        if state or trace:
            _record(sim_, state, trace)
        try:
            if address:
                try:
                    server = SocketPort(sim_, *address)
                except OSError as exc:
                    raise ConfigError(
                        f"cannot listen on {socket_addr}: {exc.strerror or exc} "
                        "(another simulator on that port? port 0 picks a free one)"
                    ) from exc
                where = server.url
            else:
                try:
                    server = PtyPort(sim_, link_path=link)
                except OSError as exc:
                    where = f"a pty at {link}" if link else "a pty"
                    raise ConfigError(f"cannot open {where}: {exc}") from exc
                where = server.path
        except BaseException:
            sim_.close()
            raise
        from rig.cli.simcamera import stop_on_signals

        stop_on_signals()
        # Ctrl-C is a clean stop from the moment the address is out (see rig sim camera)
        try:
            typer.echo(
                f"GRBL 1.1, time scale {time_scale:g}; open it with --motion {where}; Ctrl-C stops",
                err=True,
            )
            typer.echo(f"simulated GRBL on {where}")  # after stderr's line (rig sim camera)
            threading.Event().wait()
        except KeyboardInterrupt:
            typer.echo("stopping the simulated controller", err=True)
        finally:
            server.close()
            sim_.close()


def _load_state(path: str | None) -> dict[str, float]:
    """The physical position a previous simulator left in ``path`` (empty if none)."""
    import json
    from pathlib import Path

    if not path or not Path(path).exists():
        return {}
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        return {str(k): float(v) for k, v in data["physical"].items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ConfigError(f"--state {path}: not a simulator state file ({exc})") from None


def _record(sim: object, state: str | None, trace: str | None) -> None:
    """Write the physical position to ``state`` as it changes; motion events to ``trace``."""
    import json
    import os
    import time

    axes = "XYZ"
    zero = sim.config.world_zero  # type: ignore[attr-defined]
    names = sim.config.axis_map  # type: ignore[attr-defined]
    last = {"t": 0.0, "pos": None}

    def logical(phys: tuple[float, ...]) -> dict[str, float]:
        return {
            names[a]: round(p - zero.get(a, 0.0), 6)
            for a, p in zip(axes, phys, strict=True)
            if a in names
        }

    def on_physical(phys: tuple[float, ...]) -> None:
        if state is None:
            return
        now = time.monotonic()
        if phys == last["pos"] or now - last["t"] < 0.002:
            return
        last["t"], last["pos"] = now, phys
        tmp = f"{state}.tmp"
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump({"physical": dict(zip(axes, phys, strict=True)), "world": logical(phys)}, f)
        os.replace(tmp, state)

    def on_motion(kind: str, phys: tuple[float, ...]) -> None:
        on_physical(phys)
        if trace is None:
            return
        line = {"t": time.time(), "event": kind, "physical": list(phys), "world": logical(phys)}
        with open(trace, "a", encoding="utf-8") as f:
            f.write(json.dumps(line) + "\n")

    sim.on_physical = on_physical  # type: ignore[attr-defined]
    sim.on_motion = on_motion  # type: ignore[attr-defined]
    on_motion("boot", sim.physical_position)  # type: ignore[attr-defined]

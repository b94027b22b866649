"""``rig sim motion``: serve a simulated GRBL 1.1 controller on a pty or a TCP socket.

    rig sim motion --profile examples/profiles/turntable.toml          # prints a pty path
    rig sim motion --socket 127.0.0.1:0 --time-scale 0.1               # socket://HOST:PORT

The one stdout line, ``simulated GRBL on WHERE``, ends with what ``--motion`` takes (the
pty path, or ``socket://HOST:PORT`` with the real port when port 0 asked for a free one);
the rest goes to stderr.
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
            typer.Option("--profile", help="Rig profile (TOML) to configure it (axes, limits)."),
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
    ) -> None:
        """Serve a simulated GRBL 1.1 controller on a pty or a TCP socket until Ctrl-C."""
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
        if profile:
            from rig.motion_url import make_simulator
            from rig.profile import load_profile

            sim_ = make_simulator(load_profile(profile), world=world, reset_on_open=not no_reset)
        else:
            config = SimConfig(axis_map={"X": "x", "Y": "y", "Z": "z"}, reset_on_open=not no_reset)
            sim_ = GrblSim(config, world=world)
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
        # Ctrl-C is a clean stop from the moment the address is out (see rig sim camera)
        try:
            typer.echo(f"simulated GRBL on {where}")
            typer.echo(
                f"GRBL 1.1, time scale {time_scale:g}; open it with --motion {where}; Ctrl-C stops",
                err=True,
            )
            threading.Event().wait()
        except KeyboardInterrupt:
            typer.echo("stopping the simulated controller", err=True)
        finally:
            server.close()
            sim_.close()

"""``rig sim motion``: serve a simulated GRBL 1.1 controller on a pty or a TCP socket."""

from __future__ import annotations

from typing import Annotated

import typer

from rig.errors import ConfigError


def register(app: typer.Typer, sim: typer.Typer) -> None:
    """Add ``rig sim motion``."""

    @sim.command("motion")
    def motion(
        profile: Annotated[
            str | None, typer.Option("--profile", help="Rig profile (TOML) to configure it.")
        ] = None,
        socket_addr: Annotated[
            str | None,
            typer.Option("--socket", help="Serve on HOST:PORT (socket://) instead of a pty."),
        ] = None,
        link: Annotated[
            str | None, typer.Option("--link", help="Keep a symlink to the pty at this path.")
        ] = None,
        scale: Annotated[
            float, typer.Option("--scale", help="Wall seconds per simulated second.")
        ] = 1.0,
        no_reset: Annotated[
            bool, typer.Option("--no-reset", help="Do not reset when the port is opened.")
        ] = False,
    ) -> None:
        """Serve until Ctrl-C; prints the pty path or socket address to open."""
        import threading

        from simulators.clock import Clock
        from simulators.grbl import GrblSim, PtyPort, SimConfig, SocketPort
        from simulators.world import World

        world = World(clock=Clock(scale))
        if profile:
            from rig.motion_url import make_simulator
            from rig.profile import load_profile

            sim_ = make_simulator(load_profile(profile), world=world, reset_on_open=not no_reset)
        else:
            config = SimConfig(axis_map={"X": "x", "Y": "y", "Z": "z"}, reset_on_open=not no_reset)
            sim_ = GrblSim(config, world=world)
        if socket_addr:
            host, _, port_s = socket_addr.rpartition(":")
            try:
                port = int(port_s)
            except ValueError:
                raise ConfigError(f"--socket expects HOST:PORT, got {socket_addr!r}") from None
            try:
                server = SocketPort(sim_, host or "127.0.0.1", port)
            except OSError as exc:
                raise ConfigError(f"cannot listen on {socket_addr}: {exc}") from exc
            typer.echo(f"simulated GRBL on {server.url}", err=False)
        else:
            server = PtyPort(sim_, link_path=link)
            typer.echo(f"simulated GRBL on {server.path}")
        typer.echo("Ctrl-C to stop", err=True)
        try:
            threading.Event().wait()
        except KeyboardInterrupt:
            pass
        finally:
            server.close()
            sim_.close()

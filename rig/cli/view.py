"""``rig view SESSION|PROBE.exr``: the real-time viewer page, optionally served locally."""

from __future__ import annotations

from pathlib import Path

import typer

from rig.errors import ConfigError


def register(app: typer.Typer, sim: typer.Typer) -> None:
    """Add ``rig view``."""
    app.command("view")(view_command)


def view_command(
    source: Path = typer.Argument(
        ..., help="A probe session directory, or a lat-long (2:1) or cube-cross HDR image."
    ),
    output: Path | None = typer.Option(
        None,
        "-o",
        "--output",
        help="Page to write (default SESSION/derived/viewer.html, or NAME_viewer.html beside "
        "the image).",
    ),
    serve: bool = typer.Option(
        False, "--serve", help="Serve the page on 127.0.0.1 and print its URL; Ctrl-C stops."
    ),
    port: int = typer.Option(0, "--port", help="Port for --serve (0: any free port)."),
    face_size: int = typer.Option(
        512, "--face-size", help="Largest cube face the page stores (texels; a power of two)."
    ),
) -> None:
    """Write a self-contained WebGL2 page: the probe lighting two spheres.

    A mirror sphere and an 18% grey diffuse sphere in the captured
    environment, rendered in float framebuffers with bloom and four
    tone-mapping operators (linear, S-curve, retinex, Reinhard).

    W/A/S/D move, drag looks around, Up/Down exposure, Left/Right bloom
    threshold, V/B/N/M operator; the address keeps the look, so a link
    shares it.

    Example: rig view SHOOT1 --serve
    """
    from rig.viewer import build_viewer, default_state
    from rig.viewer.state import OPERATOR_KEYS

    if face_size < 8:
        raise ConfigError(f"--face-size must be at least 8 texels, got {face_size}")
    if not 0 <= port <= 65535:
        raise ConfigError(f"--port must lie in 0..65535, got {port}")
    path, env = build_viewer(source, output, max_face=face_size)
    look = default_state(env)
    typer.echo(
        f"viewer: {path.resolve()} ({path.stat().st_size / 1e6:.1f} MB; cube faces "
        f"{env.face_size}x{env.face_size}; opens at {look.ev:+.2f} EV, {look.op} "
        f"({OPERATOR_KEYS[look.op]}))"
    )
    for note in env.notes:
        typer.echo(f"note: {note}", err=True)
    if serve:
        _serve(path, port)


def _serve(page: Path, port: int) -> None:
    """Serve ``page``'s directory on 127.0.0.1 until Ctrl-C."""
    import functools
    import http.server
    import sys

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, format: str, *args) -> None:
            pass

    handler = functools.partial(Quiet, directory=str(page.parent.resolve()))
    try:
        server = http.server.ThreadingHTTPServer(("127.0.0.1", port), handler)
    except OSError as exc:
        raise ConfigError(
            f"cannot serve on 127.0.0.1:{port} ({exc.strerror or exc}); pick another --port, "
            "or 0 for any free one"
        ) from None
    url = f"http://127.0.0.1:{server.server_address[1]}/{page.name}"
    typer.echo(f"serving {url} (Ctrl-C stops)")
    sys.stdout.flush()
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        typer.echo("stopped")
    finally:
        server.server_close()

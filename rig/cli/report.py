"""``rig report SESSION``: the self-contained HTML report of a session."""

from __future__ import annotations

from pathlib import Path

import typer

from rig.errors import ConfigError


def register(app: typer.Typer, sim: typer.Typer) -> None:
    """Add ``rig report``."""
    app.command("report")(report_command)


def report_command(
    session: Path = typer.Argument(..., help="Session directory."),
    output: Path | None = typer.Option(
        None, "-o", "--output", help="Where to write it (default SESSION/derived/report.html)."
    ),
    process: bool = typer.Option(
        False, "--process", help="Run the processing stages first (merge, probe, previews)."
    ),
    response: str | None = typer.Option(
        None,
        "--response",
        help="With --process, for JPEG-only frames: auto (recover from each bracket, the "
        "default), srgb (single-exposure sessions), linear, or a curve FILE from `rig "
        "response`. Raw frames are linear and need none.",
    ),
) -> None:
    """Write the session's self-contained HTML report.

    Plan against what happened, brackets with histograms, response curves, merged
    previews, probe maps, a sphere lit by the irradiance and per-stage figures.
    """
    if response is not None and not process:
        raise ConfigError("--response applies to --process (the merge); add --process")
    if process:
        from rig.response import session_response
        from rig.stages import run_stages

        run_stages(session, context={"response": session_response(response)})
    from rig.report import build_report

    path = build_report(session, output)
    typer.echo(f"report: {path.resolve()}")

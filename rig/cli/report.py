"""``rig report SESSION``: the self-contained HTML report of a session."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer, sim: typer.Typer) -> None:
    """Add ``rig report``."""
    app.command("report")(report_command)


def report_command(
    session: Path = typer.Argument(..., help="Session directory."),
    output: Path | None = typer.Option(
        None, "-o", "--output", help="Where to write it (default SESSION/derived/report.html)."
    ),
    process: bool = typer.Option(
        False,
        "--process",
        help="Run the processing stages first, as `rig process` does (a local cluster; "
        "what an earlier run finished is reused).",
    ),
) -> None:
    """Write the session's self-contained HTML report.

    Plan against what happened, brackets with histograms, response curves, merged
    previews, probe maps, a sphere lit by the irradiance and per-stage figures.
    """
    from rig.report import build_report

    if process:
        from rig.process import process as run_graph

        run_graph([session])  # its last task writes derived/report.html
        if output is None:
            typer.echo(f"report: {(session / 'derived' / 'report.html').resolve()}")
            return
    path = build_report(session, output)
    typer.echo(f"report: {path.resolve()}")

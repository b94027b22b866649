"""``rig demo``: shoot a light probe on the simulated rig and run every stage."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table


def register(app: typer.Typer, sim: typer.Typer) -> None:
    """Add ``rig demo``."""
    app.command("demo")(demo_command)


def demo_command(
    out: Path = typer.Argument(Path("hdrig-demo"), help="Output directory."),
    time_scale: float = typer.Option(
        0.1,
        "--time-scale",
        help="Wall seconds per simulated second (1 = real timings, 0.1 = ten times faster, "
        "0 = instant).",
    ),
    size: str = typer.Option("640x480", "--size", help="Simulated frame size WxH."),
    as_json: bool = typer.Option(
        False,
        "--json",
        help="JSON on stdout: capture and stage events as JSON lines, then one document "
        "(outputs, stages); human text on stderr.",
    ),
) -> None:
    """Shoot a light probe on the simulated rig, then run every processing stage.

    Two views 90 degrees apart, each a scene-metered bracket, through the real PTP and
    GRBL drivers; then merge, unwrap and fill, cube and angular maps, irradiance,
    previews, the real-time viewer page and the report. Prints where each output is.

    Example: rig demo hdrig-demo --size 320x240 --time-scale 0
    """
    from rig import demo
    from rig.cli.capture import _Display, parse_size
    from rig.progress import StageProgress

    w, h = parse_size(size)
    console = Console(stderr=True)
    console.print(
        "[bold]rig demo[/]: simulated camera (PTP over a simulated USB bus) and turntable "
        "(GRBL on a simulated serial port), one chrome ball in an HDR sky"
    )
    display = _Display(as_json=as_json, total_positions=2, shots_hint=6)
    with display:  # the capture bars end here: processing has its own lines
        result, context = demo.shoot(out, on_event=display, time_scale=time_scale, size=(w, h))
    progress = StageProgress(console, as_json=as_json)
    with progress:
        demo.process(
            result,
            context,
            stage_callback=progress.on_stage,
            on_start=progress.on_start,
            on_step=progress.on_step,
        )
    table = Table(title=f"rig demo: {result.frames} frames -> {out}")
    for col in ("stage", "seconds", "error / note", "outputs"):
        table.add_column(col)
    for row in demo.describe_outputs(result):
        table.add_row(*row)
    human = console if as_json else Console()
    human.print(table)
    derived = result.session / "derived"
    report = derived / "report.html"
    viewer = derived / "viewer.html"
    if as_json:
        doc = {
            "event": "demo",
            "session": str(result.session.resolve()),
            "frames": result.frames,
            "capture_seconds": result.capture_seconds,
            "report": str(report.resolve()) if report.exists() else None,
            "viewer": str(viewer.resolve()) if viewer.exists() else None,
            "stages": [s.as_json(result.session) for s in result.stages],
        }
        typer.echo(json.dumps(doc, default=str))
        return
    if report.exists():
        human.print(f"report: {report.resolve()}", highlight=False, soft_wrap=True)
    if viewer.exists():
        human.print(f"viewer: {viewer.resolve()}", highlight=False, soft_wrap=True)

"""``rig demo``: shoot a light probe on the simulated rig and run every stage."""

from __future__ import annotations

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
    as_json: bool = typer.Option(False, "--json", help="Progress events as JSON lines."),
) -> None:
    """Shoot a light probe on the simulated rig, then run every processing stage.

    Two views 90 degrees apart, each a scene-metered bracket, through the real PTP and
    GRBL drivers; then merge, unwrap and fill, cube and angular maps, irradiance,
    previews, the real-time viewer page and the report. Prints where each output is.
    """
    from rig import demo
    from rig.cli.capture import _Display, parse_size

    w, h = parse_size(size)
    console = Console(stderr=True)
    console.print(
        "[bold]rig demo[/]: simulated camera (PTP over a simulated USB bus) and turntable "
        "(GRBL on a simulated serial port), one chrome ball in an HDR sky"
    )
    display = _Display(as_json=as_json, total_positions=2, shots_hint=6)

    def stage_done(r) -> None:
        console.print(f"  stage [cyan]{r.name}[/] {r.seconds:.1f} s {r.error or r.note}")

    with display:
        result = demo.run(
            out,
            on_event=display,
            time_scale=time_scale,
            size=(w, h),
            stage_callback=stage_done,
        )
    table = Table(title=f"rig demo: {result.frames} frames -> {out}")
    for col in ("stage", "seconds", "error / note", "outputs"):
        table.add_column(col)
    for row in demo.describe_outputs(result):
        table.add_row(*row)
    Console().print(table)
    report = result.session / "derived" / "report.html"
    if report.exists():
        Console().print(f"report: {report.resolve()}")
    viewer = result.session / "derived" / "viewer.html"
    if viewer.exists():
        Console().print(f"viewer: {viewer.resolve()}")

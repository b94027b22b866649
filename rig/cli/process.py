"""``rig process``: the processing stages of sessions (or bracket folders) as Dask tasks.

    rig process SESSION... [--stages merge,probe,lightfield,previews,report]
                [--scheduler tcp://HOST:8786 | --workers N] [--memory-per-worker 2GiB] [--json]
    rig process --brackets DIR/*/ [-o OUT]

By default a local cluster of worker processes (one per core) runs the tasks; ``--workers
0`` runs them inline; ``--scheduler`` sends them to a running ``dask scheduler`` whose
workers see the sessions at the same paths. Finished tasks are recorded in
``derived/process.jsonl``: run the same command again after an interruption and only
what is missing runs. See :mod:`rig.process`.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

_console = Console(stderr=True, emoji=False, soft_wrap=True)


class _Display:
    """Events as one rich progress bar per stage, or as JSON lines with ``--json``."""

    def __init__(self, *, as_json: bool) -> None:
        self.as_json = as_json
        self.progress: Progress | None = None
        self.bars: dict[str, Any] = {}

    def __enter__(self) -> _Display:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.progress is not None:
            self.progress.__exit__(None, None, None)

    def __call__(self, event: dict[str, Any]) -> None:
        if self.as_json:
            sys.stdout.write(json.dumps(event, default=str) + "\n")
            sys.stdout.flush()
            return
        kind = event["event"]
        if kind == "start":
            where = (
                "inline, in this process"
                if not event["workers"]
                else f"on {event['workers']} workers at {event['scheduler']}"
            )
            _console.print(f"{event['tasks']} tasks {where}", highlight=False)
            if event.get("dashboard"):
                _console.print(f"dashboard: {event['dashboard']}", highlight=False)
            self.progress = Progress(
                TextColumn("{task.description:<10}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                TextColumn("{task.fields[note]}"),
                console=_console,
            )
            self.progress.__enter__()
            for stage, n in event["stages"].items():
                self.bars[stage] = self.progress.add_task(stage, total=n, note="")
        elif kind == "compile":
            from rig.progress import COMPILING

            _console.print(f"{event['stage']}: {COMPILING}", highlight=False)
        elif kind == "task" and self.progress is not None:
            bar = self.bars[event["stage"]]
            note = event["label"] + (" (reused)" if event["status"] == "skipped" else "")
            self.progress.update(bar, advance=1, note=note)


def process_command(
    sessions: Annotated[
        list[Path],
        typer.Argument(help="Session directories (or, with --brackets, bracket folders)."),
    ],
    stages: Annotated[
        str | None,
        typer.Option(
            "--stages",
            help="Comma-separated stages to run, with what they need first: merge, probe, "
            "lightfield, previews, report (default: all that apply).",
        ),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option("--scheduler", help="A running Dask scheduler, like tcp://HOST:8786."),
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option(
            "--workers",
            help="Worker processes of the local cluster (default one per core; 0 = inline).",
        ),
    ] = None,
    memory_per_worker: Annotated[
        str | None,
        typer.Option("--memory-per-worker", help="Memory limit of each local worker, like 2GiB."),
    ] = None,
    brackets: Annotated[
        bool,
        typer.Option(
            "--brackets",
            help="The arguments are folders of bracketed photos: one merge each (times "
            "from the folder's list file, else EXIF).",
        ),
    ] = False,
    output: Annotated[
        Path | None,
        typer.Option(
            "-o",
            "--output",
            help="With --brackets: write OUTPUT/<folder>.exr (default FOLDER/derived/merged.exr).",
        ),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print events as JSON lines.")] = False,
) -> None:
    """Run the processing stages as tasks on a local or external Dask cluster.

    Each position's merge, each probe view, the fill, the light-field stack in depth
    chunks, the previews and the report are tasks with explicit dependencies; outputs
    are written to a temporary name and renamed, and a rerun skips what is done.

    Example: rig process SHOOT1 SHOOT2 --workers 2 (or --scheduler tcp://HOST:8786;
    rig process --brackets photos/*/ merges folders of bracketed photos)
    """
    from rig.process import process

    wanted = [s.strip() for s in stages.split(",") if s.strip()] if stages else None
    with _Display(as_json=as_json) as display:
        try:
            result = process(
                sessions,
                brackets=brackets,
                output=output,
                stages=wanted,
                scheduler=scheduler,
                workers=workers,
                memory_per_worker=memory_per_worker,
                on_event=display,
            )
        except KeyboardInterrupt:
            _console.print(
                "interrupted: finished tasks are recorded (derived/process.jsonl); run the "
                "same command again to continue"
            )
            raise typer.Exit(130) from None
    if not as_json:
        typer.echo(
            f"processed {len(sessions)} {'folder' if brackets else 'session'}"
            f"{'s' if len(sessions) != 1 else ''}: {result.ran} tasks ran, "
            f"{result.skipped} reused, {result.seconds:.1f} s"
        )


def register(app: typer.Typer, sim: typer.Typer) -> None:
    """Add ``rig process``."""
    app.command("process")(process_command)

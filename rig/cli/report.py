"""``rig report SESSION``: the self-contained HTML report of a session."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from rig.errors import ConfigError


def register(app: typer.Typer, sim: typer.Typer) -> None:
    """Add ``rig report``."""
    app.command("report")(report_command)


def truth_context(session_path: Path, truth_dir: Path | None) -> tuple[dict[str, Any], Any]:
    """The processing context a simulator's truth gives a session, and the truth.

    The stages take the lens from the truth only when the session recorded none
    (:func:`rig.truth.session_lens`).
    """
    from rig.session import Session
    from rig.truth import find_truth, link_truth

    session = Session(session_path)
    truth = find_truth(session, truth_dir)
    context: dict[str, Any] = {}
    if truth is None:
        return context, None
    if truth_dir is not None:
        link_truth(session, truth)
    if truth.has_environment:
        context["truth"] = {"environment": truth}
    return context, truth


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
    workers: int | None = typer.Option(
        None,
        "--workers",
        help="With --process: worker processes of the local cluster (default one per "
        "core; 0 runs every stage in this process).",
        envvar="RIG_WORKERS",
    ),
    response: str | None = typer.Option(
        None,
        "--response",
        help="With --process, for JPEG-only frames: auto (recover from each bracket, the "
        "default), srgb (single-exposure sessions), linear, or a curve FILE from `rig "
        "response`. Raw frames are linear and need none.",
    ),
    truth: Path | None = typer.Option(
        None,
        "--truth",
        help="A simulator's truth folder (rig sim rig --truth DIR): errors against it in the "
        "report [default: SESSION/truth when a sim: camera wrote one].",
        envvar="RIG_TRUTH",
    ),
    as_json: bool = typer.Option(
        False,
        "--json",
        help="JSON on stdout: stage progress as JSON lines, then one document (report "
        "path, stages); human text on stderr.",
    ),
) -> None:
    """Write the session's self-contained HTML report.

    Plan against what happened, brackets with histograms, response curves, merged
    previews, probe maps, a sphere lit by the irradiance, errors against a simulator's
    truth and per-stage figures. When a stage fails, the report is still written and
    shows the failure (exit status 2).

    Example: rig report SHOOT1 --process
    """
    from rig.journal import CaptureDir

    if response is not None and not process:
        raise ConfigError("--response applies to --process (the merge); add --process")
    if workers is not None and not process:
        raise ConfigError("--workers applies to --process; add --process")
    if not CaptureDir(session).exists():
        raise ConfigError(
            f"{session} is not a capture session (no session.json); give the directory "
            "`rig capture` wrote"
        )
    context, found = truth_context(session, truth)
    results: list[Any] = []
    failure: BaseException | None = None
    if process:
        from rig.process import process as run_graph
        from rig.progress import GraphProgress, StageProgress
        from rig.response import session_response

        session_response(response)  # a bad --response fails before any worker starts
        context = {**context, "response": response}
        progress = StageProgress(as_json=as_json)
        with progress:
            try:
                run_graph(
                    [session],
                    workers=workers,
                    context=context,
                    on_event=GraphProgress(progress),
                    keep_going=True,
                )
            except Exception as exc:  # the report shows it; the CLI reports it after
                failure = exc
        from rig.stages import StageResult

        stages_file = session / "derived" / "stages.json"
        if stages_file.is_file():
            results = [
                StageResult(
                    row["name"],
                    float(row.get("seconds") or 0.0),
                    [session / p for p in row.get("outputs", [])],
                    error=row.get("error") or "",
                    note=row.get("note") or "",
                    info=row.get("info") or {},
                )
                for row in json.loads(stages_file.read_text())
            ]
    from rig.report import build_report

    report_ran = any(r.name == "report" and not r.info.get("failed") for r in results)
    if report_ran and output is None:
        path = session / "derived" / "report.html"
    else:
        path = build_report(session, output)
    if as_json:
        typer.echo(
            json.dumps(
                {
                    "report": str(path.resolve()),
                    "truth": str(found.folder) if found is not None else None,
                    "stages": [
                        {
                            "name": r.name,
                            "seconds": r.seconds,
                            "error": r.error,
                            "note": r.note,
                            "failed": bool(r.info.get("failed")),
                            "outputs": [str(p) for p in r.outputs],
                        }
                        for r in results
                    ],
                    "failed": failure is not None,
                }
            )
        )
    else:
        typer.echo(f"report: {path.resolve()}", err=failure is not None)
    if failure is not None:
        from rich.console import Console
        from rich.markup import escape

        from rig.errors import RigError

        if not isinstance(failure, RigError):
            raise failure
        console = Console(stderr=True, emoji=False, highlight=False)
        console.print(f"[bold red]error:[/] {escape(str(failure))}", soft_wrap=True)
        console.print(
            f"the report shows what was done and what failed: {escape(str(path.resolve()))}",
            soft_wrap=True,
        )
        raise typer.Exit(2)

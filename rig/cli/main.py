"""The ``rig`` command line.

Each command family lives in its own module under ``rig.cli`` and adds itself through
``register(app, sim)``: ``app`` is the top-level ``rig`` app, ``sim`` the ``rig sim``
group that serves simulated devices. Errors from hdrig (:class:`rig.errors.RigError`)
are printed as one clear message, without a traceback, and exit with status 2.

Warnings never reach the terminal as raw Python warnings (``file.py:12: FutureWarning:
...``): hdrig's own print as one ``warning:`` line, known third-party ones are
translated into one ``note:`` line saying what they mean here, and the rest are logged
(logger ``rig.warnings``; ``RIG_DEBUG=1`` shows them).

Environment: ``RIG_CAMERA``, ``RIG_MOTION`` and ``RIG_PROFILE`` give the default
``--camera``, ``--motion`` and ``--profile`` of every command that takes them;
``RIG_TRUTH`` the default ``--truth`` of ``rig report``.
"""

from __future__ import annotations

import logging
import os
import sys
import warnings
from typing import Any

import typer
from rich.console import Console
from rich.markup import escape

from rig.errors import RigError

app = typer.Typer(
    name="rig",
    help="Capture-rig controller and tethered HDR acquisition.\n\n"
    "Example: rig demo (a light probe shot and processed on simulated devices); "
    "rig COMMAND -h for each command's options and example.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)
sim = typer.Typer(
    help="Serve simulated devices until Ctrl-C.\n\nExample: rig sim rig --scene probe",
    no_args_is_help=True,
)
app.add_typer(sim, name="sim")


def _print_version(value: bool) -> None:
    if value:
        from rig import __version__

        typer.echo(f"hdrig {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False,
        "--version",
        callback=_print_version,
        is_eager=True,
        help="Print hdrig's version and exit.",
    ),
) -> None:
    """Capture-rig controller and tethered HDR acquisition."""


# Command families, one module each; a module adds its commands in register().
_FAMILIES: list[str] = [
    "rig.cli.tonemap",
    "rig.cli.lightfield",
    "rig.cli.camera",
    "rig.cli.simcamera",
    "rig.cli.motion",
    "rig.cli.simmotion",
    "rig.cli.simrig",
    "rig.cli.probe",
    "rig.cli.capture",
    "rig.cli.demo",
    "rig.cli.hdr",
    "rig.cli.report",
    "rig.cli.view",
    "rig.cli.process",
]


_registered = False


def _register_all() -> None:
    """Add every family's commands, once per process (main() may run many times)."""
    global _registered
    import importlib

    if _registered:
        return
    for name in _FAMILIES:
        importlib.import_module(name).register(app, sim)
    _registered = True


#: packages whose warning classes are hdrig's own (printed as a ``warning:`` line)
_OWN_PACKAGES = ("rig", "drivers", "pipeline", "simulators")
#: third-party warnings translated into what they mean for a user of hdrig
_TRANSLATED = {
    "MatrixRankWarning": (
        "a least-squares solve had too little independent data (a singular matrix, "
        "typically from frames that are all clipped or all black) and fell back to an "
        "approximate solution; check the frames and the result"
    ),
}
_log = logging.getLogger("rig.warnings")


def _own_file(filename: str) -> bool:
    parts = os.path.normpath(filename).split(os.sep)
    return any(p in _OWN_PACKAGES for p in parts[-3:-1])


def show_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: Any = None,
    line: str | None = None,
) -> None:
    """``warnings.showwarning`` for the CLI: one line for the user, or a log record."""
    text = " ".join(str(message).split()) or category.__name__
    own_class = category.__module__.split(".")[0] in _OWN_PACKAGES
    console = Console(stderr=True, emoji=False, highlight=False)
    if own_class or (category is UserWarning and _own_file(filename)):
        console.print(f"[yellow]warning:[/] {escape(text)}", soft_wrap=True)
        return
    _log.info("%s: %s (%s:%d)", category.__name__, text, filename, lineno)
    note = _TRANSLATED.get(category.__name__)
    if note is not None and note not in _notes_shown:
        _notes_shown.add(note)
        console.print(f"note: {escape(note)}", soft_wrap=True)


_notes_shown: set[str] = set()


def main(argv: list[str] | None = None) -> int:
    """Run the ``rig`` CLI; return the exit status."""
    _register_all()
    if os.environ.get("RIG_DEBUG") == "1":
        logging.basicConfig(level=logging.DEBUG, format="%(name)s: %(message)s")
    with warnings.catch_warnings():
        warnings.showwarning = show_warning
        return _run(argv)


def _run(argv: list[str] | None) -> int:
    try:
        rv = app(args=argv, prog_name="rig", standalone_mode=False)
    except RigError as exc:
        Console(stderr=True, emoji=False).print(
            f"[bold red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True
        )
        return 2
    except KeyboardInterrupt:
        Console(stderr=True).print(
            "aborted: everything journaled so far is kept; `rig resume DIR` continues"
        )
        return 130
    except SystemExit as exc:  # typer/click exit paths (--help, usage errors)
        return int(exc.code or 0)
    except Exception as exc:
        # usage errors: typer bundles its own click, so match by shape, not by class
        show = getattr(exc, "show", None)
        code = getattr(exc, "exit_code", None)
        if callable(show) and isinstance(code, int):
            show()
            return code
        if type(exc).__name__ == "Abort":
            Console(stderr=True).print(
                "aborted: everything journaled so far is kept; `rig resume DIR` continues"
            )
            return 130
        raise
    return rv if isinstance(rv, int) else 0


if __name__ == "__main__":
    sys.exit(main())

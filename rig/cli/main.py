"""The ``rig`` command line.

Each command family lives in its own module under ``rig.cli`` and adds itself through
``register(app, sim)``: ``app`` is the top-level ``rig`` app, ``sim`` the ``rig sim``
group that serves simulated devices. Errors from hdrig (:class:`rig.errors.RigError`)
are printed as one clear message, without a traceback, and exit with status 2.
"""

from __future__ import annotations

import sys

import typer
from rich.console import Console
from rich.markup import escape

from rig.errors import RigError

app = typer.Typer(
    name="rig",
    help="Capture-rig controller and tethered HDR acquisition.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)
sim = typer.Typer(help="Serve simulated devices until Ctrl-C.", no_args_is_help=True)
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
    "rig.cli.probe",
    "rig.cli.capture",
    "rig.cli.demo",
    "rig.cli.hdr",
    "rig.cli.report",
    "rig.cli.process",
]


def _register_all() -> None:
    import importlib

    for name in _FAMILIES:
        importlib.import_module(name).register(app, sim)


def main(argv: list[str] | None = None) -> int:
    """Run the ``rig`` CLI; return the exit status."""
    _register_all()
    try:
        rv = app(args=argv, standalone_mode=False)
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

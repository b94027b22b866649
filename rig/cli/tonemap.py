"""``rig tonemap``: HDR file to display image, or a contact sheet of every operator.

rig tonemap IN.exr -o OUT.png --op durand --param target_contrast=8
rig tonemap IN.exr --sheet SHEET.png
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import typer

from rig.errors import ConfigError

_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"0", "false", "no", "off"}


def parse_value(name: str, text: str, default: Any, *, optional: bool = False) -> Any:
    """Convert ``text`` to the type of the parameter's ``default``.

    Booleans accept true/false/yes/no/1/0; tuples take comma-separated numbers; a
    parameter whose default is None takes ``none``, a number, or a word; ``optional``
    parameters (typed ``X | None``) also take ``none``.
    """
    t = text.strip()
    if optional and t.lower() == "none":
        return None
    try:
        if isinstance(default, bool):
            if t.lower() in _TRUE:
                return True
            if t.lower() in _FALSE:
                return False
            raise ValueError(t)
        if isinstance(default, int):
            return int(t)
        if isinstance(default, float):
            return float(t)
        if isinstance(default, tuple):
            return tuple(float(v) for v in t.split(",") if v.strip())
        if default is None:
            if t.lower() == "none":
                return None
            try:
                return float(t)
            except ValueError:
                return t
    except ValueError:
        kind = type(default).__name__
        raise ConfigError(f"--param {name}={text}: expected a value of type {kind}") from None
    return t


def parse_params(method: str, items: list[str]) -> dict[str, Any]:
    """Parse ``key=value`` items against the parameters of operator ``method``."""
    import inspect

    from pipeline.tonemap import METHODS, operator_parameters

    known = operator_parameters(method)
    signature = inspect.signature(METHODS[method]).parameters
    params: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or not key:
            raise ConfigError(f"--param {item!r}: write it as NAME=VALUE, e.g. key=0.18")
        if key not in known:
            raise ConfigError(
                f"--param {key}: operator {method!r} takes {', '.join(known) or 'no parameters'}"
            )
        optional = "None" in str(signature[key].annotation)
        params[key] = parse_value(key, value, known[key], optional=optional)
    return params


def _write_display(path: Path, pixels: Any) -> Path:
    from pipeline.io import write_image

    return write_image(path, pixels)


def tonemap_command(
    input_path: Path | None = typer.Argument(
        None, metavar="IN", help="HDR image (EXR, HDR, TIFF...)."
    ),
    output: Path | None = typer.Option(None, "-o", "--output", help="Tone-mapped image."),
    op: str = typer.Option("reinhard-global", "--op", help="Operator name (see --list)."),
    param: list[str] | None = typer.Option(
        None, "--param", "-p", help="Operator parameter NAME=VALUE (repeatable)."
    ),
    sheet: Path | None = typer.Option(
        None, "--sheet", help="Write a contact sheet of operators and settings here."
    ),
    thumb_width: int = typer.Option(320, "--thumb-width", help="Sheet thumbnail width (px)."),
    list_ops: bool = typer.Option(False, "--list", help="List operators and parameters."),
) -> None:
    """Tone-map an HDR image to an 8-bit sRGB file, or draw a contact sheet.

    Example: rig tonemap probe.exr -o probe.png --op durand --param target_contrast=8
    """
    from rich.console import Console

    from pipeline.tonemap import METHODS, operator_parameters, to_srgb8, tonemap

    # file names print as they are: no rich markup ("[b]") or emoji codes (":x:") in them
    console = Console(highlight=False, markup=False, emoji=False)
    if list_ops:
        for name in METHODS:
            defaults = ", ".join(f"{k}={v}" for k, v in operator_parameters(name).items())
            console.print(f"{name}  {defaults}")
        return
    if input_path is None:
        raise ConfigError("give the HDR image to tone-map: rig tonemap IN.exr -o OUT.png")
    if output is None and sheet is None:
        raise ConfigError("nothing to write: give -o OUT.png, --sheet SHEET.png, or both")
    if op not in METHODS:
        raise ConfigError(f"unknown operator {op!r}; choose from {', '.join(METHODS)}")
    params = parse_params(op, param or [])

    from pipeline.io import read_image

    image, _meta = read_image(input_path)
    if image.shape[2] not in (1, 3, 4):
        image = image[:, :, :3] if image.shape[2] > 3 else image[:, :, :1]
    if output is not None:
        display = tonemap(image, op, **params)
        written = _write_display(output, to_srgb8(display))
        console.print(f"wrote {written} ({op}, {display.shape[1]} x {display.shape[0]})")
    if sheet is not None:
        from pipeline.tonemap.sheet import SHEET_VARIANTS, contact_sheet

        grid = contact_sheet(image, thumb_width=thumb_width)
        written = _write_display(sheet, grid)
        rows = math.ceil(len(SHEET_VARIANTS) / 3)
        console.print(f"wrote {written} (contact sheet, {rows} operators x 3 settings)")


def register(app: typer.Typer, sim: typer.Typer) -> None:
    """Add ``rig tonemap`` to the CLI."""
    app.command("tonemap")(tonemap_command)

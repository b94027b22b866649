"""``rig lightfield``: refocus, focal stacks and depth maps from a light-field folder.

    rig lightfield refocus FOLDER --alpha 0.8 [--aperture 3] -o OUT.exr
    rig lightfield refocus FOLDER --depth 900 --focal-length-mm 50 --pixel-pitch-mm 0.006 \
        --units mm -o OUT.exr
    rig lightfield stack FOLDER --depths 32 -o STACK_DIR
    rig lightfield depth FOLDER -o depth.exr [--all-in-focus aif.exr]

FOLDER is a Stanford Light Field Archive folder (``out_{row}_{col}_{y}_{x}[_].png``) or
a grid capture session (a directory with ``session.json``, as ``rig capture lightfield``
writes): its merged views and journal positions are read by
:func:`rig.stages.session_lightfield`, merging the brackets first where needed (raw
frames are linear; JPEG-only frames go through ``--response``: ``auto`` recovers it
from each bracket, and a single-exposure grid takes ``srgb`` or a curve FILE, see
:mod:`rig.response`; ``--units`` does not apply; ``--focal-length-mm``/
``--pixel-pitch-mm`` override the session's lens). EXR outputs carry a ``confidence``
channel; each command also writes a JSON sidecar saying what ran.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from rig.errors import ConfigError

lightfield_app = typer.Typer(
    help="Refocus, focal stacks and depth from a light field (Stanford folder or grid session)."
    "\n\nExample: rig lightfield refocus GRID1 --depth 1000 -o refocus.exr",
    no_args_is_help=True,
)

Folder = Annotated[
    Path, typer.Argument(help="Stanford-layout folder, or a grid capture session directory.")
]
Response = Annotated[
    str | None,
    typer.Option(
        "--response",
        help="Response for 8/16-bit views: srgb (default for folders), linear, or a "
        ".npy/.txt/.csv table of 256 linear values per code (one column, or one per "
        "channel). For a session's JPEG-only frames: auto (default: recovered from each "
        "bracket), srgb (a single-exposure grid), linear or a curve FILE from `rig "
        "response`; raw frames need none.",
    ),
]
Units = Annotated[
    str, typer.Option("--units", help="Units of the view positions in the names: px or mm.")
]
FocalMM = Annotated[
    float | None, typer.Option("--focal-length-mm", help="Lens focal length (for --depth).")
]
PitchMM = Annotated[
    float | None, typer.Option("--pixel-pitch-mm", help="Pixel pitch in mm (for --depth).")
]
Aperture = Annotated[
    float | None,
    typer.Option("--aperture", help="Synthetic aperture radius in position units (default all)."),
]
Method = Annotated[
    str,
    typer.Option(
        "--method",
        help="auto (the one a cost model timed on this machine predicts faster; the output "
        "says why), shift-add or fourier-slice.",
    ),
]


def _response(text: str) -> Any:
    import numpy as np

    from pipeline.lightfield import RESPONSES

    if text in RESPONSES:
        return text
    path = Path(text)
    if not path.is_file():
        raise ConfigError(
            f"--response {text!r}: not one of {', '.join(RESPONSES)} and not a table file"
        )
    try:
        if path.suffix.lower() == ".npy":
            return np.load(path, allow_pickle=False)
        return np.loadtxt(path, delimiter="," if path.suffix.lower() == ".csv" else None)
    except (OSError, ValueError) as exc:
        raise ConfigError(f"--response {path}: cannot read the table ({exc})") from exc


def _load(folder: Path, response: str | None, units: str, focal: float | None, pitch: float | None):
    from pipeline.lightfield import CameraGeometry, open_lightfield

    if (focal is None) != (pitch is None):
        raise ConfigError("give both --focal-length-mm and --pixel-pitch-mm, or neither")
    geometry = None if focal is None else CameraGeometry(focal, pitch)  # type: ignore[arg-type]
    if (folder / "session.json").is_file():
        from rig.response import session_response
        from rig.session import Session
        from rig.stages import session_lightfield

        lf = session_lightfield(Session(folder), response=session_response(response))
        if geometry is not None:
            lf.geometry = geometry
        return lf
    curve = _response(response or "srgb")
    return open_lightfield(folder, response=curve, units=units, geometry=geometry)


def _sidecar(path: Path, info: dict[str, Any]) -> Path:
    side = path.with_suffix(".json")
    side.write_text(json.dumps(info, indent=2) + "\n")
    return side


def _write(path: Path, image: Any, confidence: Any) -> Path:
    from pipeline.io import write_image

    exr = path.suffix.lower() in (".exr", ".tif", ".tiff")
    return write_image(path, image, confidence=confidence if exr else None)


@lightfield_app.command("refocus")
def refocus_command(
    folder: Folder,
    output: Annotated[Path, typer.Option("-o", "--output", help="Refocused image (.exr).")],
    alpha: Annotated[
        float | None, typer.Option("--alpha", help="Pixels of shift per unit of view offset.")
    ] = None,
    depth: Annotated[
        float | None, typer.Option("--depth", help="Focus depth in mm (needs the geometry).")
    ] = None,
    aperture: Aperture = None,
    method: Method = "auto",
    response: Response = None,
    units: Units = "px",
    focal_length_mm: FocalMM = None,
    pixel_pitch_mm: PitchMM = None,
) -> None:
    """Refocus at one depth (--alpha A, or --depth MM with the geometry).

    Example: rig lightfield refocus GRID1 --depth 1000 -o GRID1/refocus_1m.exr
    """
    from rich.console import Console

    from pipeline.lightfield import refocus

    if (alpha is None) == (depth is None):
        raise ConfigError("give exactly one of --alpha A or --depth MM")
    lf = _load(folder, response, units, focal_length_mm, pixel_pitch_mm)
    result = refocus(lf, alpha=alpha, depth_mm=depth, aperture=aperture, method=method)
    written = _write(output, result.image, result.confidence)
    views = int((result.weights > 0).sum())
    _sidecar(
        written,
        {
            "method": result.method,
            "method_reason": result.method_reason,
            "predicted_seconds": result.predicted_seconds,
            "alpha": result.alpha,
            "depth_mm": result.depth_mm,
            "views": views,
            "source": lf.source,
        },
    )
    where = f"alpha {result.alpha:.6g}" + (
        f" ({result.depth_mm:.6g} mm)" if result.depth_mm is not None else ""
    )
    Console().print(f"wrote {written} ({result.method}, {where}, {views} views)", highlight=False)
    Console().print(result.method_reason, highlight=False)


def _stack(
    lf: Any,
    *,
    n: int,
    alpha_min: float | None,
    alpha_max: float | None,
    near: float | None,
    far: float | None,
    aperture: float | None,
    method: str,
) -> Any:
    from pipeline.lightfield import focal_stack

    if (alpha_min is None) != (alpha_max is None):
        raise ConfigError("give both --alpha-min and --alpha-max, or neither")
    if (near is None) != (far is None):
        raise ConfigError("give both --near and --far (mm), or neither")
    if alpha_min is not None and near is not None:
        raise ConfigError("give an alpha range or a depth range, not both")
    return focal_stack(
        lf,
        n=n,
        alpha_range=None if alpha_min is None else (alpha_min, alpha_max),  # type: ignore[arg-type]
        depth_range_mm=None if near is None else (near, far),  # type: ignore[arg-type]
        aperture=aperture,
        method=method,
    )


AlphaMin = Annotated[float | None, typer.Option("--alpha-min", help="Smallest alpha.")]
AlphaMax = Annotated[float | None, typer.Option("--alpha-max", help="Largest alpha.")]
Near = Annotated[float | None, typer.Option("--near", help="Nearest depth, mm.")]
Far = Annotated[float | None, typer.Option("--far", help="Farthest depth, mm.")]


@lightfield_app.command("stack")
def stack_command(
    folder: Folder,
    output: Annotated[Path, typer.Option("-o", "--output", help="Directory for the stack.")],
    depths: Annotated[int, typer.Option("--depths", help="Number of depths.")] = 32,
    alpha_min: AlphaMin = None,
    alpha_max: AlphaMax = None,
    near: Near = None,
    far: Far = None,
    aperture: Aperture = None,
    method: Method = "auto",
    response: Response = None,
    units: Units = "px",
    focal_length_mm: FocalMM = None,
    pixel_pitch_mm: PitchMM = None,
) -> None:
    """Write a focal stack: one EXR per depth plus stack.json (range estimated if not given).

    Example: rig lightfield stack GRID1 --depths 16 -o GRID1/stack
    """
    from rich.console import Console

    if depths < 1:
        raise ConfigError(f"--depths must be >= 1, got {depths}")
    if output.exists() and not output.is_dir():
        raise ConfigError(f"{output}: exists and is not a directory")
    lf = _load(folder, response, units, focal_length_mm, pixel_pitch_mm)
    stack = _stack(
        lf,
        n=depths,
        alpha_min=alpha_min,
        alpha_max=alpha_max,
        near=near,
        far=far,
        aperture=aperture,
        method=method,
    )
    output.mkdir(parents=True, exist_ok=True)
    files = []
    for i in range(len(stack)):
        path = _write(output / f"focus_{i:03d}.exr", stack.images[i], stack.confidence[i])
        files.append(path.name)
    depths_mm = None if stack.depths_mm is None else [float(d) for d in stack.depths_mm]
    info = {
        "method": stack.method,
        "method_reason": stack.method_reason,
        "predicted_seconds": stack.predicted_seconds,
        "alphas": [float(a) for a in stack.alphas],
        "depths_mm": [d if d != float("inf") else None for d in depths_mm] if depths_mm else None,
        "files": files,
        "source": lf.source,
    }
    (output / "stack.json").write_text(json.dumps(info, indent=2) + "\n")
    Console().print(
        f"wrote {len(files)} images to {output} ({stack.method}, alpha "
        f"{stack.alphas[0]:.4g}..{stack.alphas[-1]:.4g})",
        highlight=False,
    )
    Console().print(stack.method_reason, highlight=False)


@lightfield_app.command("depth")
def depth_command(
    folder: Folder,
    output: Annotated[Path, typer.Option("-o", "--output", help="Depth map (.exr).")],
    all_in_focus: Annotated[
        Path | None, typer.Option("--all-in-focus", help="Also write the all-in-focus image.")
    ] = None,
    depths: Annotated[int, typer.Option("--depths", help="Focal-stack depths.")] = 32,
    radius: Annotated[int, typer.Option("--radius", help="Focus window half-width, px.")] = 4,
    alpha_min: AlphaMin = None,
    alpha_max: AlphaMax = None,
    near: Near = None,
    far: Far = None,
    aperture: Aperture = None,
    method: Method = "auto",
    response: Response = None,
    units: Units = "px",
    focal_length_mm: FocalMM = None,
    pixel_pitch_mm: PitchMM = None,
) -> None:
    """Depth map (mm with geometry, else alpha) + confidence from a focal stack.

    Example: rig lightfield depth GRID1 -o GRID1/depth.exr --all-in-focus GRID1/aif.exr
    """
    from rich.console import Console

    from pipeline.lightfield import depth_from_focus

    if depths < 3:
        raise ConfigError(f"--depths must be >= 3 for depth from focus, got {depths}")
    lf = _load(folder, response, units, focal_length_mm, pixel_pitch_mm)
    stack = _stack(
        lf,
        n=depths,
        alpha_min=alpha_min,
        alpha_max=alpha_max,
        near=near,
        far=far,
        aperture=aperture,
        method=method,
    )
    dff = depth_from_focus(stack, radius=radius)
    quantity = "depth_mm" if dff.depth_mm is not None else "alpha"
    values = dff.depth_mm if dff.depth_mm is not None else dff.alpha
    written = _write(output, values, dff.confidence)
    if all_in_focus is not None:
        _write(all_in_focus, dff.all_in_focus, dff.confidence)
    _sidecar(
        written,
        {
            "quantity": quantity,
            "method": stack.method,
            "method_reason": stack.method_reason,
            "predicted_seconds": stack.predicted_seconds,
            "alphas": [float(a) for a in stack.alphas],
            "focus_measure": "sml",
            "radius": radius,
            "source": lf.source,
        },
    )
    Console().print(
        f"wrote {written} ({quantity}, {stack.method} stack of {len(stack)})", highlight=False
    )
    Console().print(stack.method_reason, highlight=False)


def register(app: typer.Typer, sim: typer.Typer) -> None:
    """Add ``rig lightfield`` to the CLI."""
    app.add_typer(lightfield_app, name="lightfield")

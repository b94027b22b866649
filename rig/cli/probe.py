r"""``rig probe`` and ``rig pano``: light probes from mirror-ball views, map conversions.

    rig probe unwrap SESSION -o probe.exr [--cube DIR] [--angular FILE] [--irradiance FILE]
    rig probe unwrap A.exr B.exr --azimuths 0,90 --focal-length-mm 200 \
        --sensor-width-mm 36 -o probe.exr
    rig pano convert IN OUT --to latlong|cube|angular|ball [--size N] [--layout cross-h]
    rig pano irradiance IN -o OUT [--sh FILE]

``rig probe unwrap`` takes a capture session (its merged views, ``derived/merged``, made
by the merge stage first if missing; azimuths from the journal; lens and ball from
``session.json``) or merged HDR view files with ``--azimuths``. Every EXR output carries
a ``confidence`` channel where one exists, and ``probe.exr`` gets a JSON sidecar
(``probe.json``) saying what ran.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any

import typer

from rig import jsondata
from rig.errors import ConfigError

probe_app = typer.Typer(
    help="Light probes from mirror-ball views.\n\nExample: rig probe unwrap SHOOT1 -o probe.exr",
    no_args_is_help=True,
)
pano_app = typer.Typer(
    help="Panorama maps: convert between lat-long, cube, angular and mirror ball; irradiance."
    "\n\nExample: rig pano convert probe.exr probe_angular.exr --to angular",
    no_args_is_help=True,
)

_KINDS = ("latlong", "cube", "angular", "ball")


def _parse_floats(text: str, what: str) -> list[float]:
    try:
        vals = [float(t) for t in text.replace(" ", "").split(",") if t]
    except ValueError as exc:
        raise ConfigError(f"{what}: expected comma-separated numbers, got {text!r}") from exc
    if not all(math.isfinite(v) for v in vals):
        raise ConfigError(f"{what}: numbers must be finite, got {text!r}")
    return vals


def _parse_size(text: str | None) -> tuple[int, int] | int | None:
    if text is None:
        return None
    t = text.lower().replace(" ", "")
    try:
        if "x" in t:
            w, h = (int(v) for v in t.split("x"))
            if w < 2 or h < 1:
                raise ValueError
            return (w, h)
        n = int(t)
        if n < 2:
            raise ValueError
        return n
    except ValueError as exc:
        raise ConfigError(
            f"--size: expected N or WxH with positive integers, got {text!r}"
        ) from exc


def _latlong_size(size: tuple[int, int] | int | None, default: tuple[int, int]) -> tuple[int, int]:
    if size is None:
        return default
    if isinstance(size, int):
        return (2 * size, size)
    return size


def _write(path: Path, image: Any, confidence: Any = None) -> None:
    from pipeline.io import write_image

    path.parent.mkdir(parents=True, exist_ok=True)
    exr = path.suffix.lower() in (".exr", ".tif", ".tiff")
    write_image(path, image, confidence=confidence if exr else None)


def _read(path: Path) -> Any:
    from pipeline.io import read_image

    img, meta = read_image(path)
    return img[..., :3] if img.ndim == 3 and img.shape[2] > 3 else img, meta


def _write_cube(faces: Any, target: Path, layout: str) -> list[Path]:
    """Six files in a directory (``faces``) or one layout image."""
    from pipeline.panorama import CUBE_FACE_FILES, faces_to_layout

    if layout == "faces":
        target.mkdir(parents=True, exist_ok=True)
        paths = [target / f"{name}.exr" for name in CUBE_FACE_FILES]
        for p, face in zip(paths, faces, strict=True):
            _write(p, face)
        return paths
    _write(target, faces_to_layout(faces, layout))
    return [target]


def _read_map(path: Path, kind: str | None, layout: str | None) -> tuple[Any, str]:
    """Read a map (a file, or a directory of six cube faces) and decide its kind."""
    import numpy as np

    from pipeline.panorama import CUBE_FACE_FILES
    from pipeline.panorama.conventions import guess_cube_layout

    if path.is_dir():
        faces = []
        for name in CUBE_FACE_FILES:
            hits = sorted(path.glob(f"{name}.*"))
            if not hits:
                raise ConfigError(f"{path}: cube directory lacks face {name} ({name}.exr)")
            faces.append(_read(hits[0])[0])
        return np.stack(faces), "cube"
    if not path.is_file():
        raise ConfigError(f"{path} does not exist")
    img, _ = _read(path)
    h, w = img.shape[:2]
    if kind:
        return img, kind
    if w == 2 * h:
        return img, "latlong"
    if w == h:
        raise ConfigError(
            f"{path} is square: say whether it is a mirror ball or an angular map "
            "(--from ball or --from angular)"
        )
    try:
        guess_cube_layout(h, w)
    except ConfigError as exc:
        raise ConfigError(f"{path}: cannot tell the map kind ({exc}); give --from") from exc
    return img, "cube"


def _check_kind(kind: str | None, option: str) -> None:
    if kind is not None and kind not in _KINDS:
        raise ConfigError(f"{option} {kind!r}: expected one of {', '.join(_KINDS)}")


# ----------------------------------------------------------------------------- rig probe
def _views_from_files(
    inputs: list[Path],
    azimuths: str | None,
    focal_mm: float | None,
    sensor_mm: float | None,
    centres: list[str],
) -> list[Any]:
    """ProbeView objects from view files and ``--azimuths`` (EXIF focal length as fallback)."""
    from pipeline.probe import ProbeView, SphereFit

    for p in inputs:
        if p.is_dir():
            raise ConfigError(f"{p} is a directory: give one capture session alone, or view files")
        if not p.is_file():
            raise ConfigError(f"view {p} does not exist")
    if azimuths is None:
        if len(inputs) > 1:
            raise ConfigError("give one rig azimuth per view: --azimuths 0,90")
        az = [0.0]
    else:
        az = _parse_floats(azimuths, "--azimuths")
    if len(az) != len(inputs):
        raise ConfigError(f"{len(inputs)} views but {len(az)} azimuths in --azimuths")
    if (focal_mm is None) != (sensor_mm is None) and focal_mm is None:
        raise ConfigError("--sensor-width-mm needs --focal-length-mm")
    fits: list[Any] = [None] * len(inputs)
    if centres:
        if len(centres) not in (1, len(inputs)):
            raise ConfigError(
                f"--ball takes one X,Y,R for all views or one per view ({len(inputs)})"
            )
        parsed = []
        for text in centres:
            vals = _parse_floats(text, "--ball")
            if len(vals) != 3 or vals[2] <= 0:
                raise ConfigError(f"--ball: expected X,Y,R in pixels with R > 0, got {text!r}")
            parsed.append(SphereFit(vals[0], vals[1], vals[2], source="manual"))
        fits = parsed * len(inputs) if len(parsed) == 1 else parsed
    views = []
    for k, p in enumerate(inputs):
        img, meta = _read(p)
        width = img.shape[1]
        focal_px = None
        if focal_mm is not None:
            if not focal_mm > 0:
                raise ConfigError(f"--focal-length-mm must be > 0, got {focal_mm}")
            sw = 36.0 if sensor_mm is None else sensor_mm
            if not sw > 0:
                raise ConfigError(f"--sensor-width-mm must be > 0, got {sensor_mm}")
            focal_px = focal_mm * width / sw
        else:
            f35 = _exif_float(meta, "FocalLengthIn35mmFilm")
            if f35:
                focal_px = f35 * width / 36.0
        views.append(ProbeView(img, az[k], fit=fits[k], focal_px=focal_px))
    return views


def _views_from_session(path: Path, azimuths: str | None) -> tuple[list[Any], dict[str, Any]]:
    """Merged views and azimuths of a capture session, and its lens/ball description.

    The merge stage runs first when ``derived/merged`` lacks a position.
    """
    from pipeline.probe import ProbeView
    from rig.session import Session

    if azimuths is not None:
        raise ConfigError("a session knows its azimuths (from its journal): drop --azimuths")
    session = Session(path)
    positions = list(session.brackets())
    if not positions:
        raise ConfigError(f"{path}: the session has no saved frames to unwrap")
    merged = session.dir.derived / "merged"
    if any(not (merged / f"{pos}.exr").is_file() for pos in positions):
        from rig.stages import stage_merge

        stage_merge(session)
    targets = session.targets()
    lens = dict(session.info.get("devices", {}).get("lens") or {})
    views = []
    for pos in positions:
        img, _ = _read(merged / f"{pos}.exr")
        az = float(targets.get(pos, {}).get("azimuth", 0.0))
        views.append(ProbeView(img, az, focal_px=lens.get("focal_px")))
    return views, lens


def _exif_float(meta: Any, name: str) -> float | None:
    for key, val in getattr(meta, "extra", {}).items():
        if key.split(":")[-1] == name:
            try:
                v = float(val)
            except (TypeError, ValueError):
                return None
            return v if v > 0 else None
    return None


@probe_app.command("unwrap")
def unwrap_cmd(
    inputs: Annotated[
        list[Path],
        typer.Argument(help="A capture session, or merged HDR views (one per rig azimuth)."),
    ],
    output: Annotated[Path, typer.Option("-o", "--output", help="Lat-long probe (.exr/.hdr).")],
    azimuths: Annotated[
        str | None, typer.Option("--azimuths", help="Rig azimuth of each view, degrees: 0,90.")
    ] = None,
    focal_length_mm: Annotated[
        float | None, typer.Option("--focal-length-mm", help="Lens focal length (else EXIF).")
    ] = None,
    sensor_width_mm: Annotated[
        float | None, typer.Option("--sensor-width-mm", help="Sensor width (default 36).")
    ] = None,
    distance_mm: Annotated[
        float | None,
        typer.Option("--distance-mm", help="Camera to ball centre; with --sphere-radius-mm."),
    ] = None,
    sphere_radius_mm: Annotated[
        float | None, typer.Option("--sphere-radius-mm", help="Ball radius (with --distance-mm).")
    ] = None,
    size: Annotated[
        str | None, typer.Option("--size", help="Output WxH or H (default 2048x1024).")
    ] = None,
    model: Annotated[
        str, typer.Option("--model", help="auto, orthographic or perspective.")
    ] = "auto",
    ball: Annotated[
        list[str] | None,
        typer.Option("--ball", help="Ball outline by hand, X,Y,R pixels (once, or per view)."),
    ] = None,
    reflectance: Annotated[
        str,
        typer.Option("--reflectance", help="fresnel (chrome), or a scalar such as 0.6."),
    ] = "fresnel",
    no_refine: Annotated[
        bool, typer.Option("--no-refine", help="Trust the rig azimuths as they are.")
    ] = False,
    no_match: Annotated[
        bool, typer.Option("--no-match", help="Do not match exposure and tint between views.")
    ] = False,
    cube: Annotated[
        Path | None, typer.Option("--cube", help="Also write six cube faces into DIR.")
    ] = None,
    cube_size: Annotated[
        int | None, typer.Option("--cube-size", help="Cube face size (default H / 2).")
    ] = None,
    angular: Annotated[
        Path | None, typer.Option("--angular", help="Also write an angular map.")
    ] = None,
    irradiance: Annotated[
        Path | None, typer.Option("--irradiance", help="Also write the irradiance lat-long.")
    ] = None,
) -> None:
    """Unwrap mirror-ball views into one seamless HDR lat-long (camera and tripod removed).

    Example: rig probe unwrap SHOOT1 -o probe.exr --cube cube --irradiance irr.exr (or view
    files: rig probe unwrap a.exr b.exr --azimuths 0,90 --ball 320,240,180 -o probe.exr)
    """
    from pipeline.panorama import convert, irradiance_map, sh9_coefficients
    from pipeline.probe import Reflectance, unwrap_probe

    if model not in ("auto", "orthographic", "perspective"):
        raise ConfigError(f"--model {model!r}: expected auto, orthographic or perspective")
    if (distance_mm is None) != (sphere_radius_mm is None):
        raise ConfigError("--distance-mm and --sphere-radius-mm go together")
    if reflectance == "fresnel":
        refl = Reflectance.fresnel()
    else:
        vals = _parse_floats(reflectance, "--reflectance")
        if len(vals) != 1 or not 0 < vals[0] <= 1:
            raise ConfigError(f"--reflectance: 'fresnel' or a number in (0, 1], got {reflectance}")
        refl = Reflectance.scalar(vals[0])
    out_size = _latlong_size(_parse_size(size), (2048, 1024))
    session_dir = len(inputs) == 1 and inputs[0].is_dir()
    if session_dir:
        views, lens = _views_from_session(inputs[0], azimuths)
        if focal_length_mm is not None or ball:
            raise ConfigError(
                "--focal-length-mm and --ball apply to view files; a session carries its lens"
            )
        if distance_mm is None and lens.get("distance_mm") and lens.get("sphere_radius_mm"):
            distance_mm, sphere_radius_mm = lens["distance_mm"], lens["sphere_radius_mm"]
    else:
        views = _views_from_files(inputs, azimuths, focal_length_mm, sensor_width_mm, ball or [])
    from pipeline.probe import NoSphereFound
    from rig.stages import ball_advice

    try:
        result = unwrap_probe(
            views,
            size=out_size,
            model=model,
            reflectance=refl,
            refine_rotation=not no_refine,
            match_exposure=not no_match,
            sphere_radius_mm=sphere_radius_mm,
            distance_mm=distance_mm,
        )
    except NoSphereFound as exc:
        if session_dir:  # a session's views: give them by file with the ball's outline
            from rig.session import Session
            from rig.stages import session_ball_advice

            advice = session_ball_advice(Session(inputs[0]))
        else:
            advice = "give the ball by hand: --ball X,Y,R in pixels (once, or once per view)"
        raise NoSphereFound(ball_advice(str(exc), advice)) from None
    _write(output, result.radiance, result.confidence)
    written = [str(output)]
    if cube is not None:
        faces = convert(result.radiance, "latlong", "cube", cube_size or out_size[1] // 2)
        written += [str(p) for p in _write_cube(faces, cube, "faces")]
    if angular is not None:
        _write(angular, convert(result.radiance, "latlong", "angular", out_size[1]))
        written.append(str(angular))
    report = dict(result.report)
    if irradiance is not None:
        _write(irradiance, irradiance_map(result.radiance, size=(128, 64)))
        report["sh9"] = sh9_coefficients(result.radiance).tolist()
        written.append(str(irradiance))
    report["inputs"] = [str(p) for p in inputs]
    report["outputs"] = written
    output.with_suffix(".json").write_text(jsondata.dumps(report, indent=2))
    for k, v in enumerate(result.report["views"]):  # type: ignore[union-attr]
        s = v["sphere"]
        typer.echo(
            f"view {k}: ball ({s['cx']:.2f}, {s['cy']:.2f}) r={s['radius']:.2f} px "
            f"[{s['source']}, rms {s['rms_px']:.2f} px], model {v['model']}, "
            f"azimuth {v['nominal_azimuth_deg']:g} -> {v['azimuth_deg']:.2f} deg"
        )
    typer.echo(
        f"wrote {output} ({out_size[0]}x{out_size[1]}, "
        f"{result.report['fill']['confident_fraction']:.1%} confident)"  # type: ignore[index]
    )


# ----------------------------------------------------------------------------- rig pano
@pano_app.command("convert")
def convert_cmd(
    source: Annotated[Path, typer.Argument(help="Input map (file, or a directory of faces).")],
    target: Annotated[Path, typer.Argument(help="Output file (or directory for cube faces).")],
    to: Annotated[str, typer.Option("--to", help="latlong, cube, angular or ball.")],
    src_kind: Annotated[
        str | None, typer.Option("--from", help="Input kind (guessed from the aspect).")
    ] = None,
    size: Annotated[
        str | None, typer.Option("--size", help="Lat-long H or WxH; cube face N; disc S.")
    ] = None,
    layout: Annotated[
        str | None,
        typer.Option("--layout", help="Cube output: cross-h, cross-v, strip or faces (a dir)."),
    ] = None,
    src_layout: Annotated[
        str | None, typer.Option("--from-layout", help="Cube input layout (guessed).")
    ] = None,
    filter_: Annotated[
        str, typer.Option("--filter", help="area (mip-mapped when shrinking) or bilinear.")
    ] = "area",
) -> None:
    """Convert a panorama between lat-long, cube, angular map and mirror ball.

    Example: rig pano convert probe.exr cube.exr --to cube --layout cross-h
    """
    from pipeline.panorama import CUBE_LAYOUTS, convert

    _check_kind(to, "--to")
    _check_kind(src_kind, "--from")
    if filter_ not in ("area", "bilinear"):
        raise ConfigError(f"--filter {filter_!r}: expected area or bilinear")
    if layout is not None and layout not in CUBE_LAYOUTS:
        raise ConfigError(f"--layout {layout!r}: expected one of {', '.join(CUBE_LAYOUTS)}")
    image, kind = _read_map(source, src_kind, src_layout)
    _check_display_range(target, image)
    sz = _parse_size(size)
    if sz is not None and to != "latlong" and not isinstance(sz, int):
        raise ConfigError(f"--size for a {to} map is one number (face or disc size)")
    out_layout = layout or ("cross-h" if target.suffix else "faces")
    out = convert(image, kind, to, sz, src_layout=src_layout, filter=filter_)
    if to == "cube":
        paths = _write_cube(out, target, out_layout)
        typer.echo(f"wrote {', '.join(map(str, paths))}")
        return
    _write(target, out)
    typer.echo(f"wrote {target} ({out.shape[1]}x{out.shape[0]} {to})")


def _check_display_range(target: Path, image: Any) -> None:
    """Refuse a PNG/JPEG target for a map with values above 1 (it would be clipped)."""
    import numpy as np

    from rig.cli.outputs import DISPLAY_EXTENSIONS, HDR_EXTENSIONS

    ext = target.suffix.lower()
    if ext not in DISPLAY_EXTENSIONS:
        return
    top = float(np.nanmax(image)) if np.size(image) else 0.0
    if top > 1.0:
        raise ConfigError(
            f"{target}: {ext[1:].upper()} stores display values in [0, 1] and would clip this "
            f"HDR map (max {top:.4g}); write {', '.join(HDR_EXTENSIONS)}, or tone-map it "
            "(rig tonemap)"
        )


@pano_app.command("irradiance")
def irradiance_cmd(
    source: Annotated[Path, typer.Argument(help="Environment map (any kind).")],
    output: Annotated[Path, typer.Option("-o", "--output", help="Irradiance map file.")],
    sh: Annotated[
        Path | None, typer.Option("--sh", help="Also write the 9 SH coefficients (JSON).")
    ] = None,
    src_kind: Annotated[str | None, typer.Option("--from", help="Input kind (guessed).")] = None,
    to: Annotated[str, typer.Option("--to", help="Output kind: latlong or cube.")] = "latlong",
    size: Annotated[
        str | None, typer.Option("--size", help="Lat-long H or WxH, or cube face N.")
    ] = None,
    method: Annotated[
        str,
        typer.Option(
            "--method",
            help="sh9-lights (SH9 of the ambient plus its remainder and the bright lights "
            "summed directly), sh9 (nine coefficients only: rings around a sun) or "
            "brute-force.",
        ),
    ] = "sh9-lights",
) -> None:
    """Diffuse irradiance (SH9, Ramamoorthi-Hanrahan 2001) of an environment map.

    Example: rig pano irradiance probe.exr -o irradiance.exr --sh sh9.json
    """
    from pipeline.panorama import METHODS, irradiance_map, sh9_coefficients
    from pipeline.panorama.ramamoorthi2001 import SH_ORDER

    if to not in ("latlong", "cube"):
        raise ConfigError(f"--to {to!r}: expected latlong or cube")
    if method not in METHODS:
        raise ConfigError(f"--method {method!r}: expected one of {', '.join(METHODS)}")
    _check_kind(src_kind, "--from")
    image, kind = _read_map(source, src_kind, None)
    sz = _parse_size(size)
    out_size: Any = (
        _latlong_size(sz, (128, 64)) if to == "latlong" else (sz if isinstance(sz, int) else 32)
    )
    out = irradiance_map(image, kind, out_kind=to, size=out_size, method=method)
    if to == "cube":
        _write_cube(out, output, "cross-h" if output.suffix else "faces")
    else:
        _write(output, out)
    if sh is not None:
        coeffs = sh9_coefficients(image, kind)
        sh.parent.mkdir(parents=True, exist_ok=True)
        sh.write_text(
            json.dumps(
                {
                    "method": "Ramamoorthi & Hanrahan 2001, SH9",
                    "order": list(SH_ORDER),
                    "coefficients": coeffs.tolist(),
                },
                indent=2,
            )
        )
    typer.echo(f"wrote {output}" + (f" and {sh}" if sh else ""))


def register(app: typer.Typer, sim: typer.Typer) -> None:
    """Add ``rig probe`` and ``rig pano`` to the CLI."""
    app.add_typer(probe_app, name="probe")
    app.add_typer(pano_app, name="pano")

"""Processing stages on a capture directory: merge, probe, previews.

Each stage reads what the one before wrote (``docs/design.md``, "Data flow") and can be
rerun alone; all of them write under ``SESSION/derived/`` and describe themselves in
``derived/stages.json`` (time, outputs, error against truth where known), which the
report reads.

==========  ===============================================  ==========================
stage       reads                                            writes
==========  ===============================================  ==========================
merge       frames + exposures from the journal              derived/merged/<pos>.exr
probe       merged views + azimuths from the journal         derived/probe/*.exr, .json
lightfield  merged views + grid positions from the journal   derived/lightfield/*
previews    merged views, probe                              derived/previews/*.png
==========  ===============================================  ==========================
"""

from __future__ import annotations

import json
import math
import re
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rig import jsondata
from rig.errors import DataError
from rig.session import Frame, Session, exposure_time_json, jsonable

RAW_EXTS = (".dng", ".cr2", ".cr3", ".nef", ".arw", ".raf", ".orf", ".rw2")
LDR_EXTS = (".jpg", ".jpeg", ".tif", ".tiff", ".png")


@dataclass
class StageResult:
    """One stage: what it wrote, how long it took, how close to truth it came."""

    name: str
    seconds: float
    outputs: list[Path] = field(default_factory=list)
    error: str = ""
    note: str = ""
    info: dict[str, Any] = field(default_factory=dict)

    def as_json(self, root: Path) -> dict[str, Any]:
        """JSON form with paths relative to the session."""
        return {
            "name": self.name,
            "seconds": self.seconds,
            "outputs": [str(p.relative_to(root)) for p in self.outputs],
            "error": self.error,
            "note": self.note,
            "info": self.info,
        }


def merge_bracket(
    frames: list[Frame],
    *,
    weights: str = "noise",
    align: str = "auto",
    deghost: str = "auto",
    response: Any = "auto",
) -> Any:
    """Merge one position's bracket: raw in the mosaic domain when there is raw.

    Exposure times come from the journal (the camera's exact values), not from EXIF.
    ``response`` applies to JPEG-only frames (``"auto"`` recovers it from the bracket,
    which needs two exposure times; see :func:`rig.response.session_response`).
    """
    from pipeline.io import read_codes, read_raw
    from pipeline.merge import merge, merge_raw

    times = [float(f.exposure.exposure_time) for f in frames]
    raws = [f.file(*RAW_EXTS) for f in frames]
    if all(p is not None for p in raws):
        return merge_raw(
            [read_raw(p) for p in raws], times, weights=weights, align=align, deghost=deghost
        )
    ldr = [f.file(*LDR_EXTS) for f in frames]
    if any(p is None for p in ldr):
        missing = [f"{f.position}/{f.index}" for f, p in zip(frames, ldr, strict=True) if p is None]
        raise DataError(f"no raw or image file to merge for {', '.join(missing)}")
    if isinstance(response, str) and response == "auto" and len(set(times)) < 2:
        where = frames[0].position if frames else "?"
        raise DataError(
            f"{where} has one exposure and no raw file, so its camera response cannot be "
            "recovered: pass --response srgb (the JPEG curve), or --response FILE (a curve "
            "from `rig response`), or shoot with --format raw+jpeg"
        )
    codes = [read_codes(p)[0] for p in ldr]
    return merge(codes, times, response=response, weights=weights, align=align, deghost=deghost)


def verify_frames(session: Session, frames: list[Frame] | None = None) -> None:
    """Check every frame file (or those of ``frames``) against its journal's hash.

    A damaged or truncated frame is named with the next step (``rig resume`` reshoots
    it) instead of reaching a decoder that would fail obscurely or, worse, not fail.
    """
    from rig.journal import sha256_file

    for frame in session.frames() if frames is None else frames:
        for path, digest in zip(frame.files, frame.sha256, strict=True):
            if not path.exists():
                raise DataError(
                    f"{path} is missing (the journal says it was saved); run "
                    f"`rig resume {session.root}` to shoot it again"
                )
            if sha256_file(path) != digest:
                raise DataError(
                    f"{path} does not match the sha256 its journal record vouches for "
                    f"(damaged or truncated?); run `rig resume {session.root}` to reshoot it"
                )


def stage_merge(
    session: Session,
    *,
    response: Any = "auto",
    progress: Callable[[str], None] | None = None,
) -> StageResult:
    """Merge every position's bracket to ``derived/merged/<position>.exr``.

    Beside each EXR: ``<position>.json`` (how it was merged, as data) and, for LDR
    brackets, ``<position>_response.csv`` (the response curve the merge used).

    ``response`` applies to JPEG-only frames (:func:`merge_bracket`); ``progress`` is told
    which position is being merged (``"az090 (2 of 2): 3 frames"``).
    """
    t0 = time.monotonic()
    verify_frames(session)
    out_dir = session.dir.derived / "merged"
    out_dir.mkdir(parents=True, exist_ok=True)
    outputs: list[Path] = []
    info: dict[str, Any] = {}
    brackets = session.brackets()
    for k, (position, frames) in enumerate(brackets.items(), 1):
        if progress is not None:
            n = len(frames)
            progress(f"{position} ({k} of {len(brackets)}): {n} frame{'s' if n != 1 else ''}")
        info[position] = merge_position(position, frames, out_dir, response=response)
        outputs.append(out_dir / f"{position}.exr")
    return StageResult("merge", time.monotonic() - t0, outputs, info=info)


def merge_position(
    position: str, frames: list[Frame], out_dir: Path, *, response: Any = "auto"
) -> dict[str, Any]:
    """Merge one position's bracket to ``out_dir/<position>.exr`` (and its ``.json``).

    The serial stage and the task graph (:mod:`rig.process`) both merge through here.
    """
    from pipeline.io import ImageMeta, write_image
    from pipeline.merge import SATURATED

    result = merge_bracket(frames, response=response)
    path = out_dir / f"{position}.exr"
    chroma = result.info.get("chromaticities")
    write_image(path, result.radiance, confidence=result.confidence,
                meta=ImageMeta(chromaticities=chroma) if chroma else None)  # fmt: skip
    times = [exposure_time_json(f.exposure.exposure_time) for f in frames]
    record = merge_record(result.info, out_dir / f"{position}_response.csv")
    record["times"] = times
    _write_json(out_dir / f"{position}.json", record)
    return {
        "frames": len(frames),
        "times": times,
        "saturated_px": result.count(SATURATED),
        "method": result.info.get("method", ""),
        "response": result.info.get("response", ""),
    }


def merge_record(info: Mapping[str, Any], curve_csv: Path) -> dict[str, Any]:
    """A merge's ``info`` as JSON data; its response curve goes to ``curve_csv``.

    The curve is written in the CSV layout of :func:`pipeline.response.save_response`
    and referred to by file name, with its method and fit summary.
    """
    from pipeline.response import save_response

    record = {k: v for k, v in info.items() if k != "curve"}
    curve = info.get("curve")
    if curve is not None:
        save_response(curve_csv, curve)
        record["curve"] = {
            "file": curve_csv.name,
            "method": curve.method,
            "code_max": curve.code_max,
            "channels": curve.channels,
            "info": curve.info,
        }
    return jsonable(record)


def _write_json(path: Path, data: Any) -> None:
    """JSON data (no NaN, no repr strings) to a temporary name, renamed into place."""
    import os

    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(jsonable(data), indent=2, allow_nan=False) + "\n")
    os.replace(tmp, path)


def _json_default(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return str(v)


#: the hint the probe stage's "no mirror ball found" error ends with, where it names flags
_BALL_HINT = "; give the ball by hand"


def ball_advice(message: str, advice: str) -> str:
    """A "no mirror ball found" message with the pipeline's generic hint replaced.

    The pipeline cannot know which command the user ran; ``advice`` says what to do in
    that command's own flags.
    """
    head, sep, _ = message.partition(_BALL_HINT)
    return f"{head}; {advice}" if sep else f"{message}; {advice}"


def session_ball_advice(session: Session) -> str:
    """What to do when the ball of a session's view is not found."""
    merged = session.dir.derived / "merged"
    targets = session.targets()
    positions = list(session.brackets())
    views = " ".join(str(merged / f"{p}.exr") for p in positions)
    az = ",".join(f"{float(targets.get(p, {}).get('azimuth', 0.0)):g}" for p in positions)
    return (
        "check the ball is in the frame (rig camera frame-check --probe), or unwrap the "
        f"merged views with its outline by hand: rig probe unwrap {views} --azimuths {az} "
        "--ball X,Y,R -o probe.exr (X,Y,R in pixels, once or once per view)"
    )


def stage_probe(
    session: Session,
    *,
    lens: Mapping[str, float] | None = None,
    size: tuple[int, int] = (1024, 512),
    truth_env: Any = None,
) -> StageResult:
    """Unwrap and fill the merged views into a lat-long probe, cube, angular, irradiance."""
    t0 = time.monotonic()
    lens = probe_lens(session, lens)
    views = [probe_view(session, position, lens) for position in session.brackets()]
    result = unwrap_session_probe(session, views, lens, size=size)
    outputs, error, sh9 = write_probe(
        session.dir.derived / "probe", result, size=size, truth_env=truth_env
    )
    return StageResult(
        "probe",
        time.monotonic() - t0,
        outputs,
        error=error,
        info={"views": len(views), "sh9": sh9},
    )


def probe_lens(session: Session, lens: Mapping[str, float] | None = None) -> dict[str, float]:
    """The lens facts the probe needs: given, else the session's recorded ones.

    A simulated session that recorded none takes its truth folder's
    (:func:`rig.truth.session_lens`).
    """
    from rig.truth import session_lens

    return dict(lens or session_lens(session))


def probe_view(session: Session, position: str, lens: Mapping[str, float], fit: Any = None) -> Any:
    """One merged view as a :class:`pipeline.probe.ProbeView` (azimuth from the journal)."""
    from pipeline.io import read_image
    from pipeline.probe import ProbeView

    image, _ = read_image(session.dir.derived / "merged" / f"{position}.exr")
    azimuth = float(session.targets().get(position, {}).get("azimuth", 0.0))
    return ProbeView(image[..., :3], azimuth, fit=fit, focal_px=lens.get("focal_px"))


def unwrap_session_probe(
    session: Session, views: list[Any], lens: Mapping[str, float], *, size: tuple[int, int]
) -> Any:
    """:func:`pipeline.probe.unwrap_probe` of a session's views with its lens facts."""
    from pipeline.probe import NoSphereFound, unwrap_probe

    if not views:
        raise DataError(f"{session.root} has no merged views to unwrap")
    try:
        return unwrap_probe(
            views,
            size=size,
            sphere_radius_mm=lens.get("sphere_radius_mm"),
            distance_mm=lens.get("distance_mm"),
        )
    except NoSphereFound as exc:
        raise NoSphereFound(ball_advice(str(exc), session_ball_advice(session))) from None


def write_probe(
    out: Path, result: Any, *, size: tuple[int, int], truth_env: Any = None
) -> tuple[list[Path], str, list[list[float]]]:
    """Write the probe's lat-long, cube cross, angular map, irradiance and ``probe.json``.

    Returns the paths written, the error against truth (empty when unknown) and SH9.
    """
    from pipeline.io import write_image
    from pipeline.panorama import convert, irradiance_map, sh9_coefficients

    out.mkdir(parents=True, exist_ok=True)
    latlong = result.radiance
    paths = {
        "latlong": out / "latlong.exr",
        "cube": out / "cube_cross.exr",
        "angular": out / "angular.exr",
        "irradiance": out / "irradiance.exr",
    }
    write_image(paths["latlong"], latlong, confidence=result.confidence)
    write_image(paths["cube"], convert(latlong, "latlong", "cube", size[1] // 2, layout="cross-h"))
    write_image(paths["angular"], convert(latlong, "latlong", "angular", size[1]))
    write_image(paths["irradiance"], irradiance_map(latlong, size=(128, 64)))
    sh9 = np.asarray(sh9_coefficients(latlong))
    report = dict(result.report)
    report["sh9"] = sh9.tolist()
    error = ""
    if truth_env is not None:
        truth = np.asarray(truth_env.latlong(size[0], size[1]), np.float64)
        err = probe_error(latlong, truth, result.confidence)
        report["truth_error"] = err
        error = (
            f"median |log2| {err['median_stops']:.3f} stops, p95 {err['p95_stops']:.2f} "
            f"(after one gain)"
        )
    (out / "probe.json").write_text(jsondata.dumps(report, indent=2) + "\n")
    return [*paths.values(), out / "probe.json"], error, sh9.tolist()


def probe_error(latlong: np.ndarray, truth: np.ndarray, confidence: np.ndarray) -> dict[str, float]:
    """Luminance error in stops against truth after one global gain (camera vs scene units)."""
    lum_e = np.asarray(latlong, np.float64)[..., :3].mean(axis=-1)
    lum_t = truth[..., :3].mean(axis=-1)
    ok = (lum_e > 0) & (lum_t > 0) & (np.asarray(confidence) > 0)
    if ok.sum() < 16:
        return {"median_stops": math.nan, "p95_stops": math.nan, "coverage": 0.0}
    ratio = np.log2(lum_e[ok] / lum_t[ok])
    ratio -= np.median(ratio)
    a = np.abs(ratio)
    return {
        "median_stops": float(np.median(a)),
        "p95_stops": float(np.percentile(a, 95)),
        "coverage": float(ok.mean()),
    }


_GRID = re.compile(r"^r(\d+)c(\d+)$")


def session_lightfield(
    session: Session, *, lens: Mapping[str, float] | None = None, response: Any = "auto"
) -> Any:
    """The merged views of a grid session as a :class:`pipeline.lightfield.LightField`.

    Positions come from the journal's move targets: gantry ``(x, y)`` in mm with ``y``
    up become ``(u, v) = (x, -y)`` (the container's image-axis convention). Brackets are
    merged first when ``derived/merged`` does not hold them yet.
    """
    from pipeline.io import read_image
    from pipeline.lightfield import CameraGeometry, from_array

    merged = session.dir.derived / "merged"
    brackets = session.brackets()
    if any(not (merged / f"{p}.exr").exists() for p in brackets):
        stage_merge(session, response=response)
    cells = {}
    for pos in brackets:
        m = _GRID.match(pos)
        if not m:
            raise DataError(f"{session.root}: position {pos!r} is not a grid cell rNNcNN")
        cells[(int(m.group(1)), int(m.group(2)))] = pos
    rows = 1 + max(r for r, _ in cells)
    cols = 1 + max(c for _, c in cells)
    if len(cells) != rows * cols:
        raise DataError(
            f"{session.root}: the grid is incomplete ({len(cells)} of {rows}x{cols} positions "
            "saved); run `rig resume` first"
        )
    targets = session.targets()
    first, _ = read_image(merged / f"{cells[(0, 0)]}.exr")
    views = np.empty((rows, cols, *first.shape[:2], 3), np.float32)
    positions = np.empty((rows, cols, 2), np.float64)
    for (r, c), pos in cells.items():
        img, _ = read_image(merged / f"{pos}.exr")
        views[r, c] = img[..., :3]
        t = targets.get(pos, {})
        positions[r, c] = (float(t.get("x", 0.0)), -float(t.get("y", 0.0)))
    from rig.truth import session_lens

    lens = dict(lens or session_lens(session))
    geometry = None
    if lens.get("focal_length_mm") and lens.get("sensor_width_mm"):
        geometry = CameraGeometry.from_sensor(
            focal_length_mm=lens["focal_length_mm"],
            sensor_width_mm=lens["sensor_width_mm"],
            width_px=views.shape[3],
        )
    return from_array(views, positions, units="mm", geometry=geometry)


#: depths refocused per light-field task; the serial stage uses the same chunks, so a
#: task graph on any number of workers writes the same bits
DEPTH_CHUNK = 4


def stage_lightfield(
    session: Session, *, lens: Mapping[str, float] | None = None, depths: int = 16
) -> StageResult:
    """Focal stack, all-in-focus image, depth map and two refocused images of a grid.

    The stack is refocused :data:`DEPTH_CHUNK` depths at a time (the task graph's split)
    and kept in ``derived/lightfield/stack/``.
    """
    t0 = time.monotonic()
    lf = session_lightfield(session, lens=lens)
    alphas, choice = lightfield_depths(lf, depths)
    out = session.dir.derived / "lightfield"
    for chunk in depth_chunks(len(alphas)):
        write_focal_chunk(out, lf, alphas, choice["method"], chunk)
    outputs, info = write_lightfield(out, lf, read_focal_stack(out, lf, alphas, choice))
    return StageResult(
        "lightfield",
        time.monotonic() - t0,
        outputs,
        note=f"{info['method']}, {len(info['alphas'])} depths ({info['method_reason']})",
        info=info,
    )


def lightfield_depths(lf: Any, depths: int) -> tuple[list[float], dict[str, Any]]:
    """The alphas of the focal stack (range estimated from the views) and its method.

    As :func:`pipeline.lightfield.focal_stack` with ``n=depths`` chooses them, decided
    once for the whole stack (by the cost model, for the whole job) so that every chunk
    refocuses the same way. The method comes as ``{"method", "reason",
    "predicted_seconds"}``.
    """
    from pipeline.lightfield import choose_method, estimate_alpha_range
    from pipeline.lightfield._geometry import plan_views

    lo, hi = estimate_alpha_range(lf)
    alphas = np.linspace(min(lo, hi), max(lo, hi), int(depths))
    plan = plan_views(lf.offsets, lf.aperture_weights(None), alphas)
    choice = choose_method(plan, lf.image_shape)
    return [float(a) for a in alphas], {
        "method": choice.method,
        "reason": choice.reason,
        "predicted_seconds": choice.predicted_seconds,
    }


def depth_chunks(n: int, size: int = DEPTH_CHUNK) -> list[range]:
    """Indices of the focal stack, :data:`DEPTH_CHUNK` at a time."""
    return [range(i, min(i + size, n)) for i in range(0, n, size)]


def write_focal_chunk(
    out: Path, lf: Any, alphas: list[float], method: str, chunk: range
) -> list[Path]:
    """Refocus depths ``chunk`` of the stack to ``out/stack/<k>.exr`` (with confidence)."""
    from pipeline.io import write_image
    from pipeline.lightfield import focal_stack

    part = focal_stack(lf, alphas=[alphas[k] for k in chunk], method=method)
    paths = []
    for i, k in enumerate(chunk):
        path = out / "stack" / f"{k:02d}.exr"
        write_image(path, part.images[i], confidence=part.confidence[i])
        paths.append(path)
    return paths


def read_focal_stack(out: Path, lf: Any, alphas: list[float], choice: Mapping[str, Any]) -> Any:
    """The focal stack the chunks wrote, as a :class:`pipeline.lightfield.FocalStack`."""
    from pipeline.io import read_image
    from pipeline.lightfield import FocalStack

    planes = [read_image(out / "stack" / f"{k:02d}.exr")[0] for k in range(len(alphas))]
    a = np.asarray(alphas, np.float64)
    return FocalStack(
        images=np.stack([p[..., :3] for p in planes]),
        alphas=a,
        depths_mm=lf.depth_for_alpha(a),
        confidence=np.stack([p[..., 3] for p in planes]),
        method=choice["method"],
        weights=lf.aperture_weights(None),
        method_reason=choice.get("reason", ""),
        predicted_seconds=choice.get("predicted_seconds"),
    )


def write_lightfield(out: Path, lf: Any, stack: Any) -> tuple[list[Path], dict[str, Any]]:
    """Depth from focus of ``stack``; write refocused, all-in-focus, depth, lightfield.json."""
    from pipeline.io import write_image
    from pipeline.lightfield import depth_from_focus

    dff = depth_from_focus(stack)
    out.mkdir(parents=True, exist_ok=True)
    outputs = []
    near, far = int(np.argmax(stack.alphas)), int(np.argmin(stack.alphas))
    for name, k in (("refocus_near", near), ("refocus_far", far)):
        path = out / f"{name}.exr"
        write_image(path, stack.images[k])
        outputs.append(path)
    write_image(out / "all_in_focus.exr", dff.all_in_focus)
    depth = dff.depth_mm if dff.depth_mm is not None else dff.alpha
    write_image(out / "depth.exr", depth.astype(np.float32), confidence=dff.confidence)
    outputs += [out / "all_in_focus.exr", out / "depth.exr"]
    info = {
        "grid": list(lf.views.shape[:2]),
        "method": stack.method,
        "method_reason": stack.method_reason,
        "predicted_seconds": stack.predicted_seconds,
        "alphas": [float(a) for a in stack.alphas],
        "depth_units": "mm" if dff.depth_mm is not None else "alpha (px per mm)",
    }
    (out / "lightfield.json").write_text(jsondata.dumps(info, indent=2) + "\n")
    return outputs, info


def path_to_white(display: np.ndarray) -> np.ndarray:
    """Display colours brighter than white move toward white, as a camera's JPEG does.

    A tone-mapped pixel whose brightest channel exceeds 1 (a sun's core, a specular
    glint) would otherwise be clipped channel by channel and show a false colour (the
    magenta of a core whose green is clipped). It is blended toward white by
    ``s = (m - 1) / m`` for a brightest channel ``m > 1``: 0 at white, approaching 1
    far above it; colours at or below white are untouched.
    """
    d = np.asarray(display, np.float32)
    m = d.max(axis=-1, keepdims=True)
    s = np.clip((m - 1.0) / np.maximum(m, 1e-12), 0.0, 1.0)
    return np.clip(d, 0.0, 1.0) * (1.0 - s) + s


def preview_display(image: np.ndarray, method: str = "reinhard-global") -> np.ndarray:
    """Tone-map an HDR image for a preview, with :func:`path_to_white` on its highlights.

    A global operator maps luminance and keeps colour ratios (Reinhard et al. 2002,
    ``C_d = C L_d / L``); the tone-mapped luminance is taken from the operator on the
    luminance alone, so the channels above display white are known before any clip.
    Other operators are used as they are.
    """
    from pipeline.tonemap import tonemap
    from pipeline.tonemap.common import luminance, srgb_encode

    rgb = np.ascontiguousarray(image[..., :3], np.float32)
    if method != "reinhard-global":
        return tonemap(rgb, method=method)
    rgb = np.nan_to_num(np.maximum(rgb, 0.0), posinf=0.0)
    lum = luminance(rgb)
    grey = np.repeat(lum[..., None], 3, axis=-1)
    lum_d = tonemap(grey, method=method, gamma=1.0)[..., 1]  # display-linear, before sRGB
    ratio = np.where(lum > 0, lum_d / np.maximum(lum, 1e-30), 0.0).astype(np.float32)
    return srgb_encode(path_to_white(rgb * ratio[..., None]))


def stage_previews(session: Session, *, method: str = "reinhard-global") -> StageResult:
    """Tone-mapped PNG previews of every merged view and of the probe.

    Colours brighter than display white go to white (:func:`path_to_white`), so a
    saturated sun shows white, not magenta.
    """
    t0 = time.monotonic()
    out = session.dir.derived / "previews"
    outputs = []
    for src in preview_sources(session):
        if src.exists():
            outputs += write_preview(src, out, method=method)
    return StageResult("previews", time.monotonic() - t0, outputs, note=f"tone map: {method}")


def preview_sources(session: Session) -> list[Path]:
    """The HDR images that get a preview (whether or not they exist yet)."""
    derived = session.dir.derived
    sources = sorted((derived / "merged").glob("*.exr"))
    probe = derived / "probe"
    sources += [probe / n for n in ("latlong.exr", "irradiance.exr")]
    lfdir = derived / "lightfield"
    sources += [lfdir / n for n in ("refocus_near.exr", "refocus_far.exr", "all_in_focus.exr")]
    return sources


def write_preview(
    src: Path, out: Path, *, method: str = "reinhard-global", lfdir: Path | None = None
) -> list[Path]:
    """Tone-map ``src`` to ``out/<folder>_<stem>.png`` (and the probe's cube cross).

    A light-field image's preview is also written beside it (``lfdir``, default its own
    folder), where the report shows it from.
    """
    from pipeline.io import read_image, write_image
    from pipeline.panorama import convert
    from pipeline.tonemap import to_srgb8

    out.mkdir(parents=True, exist_ok=True)
    image, _ = read_image(src)
    display = preview_display(image, method)
    png = out / f"{src.parent.name}_{src.stem}.png"
    write_image(png, to_srgb8(display))
    outputs = [png]
    if src.parent.name == "lightfield":  # the report shows light-field previews from there
        write_image((lfdir or src.parent) / f"{src.stem}.png", to_srgb8(display))
    if src.name == "latlong.exr":
        # the cube cross from the displayed lat-long: the panorama's exposure
        # (tone-mapping the cross itself would meter its empty corners)
        cross = convert(display, "latlong", "cube", display.shape[0] // 2, layout="cross-h")
        png = out / "probe_cube_cross.png"
        write_image(png, to_srgb8(np.clip(cross, 0.0, 1.0)))
        outputs.append(png)
        # the angular map likewise (its black corners would brighten it otherwise)
        angular = convert(display, "latlong", "angular", display.shape[0])
        png = out / "probe_angular.png"
        write_image(png, to_srgb8(np.clip(angular, 0.0, 1.0)))
        outputs.append(png)
    return outputs


def run_stages(
    session_path: Path,
    *,
    context: Mapping[str, Any] | None = None,
    on_stage: Callable[[StageResult], None] | None = None,
    on_start: Callable[[str, str], None] | None = None,
    on_step: Callable[[str, str], None] | None = None,
) -> list[StageResult]:
    """Run every stage that applies to the session's plan; write ``derived/stages.json``.

    ``on_start(stage, what)`` is called before each stage, ``on_step(stage, what)`` as a
    stage moves on (a position), ``on_stage(result)`` after it. When a stage fails, the
    stages that do not need its output still run, the failure is recorded in
    ``stages.json`` (``info["failed"]``) and the report is written showing it; then the
    stage's error is raised.
    """
    session = Session(session_path)
    context = dict(context or {})
    plan = session.plan.get("name")
    results: list[StageResult] = []
    failure: BaseException | None = None

    def done(r: StageResult) -> None:
        results.append(r)
        if on_stage is not None:
            on_stage(r)

    def run(name: str, what: str, fn: Callable[[], StageResult]) -> bool:
        nonlocal failure
        if on_start is not None:
            on_start(name, what)
        t0 = time.monotonic()
        try:
            done(fn())
        except Exception as exc:  # recorded and shown in the report, raised at the end
            failure = failure or exc
            done(StageResult(name, time.monotonic() - t0, error=f"failed: {exc}",
                             info={"failed": True, "error_type": type(exc).__name__}))  # fmt: skip
            return False
        return True

    def step(name: str) -> Callable[[str], None] | None:
        return None if on_step is None else (lambda what: on_step(name, what))

    brackets = session.brackets()
    merged = run(
        "merge",
        f"merging {len(brackets)} bracket{'s' if len(brackets) != 1 else ''}",
        lambda: stage_merge(
            session, response=context.get("response", "auto"), progress=step("merge")
        ),
    )
    probed = False
    if merged and plan == "probe":
        truth = (context.get("truth") or {}).get("environment")
        probed = run(
            "probe",
            f"unwrapping {len(brackets)} mirror-ball views into a lat-long, cube, angular "
            "and irradiance maps",
            lambda: stage_probe(session, lens=context.get("lens"), truth_env=truth),
        )
    elif merged and plan == "lightfield":
        run(
            "lightfield",
            f"focal stack, depth and refocus of {len(brackets)} views",
            lambda: stage_lightfield(session, lens=context.get("lens")),
        )
    if merged:
        run("previews", "tone-mapping previews", lambda: stage_previews(session))
    if probed:
        from rig.viewer.page import stage_viewer

        run("viewer", "writing the WebGL viewer of the probe", lambda: stage_viewer(session.root))
    _write_stages(session, results)
    run("report", "writing the report", lambda: stage_report(session))
    _write_stages(session, results)
    if failure is not None:
        raise failure
    return results


def stage_report(session: Session) -> StageResult:
    """The self-contained HTML report (``derived/report.html``)."""
    from rig.report import build_report

    t0 = time.monotonic()
    path = build_report(session.root)
    return StageResult("report", time.monotonic() - t0, [path])


def _write_stages(session: Session, results: list[StageResult]) -> None:
    _write_json(session.dir.derived / "stages.json", [r.as_json(session.root) for r in results])

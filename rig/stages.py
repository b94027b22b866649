"""Processing stages on a capture directory: merge, probe, previews.

Each stage reads what the one before wrote (DESIGN.md data flow) and can be rerun
alone; all of them write under ``SESSION/derived/`` and describe themselves in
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
    frames: list[Frame], *, weights: str = "noise", align: str = "auto", deghost: str = "auto"
) -> Any:
    """Merge one position's bracket: raw in the mosaic domain when there is raw.

    Exposure times come from the journal (the camera's exact values), not from EXIF.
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
    codes = [read_codes(p)[0] for p in ldr]
    return merge(codes, times, response="auto", weights=weights, align=align, deghost=deghost)


def verify_frames(session: Session) -> None:
    """Check every frame file against the hash its journal record vouches for.

    A damaged or truncated frame is named with the next step (``rig resume`` reshoots
    it) instead of reaching a decoder that would fail obscurely or, worse, not fail.
    """
    from rig.journal import sha256_file

    for frame in session.frames():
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


def stage_merge(session: Session) -> StageResult:
    """Merge every position's bracket to ``derived/merged/<position>.exr``.

    Beside each EXR: ``<position>.json`` (how it was merged, as data) and, for LDR
    brackets, ``<position>_response.csv`` (the response curve the merge used).
    """
    from pipeline.io import ImageMeta, write_image
    from pipeline.merge import SATURATED

    t0 = time.monotonic()
    verify_frames(session)
    out_dir = session.dir.derived / "merged"
    out_dir.mkdir(parents=True, exist_ok=True)
    outputs: list[Path] = []
    info: dict[str, Any] = {}
    for position, frames in session.brackets().items():
        result = merge_bracket(frames)
        path = out_dir / f"{position}.exr"
        chroma = result.info.get("chromaticities")
        write_image(path, result.radiance, confidence=result.confidence,
                    meta=ImageMeta(chromaticities=chroma) if chroma else None)  # fmt: skip
        outputs.append(path)
        times = [exposure_time_json(f.exposure.exposure_time) for f in frames]
        info[position] = {
            "frames": len(frames),
            "times": times,
            "saturated_px": result.count(SATURATED),
            "response": result.info.get("response", ""),
        }
        record = merge_record(result.info, out_dir / f"{position}_response.csv")
        record["times"] = times
        _write_json(out_dir / f"{position}.json", record)
    return StageResult("merge", time.monotonic() - t0, outputs, info=info)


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


def stage_probe(
    session: Session,
    *,
    lens: Mapping[str, float] | None = None,
    size: tuple[int, int] = (1024, 512),
    truth_env: Any = None,
) -> StageResult:
    """Unwrap and fill the merged views into a lat-long probe, cube, angular, irradiance."""
    from pipeline.io import read_image, write_image
    from pipeline.panorama import convert, irradiance_map, sh9_coefficients
    from pipeline.probe import ProbeView, unwrap_probe

    t0 = time.monotonic()
    merged = session.dir.derived / "merged"
    lens = dict(lens or session.info.get("devices", {}).get("lens") or {})
    targets = session.targets()
    views = []
    for position in session.brackets():
        image, _ = read_image(merged / f"{position}.exr")
        azimuth = float(targets.get(position, {}).get("azimuth", 0.0))
        views.append(ProbeView(image[..., :3], azimuth, focal_px=lens.get("focal_px")))
    if not views:
        raise DataError(f"{session.root} has no merged views to unwrap")
    result = unwrap_probe(
        views,
        size=size,
        sphere_radius_mm=lens.get("sphere_radius_mm"),
        distance_mm=lens.get("distance_mm"),
    )
    out = session.dir.derived / "probe"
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
    (out / "probe.json").write_text(json.dumps(report, indent=2, default=_json_default) + "\n")
    return StageResult(
        "probe",
        time.monotonic() - t0,
        [*paths.values(), out / "probe.json"],
        error=error,
        info={"views": len(views), "sh9": sh9.tolist()},
    )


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


def session_lightfield(session: Session, *, lens: Mapping[str, float] | None = None) -> Any:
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
        stage_merge(session)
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
    lens = dict(lens or session.info.get("devices", {}).get("lens") or {})
    geometry = None
    if lens.get("focal_length_mm") and lens.get("sensor_width_mm"):
        geometry = CameraGeometry.from_sensor(
            focal_length_mm=lens["focal_length_mm"],
            sensor_width_mm=lens["sensor_width_mm"],
            width_px=views.shape[3],
        )
    return from_array(views, positions, units="mm", geometry=geometry)


def stage_lightfield(
    session: Session, *, lens: Mapping[str, float] | None = None, depths: int = 16
) -> StageResult:
    """Focal stack, all-in-focus image, depth map and two refocused images of a grid."""
    from pipeline.io import write_image
    from pipeline.lightfield import depth_from_focus, focal_stack

    t0 = time.monotonic()
    lf = session_lightfield(session, lens=lens)
    stack = focal_stack(lf, n=depths)
    dff = depth_from_focus(stack)
    out = session.dir.derived / "lightfield"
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
        "alphas": [float(a) for a in stack.alphas],
        "depth_units": "mm" if dff.depth_mm is not None else "alpha (px per mm)",
    }
    (out / "lightfield.json").write_text(json.dumps(info, indent=2) + "\n")
    return StageResult(
        "lightfield",
        time.monotonic() - t0,
        outputs,
        note=f"{stack.method}, {len(stack.alphas)} depths",
        info=info,
    )


def stage_previews(session: Session, *, method: str = "reinhard-global") -> StageResult:
    """Tone-mapped PNG previews of every merged view and of the probe."""
    from pipeline.io import read_image, write_image
    from pipeline.tonemap import to_srgb8, tonemap

    t0 = time.monotonic()
    out = session.dir.derived / "previews"
    out.mkdir(parents=True, exist_ok=True)
    from pipeline.panorama import convert

    sources = sorted((session.dir.derived / "merged").glob("*.exr"))
    probe = session.dir.derived / "probe"
    sources += [probe / n for n in ("latlong.exr", "angular.exr", "irradiance.exr")]
    lfdir = session.dir.derived / "lightfield"
    sources += [lfdir / n for n in ("refocus_near.exr", "refocus_far.exr", "all_in_focus.exr")]
    outputs = []
    for src in sources:
        if not src.exists():
            continue
        image, _ = read_image(src)
        display = tonemap(image[..., :3], method=method)
        png = out / f"{src.parent.name}_{src.stem}.png"
        write_image(png, to_srgb8(display))
        outputs.append(png)
        if src.parent == lfdir:  # the report shows light-field previews from there
            write_image(lfdir / f"{src.stem}.png", to_srgb8(display))
        if src.name == "latlong.exr":
            # the cube cross from the displayed lat-long: the panorama's exposure
            # (tone-mapping the cross itself would meter its empty corners)
            cross = convert(display, "latlong", "cube", display.shape[0] // 2, layout="cross-h")
            png = out / "probe_cube_cross.png"
            write_image(png, to_srgb8(np.clip(cross, 0.0, 1.0)))
            outputs.append(png)
    return StageResult("previews", time.monotonic() - t0, outputs, note=f"tone map: {method}")


def run_stages(
    session_path: Path,
    *,
    context: Mapping[str, Any] | None = None,
    on_stage: Callable[[StageResult], None] | None = None,
) -> list[StageResult]:
    """Run every stage that applies to the session's plan; write ``derived/stages.json``."""
    session = Session(session_path)
    context = dict(context or {})
    plan = session.plan.get("name")
    results: list[StageResult] = []

    def done(r: StageResult) -> None:
        results.append(r)
        if on_stage is not None:
            on_stage(r)

    done(stage_merge(session))
    if plan == "probe":
        truth = (context.get("truth") or {}).get("environment")
        done(stage_probe(session, lens=context.get("lens"), truth_env=truth))
    elif plan == "lightfield":
        done(stage_lightfield(session, lens=context.get("lens")))
    done(stage_previews(session))
    _write_stages(session, results)
    done(stage_report(session))
    _write_stages(session, results)
    return results


def stage_report(session: Session) -> StageResult:
    """The self-contained HTML report (``derived/report.html``)."""
    from rig.report import build_report

    t0 = time.monotonic()
    path = build_report(session.root)
    return StageResult("report", time.monotonic() - t0, [path])


def _write_stages(session: Session, results: list[StageResult]) -> None:
    _write_json(session.dir.derived / "stages.json", [r.as_json(session.root) for r in results])

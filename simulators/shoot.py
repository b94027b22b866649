"""One call to shoot a simulated bracket, with its ground truth (no PTP involved).

For pipeline tests and benchmarks::

    from simulators.scenes import SkyEnvironment
    from simulators.shoot import shoot_bracket
    b = shoot_bracket(SkyEnvironment(), [1/1000, 1/250, 1/60], width=192, height=128)
    b.frames[0].dng, b.frames[0].jpeg, b.frames[0].raw, b.frames[0].settings
    b.truth.radiance      # camera RGB: mean raw DN above black = radiance * t * b.truth.gain

Each frame ``k`` draws its noise from ``(seed, k)``: the same call returns the same
bytes. With ``out_dir`` the frames and their truth are written in the layout of
:mod:`simulators.truth`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rig.errors import ConfigError
from simulators.frames import ExposureSettings
from simulators.optics import PinholeCamera
from simulators.scenes.base import Render, Scene
from simulators.sensor import Sensor, SensorModel, check_settings, frame_rng
from simulators.truth import to_jsonable
from simulators.world import RigPose

FORMATS = ("dng", "jpeg", "tiff")
EXTENSIONS = {"dng": "dng", "jpeg": "jpg", "tiff": "tif"}


@dataclasses.dataclass
class Frame:
    """One shot of a bracket.

    Attributes
    ----------
    index : int
        Shot number (seeds the noise).
    settings : ExposureSettings
        Exposure used.
    raw : ndarray, (H, W) uint16
        The mosaic the sensor produced (what the DNG holds).
    dng, jpeg, tiff : bytes or None
        Encoded files, for the requested formats.
    rgb8 : ndarray, (H, W, 3) uint8 or None
        The developed image before JPEG compression (when ``jpeg`` or ``tiff`` was asked).
    truth : dict
        The per-frame truth record (``<stem>.truth.json`` content).
    render : Render
        The render this frame was exposed from.
    """

    index: int
    settings: ExposureSettings
    raw: np.ndarray
    dng: bytes | None
    jpeg: bytes | None
    tiff: bytes | None
    rgb8: np.ndarray | None
    truth: dict[str, Any]
    render: Render


@dataclasses.dataclass
class BracketTruth:
    """What a perfect pipeline would recover from the bracket.

    Attributes
    ----------
    radiance : ndarray, (H, W, 3) float32
        Camera-RGB radiance of frame 0's render; below clipping the mean raw signal
        above black of frame ``k`` is ``radiance * t_k * gain`` (per CFA channel).
    scene_radiance : ndarray, (H, W, 3) float32
        Scene-linear sRGB radiance; the JPEG's linear value (before the response curve,
        1 = raw clip) is ``scene_radiance * t_k * gain / clip_dn``.
    response : ndarray, (256, 3) float64
        Relative linear exposure per JPEG code value (:func:`simulators.sensor.response_curve`).
    depth : ndarray or None
        (H, W) float32 depth in mm (0 = at infinity).
    gain : float
        ``G``: raw DN per (camera radiance unit x second) at the bracket's f-number, ISO.
    clip_dn : int
        ``white_level - black_level``.
    camera_from_scene : ndarray, (3, 3)
        Scene sRGB -> camera RGB matrix (``radiance = scene_radiance @ M.T``).
    extra : dict
        The scene's truth (JSON-ready) plus the per-pixel ``layers`` dict.
    per_frame : list of Render
        One render per frame for per-frame scenes (Moving, Shake), else ``[render]``.
    """

    radiance: np.ndarray
    scene_radiance: np.ndarray
    response: np.ndarray
    depth: np.ndarray | None
    gain: float
    clip_dn: int
    camera_from_scene: np.ndarray
    extra: dict[str, Any]
    per_frame: list[Render]


@dataclasses.dataclass
class Bracket:
    """The frames of a bracket and the truth behind them."""

    frames: list[Frame]
    truth: BracketTruth
    sensor: Sensor
    camera: PinholeCamera
    out_dir: Path | None = None


def default_camera(scene: Scene, width: int, height: int) -> PinholeCamera:
    """The camera a scene is best seen with (its ``default_camera`` if it has one)."""
    maker = getattr(scene, "default_camera", None)
    if callable(maker):
        return maker(width, height)
    return PinholeCamera(width, height)


def sensor_truth(sensor: Sensor, iso: float) -> dict[str, Any]:
    """JSON-ready sensor parameters."""
    m = sensor.model
    return {
        "make": m.make,
        "model": m.model,
        "black_level": m.black_level,
        "white_level": m.white_level,
        "cfa": m.cfa,
        "color_matrix": m.color_matrix,
        "as_shot_neutral": m.neutral,
        "camera_from_scene": m.camera_from_scene,
        "full_well_e": m.full_well_e,
        "read_noise_e": m.read_noise_e,
        "electrons_per_unit": m.electrons_per_unit,
        "gain_dn_per_e": m.gain_dn_per_e(iso),
    }


def encode_frame(
    sensor: Sensor,
    raw: np.ndarray,
    settings: ExposureSettings,
    formats: Sequence[str],
    *,
    response: str,
    jpeg_quality: int = 95,
) -> tuple[dict[str, bytes], np.ndarray | None]:
    """Encode one raw mosaic into the requested file formats.

    Returns the bytes per format and the developed 8-bit image (None when only DNG).
    """
    from simulators.dng import encode_dng
    from simulators.jpeg import encode_jpeg

    bad = [f for f in formats if f not in FORMATS]
    if bad or not formats:
        raise ConfigError(f"unknown or empty formats {list(formats)}; choose from {FORMATS}")
    m = sensor.model
    files: dict[str, bytes] = {}
    rgb8 = None
    if "dng" in formats:
        files["dng"] = encode_dng(raw, m, settings)
    if "jpeg" in formats:
        rgb8 = sensor.develop(raw, response)
        files["jpeg"] = encode_jpeg(
            rgb8, settings, make=m.make, model=m.model, quality=jpeg_quality
        )
    if "tiff" in formats:
        files["tiff"] = encode_tiff(sensor, raw, settings, response=response)
        if rgb8 is None:
            rgb8 = sensor.develop(raw, response)
    return files, rgb8


def encode_tiff(
    sensor: Sensor, raw: np.ndarray, settings: ExposureSettings, *, response: str
) -> bytes:
    """16-bit RGB TIFF of the developed frame with EXIF exposure tags in IFD0."""
    import io

    import tifffile

    from simulators.jpeg import rational

    img = sensor.develop16(raw, response)
    buf = io.BytesIO()
    tags = [
        (33434, "2I", 1, rational(settings.exposure_time_s), True),
        (33437, "2I", 1, rational(settings.f_number, max_denominator=1000), True),
        (34855, "H", 1, min(65535, int(settings.iso)), True),
        (271, "s", 0, sensor.model.make, True),
        (272, "s", 0, sensor.model.model, True),
    ]
    with tifffile.TiffWriter(buf) as tif:
        tif.write(img, photometric="rgb", extratags=tags, metadata=None, software="hdrig simulator")
    return buf.getvalue()


def shoot_bracket(
    scene: Scene,
    exposure_times: Sequence[float],
    *,
    f_number: float = 8.0,
    iso: int = 100,
    width: int = 192,
    height: int | None = None,
    formats: Sequence[str] = ("dng", "jpeg"),
    response: str = "srgb",
    seed: int = 0,
    pose: RigPose | None = None,
    out_dir: str | Path | None = None,
    camera: PinholeCamera | None = None,
    sensor: Sensor | SensorModel | None = None,
    jpeg_quality: int = 95,
    first_frame_index: int = 0,
) -> Bracket:
    """Render ``scene`` once (or per frame) and expose it at each exposure time.

    Parameters
    ----------
    scene : Scene
        Any scene of :mod:`simulators.scenes`.
    exposure_times : sequence of float
        Exposure times in seconds, in shooting order.
    f_number, iso : float, int
        Shared by all frames.
    width, height : int
        Image size (``height`` defaults to ``2/3 width``); ignored when ``camera`` given.
    formats : sequence of str
        Files per frame, from ``"dng"``, ``"jpeg"``, ``"tiff"``.
    response : str
        JPEG/TIFF tone curve (``"srgb"``, ``"film"``, ``"measured"``).
    seed : int
        Root seed; frame ``k`` draws its noise from ``(seed, first_frame_index + k)``.
    pose : RigPose, optional
        Rig pose of the whole bracket.
    out_dir : path, optional
        Write frames and truth there (layout of :mod:`simulators.truth`).
    camera : PinholeCamera, optional
        Overrides the scene's default camera.
    sensor : Sensor or SensorModel, optional
        Overrides the default sensor.
    jpeg_quality : int
        JPEG quality 1..100.
    first_frame_index : int
        Index of the first frame (so several brackets of one seed never share noise).

    Returns
    -------
    Bracket
    """
    times = [float(t) for t in exposure_times]
    if not times:
        raise ConfigError("shoot_bracket needs at least one exposure time")
    settings_list = [ExposureSettings(t, float(f_number), int(iso)) for t in times]
    for s in settings_list:
        check_settings(s)
    if isinstance(sensor, SensorModel):
        sensor = Sensor(sensor)
    sensor = sensor or Sensor()
    height = height or max(1, (2 * width) // 3)
    cam = camera or default_camera(scene, width, height)
    pose = pose or RigPose()
    gain = sensor.dn_per_radiance_second(f_number, iso)
    clip_dn = sensor.model.white_level - sensor.model.black_level
    renders: list[Render] = []
    frames: list[Frame] = []
    folder = Path(out_dir) if out_dir is not None else None
    written: dict[int, dict[str, str]] = {}
    response_file = None
    if folder is not None:
        from simulators.sensor import response_curve
        from simulators.truth import write_array

        response_file = write_array(folder, f"response_{response}", response_curve(response))
    for k, settings in enumerate(settings_list):
        index = first_frame_index + k
        if scene.varies_per_frame or not renders:
            renders.append(scene.render(cam, pose, frame_index=index))
        render = renders[-1]
        r_id = len(renders) - 1
        cam_rgb = sensor.to_camera_rgb(render.radiance)
        raw = sensor.expose(cam_rgb, settings, frame_rng(seed, index))
        files, rgb8 = encode_frame(
            sensor, raw, settings, formats, response=response, jpeg_quality=jpeg_quality
        )
        stem = f"frame_{index:03d}"
        record: dict[str, Any] = {
            "frame_index": index,
            "seed": int(seed),
            "exposure": dataclasses.asdict(settings),
            "pose": pose.as_dict(),
            "camera": render.truth.get("camera", cam.describe()),
            "scene": {k2: v for k2, v in render.truth.items() if k2 not in ("camera", "pose")},
            "sensor": sensor_truth(sensor, iso),
            "raw_gain": gain,
            "jpeg": {"response": response, "linear_scale": gain / clip_dn},
            "files": {"frame": {}, "truth": {}},
        }
        record = to_jsonable(record)
        if folder is not None:
            from simulators.truth import write_array, write_bytes, write_json

            if r_id not in written:
                arrays = {
                    "radiance": cam_rgb,
                    "scene_radiance": render.radiance,
                    **({"depth": render.depth} if render.depth is not None else {}),
                    **render.layers,
                }
                written[r_id] = {
                    name: write_array(folder, f"{name}_{r_id:03d}", arr)
                    for name, arr in arrays.items()
                }
            for fmt, data in files.items():
                record["files"]["frame"][fmt] = write_bytes(
                    folder, f"{stem}.{EXTENSIONS[fmt]}", data
                )
            record["files"]["truth"] = {**written[r_id], "response": response_file}
            write_json(folder, f"{stem}.truth.json", record)
        frames.append(
            Frame(
                index=index,
                settings=settings,
                raw=raw,
                dng=files.get("dng"),
                jpeg=files.get("jpeg"),
                tiff=files.get("tiff"),
                rgb8=rgb8,
                truth=record,
                render=render,
            )
        )
    first = renders[0]
    truth = BracketTruth(
        radiance=sensor.to_camera_rgb(first.radiance),
        scene_radiance=first.radiance,
        response=sensor.response_curve(response),
        depth=first.depth,
        gain=gain,
        clip_dn=clip_dn,
        camera_from_scene=sensor.model.camera_from_scene,
        extra={**first.truth, "layers": first.layers},
        per_frame=[f.render for f in frames],
    )
    if folder is not None:
        from simulators.truth import write_json

        write_json(
            folder,
            "bracket.json",
            {
                "frames": [f"frame_{f.index:03d}.truth.json" for f in frames],
                "exposure_times_s": times,
                "f_number": f_number,
                "iso": iso,
                "response": response,
                "raw_gain": gain,
            },
        )
    return Bracket(frames=frames, truth=truth, sensor=sensor, camera=cam, out_dir=folder)

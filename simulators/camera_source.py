"""The physically based frame source of the simulated camera.

:class:`WorldFrameSource` implements :class:`simulators.frames.FrameSource`: when the
PTP responder fires, it reads ``world.pose`` once (the shutter opening), renders the
scene from there (cached per pose for static scenes), exposes the render on the
:class:`~simulators.sensor.Sensor` with noise from ``(world.seed, frame_index)``, and
returns the files (``IMG_nnnn.DNG``, ``.JPG``, ``.TIF``) with their ground truth in
``SimFile.truth``. With ``truth_dir`` the truth arrays and JSON are also written there
in the layout of :mod:`simulators.truth` (stems ``IMG_nnnn``).

:func:`make_frame_source` builds a source and its scene from a name, as
``rig sim camera --scene probe|lightfield|wedge|sky|FILE.hdr`` does.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rig.errors import ConfigError
from simulators.frames import OBJECT_FORMAT, ExposureSettings, SimFile
from simulators.optics import PinholeCamera
from simulators.scenes.base import Render, Scene
from simulators.sensor import Sensor, SensorModel, check_settings, frame_rng
from simulators.truth import to_jsonable
from simulators.world import RigPose, World

#: scene names make_frame_source understands (or a path to a lat-long .hdr/.exr)
SCENE_NAMES = ("probe", "lightfield", "wedge", "sky", "moving", "shake")
_EXT = {"dng": "DNG", "jpeg": "JPG", "tiff": "TIF"}


class WorldFrameSource:
    """Renders ``world.scene`` (or its own scene) through a sensor, per shot.

    Parameters
    ----------
    scene : Scene, optional
        Used when ``world.scene`` is None; ``world.scene`` wins when set.
    camera : PinholeCamera, optional
        Geometry and resolution; default: the scene's default camera at width x height.
    width, height : int
        Image size when no camera is given.
    sensor : Sensor or SensorModel, optional
        Sensor model (default :class:`SensorModel()`).
    response : str
        JPEG tone curve.
    jpeg_quality : int
        JPEG quality.
    truth_dir : path, optional
        Also write ground truth there (layout of :mod:`simulators.truth`).
    thumbnail : bool
        Attach a 160-pixel JPEG thumbnail (GetThumb) to the JPEG (or DNG) file.
    """

    #: file kinds this source can write (the responder reads this)
    formats = ("jpeg", "dng", "tiff")

    def __init__(
        self,
        scene: Scene | None = None,
        *,
        camera: PinholeCamera | None = None,
        width: int = 600,
        height: int = 400,
        sensor: Sensor | SensorModel | None = None,
        response: str = "srgb",
        jpeg_quality: int = 95,
        truth_dir: str | Path | None = None,
        thumbnail: bool = True,
    ) -> None:
        self.scene = scene
        self.camera = camera
        self.width, self.height = int(width), int(height)
        if isinstance(sensor, SensorModel):
            sensor = Sensor(sensor)
        self.sensor = sensor or Sensor()
        self.response = response
        self.jpeg_quality = int(jpeg_quality)
        self.truth_dir = Path(truth_dir) if truth_dir is not None else None
        self.thumbnail = thumbnail
        self._cache: tuple[Any, Render] | None = None
        self._lock = threading.Lock()
        self.renders = 0  # how many renders were made (cache hits do not count)

    def _scene(self, world: World) -> Scene:
        scene = world.scene if world.scene is not None else self.scene
        if scene is None or not hasattr(scene, "render"):
            raise ConfigError(
                "the simulated camera has no scene: give WorldFrameSource(scene=...) or "
                "World(scene=...)"
            )
        return scene

    def camera_for(self, scene: Scene) -> PinholeCamera:
        """The camera used for ``scene``."""
        if self.camera is not None:
            return self.camera
        from simulators.shoot import default_camera

        return default_camera(scene, self.width, self.height)

    def render(self, scene: Scene, pose: RigPose, frame_index: int) -> Render:
        """Render (or reuse the render of a static scene at the same pose)."""
        cam = self.camera_for(scene)
        key = (id(scene), pose, cam)
        with self._lock:
            if not scene.varies_per_frame and self._cache and self._cache[0] == key:
                return self._cache[1]
        render = scene.render(cam, pose, frame_index=frame_index)
        with self._lock:
            self.renders += 1
            if not scene.varies_per_frame:
                self._cache = (key, render)
        return render

    def capture(
        self,
        settings: ExposureSettings,
        world: World,
        *,
        frame_index: int,
        formats: Sequence[str],
    ) -> list[SimFile]:
        """Render one shot (see :class:`simulators.frames.FrameSource`)."""
        from simulators.jpeg import thumbnail as make_thumb
        from simulators.shoot import encode_frame, sensor_truth

        check_settings(settings)
        pose = world.pose  # read once, as the shutter opens
        scene = self._scene(world)
        render = self.render(scene, pose, frame_index)
        cam_rgb = self.sensor.to_camera_rgb(render.radiance)
        raw = self.sensor.expose(cam_rgb, settings, frame_rng(world.seed, frame_index))
        files, rgb8 = encode_frame(
            self.sensor,
            raw,
            settings,
            list(formats),
            response=self.response,
            jpeg_quality=self.jpeg_quality,
        )
        stem = f"IMG_{(frame_index % 9999) + 1:04d}"
        gain = self.sensor.dn_per_radiance_second(settings.f_number, settings.iso)
        m = self.sensor.model
        truth: dict[str, Any] = {
            "frame_index": int(frame_index),
            "seed": world.seed,
            "exposure": dataclasses.asdict(settings),
            # duplicated flat keys, as the test-pattern source names them
            "exposure_time_s": settings.exposure_time_s,
            "f_number": settings.f_number,
            "iso": settings.iso,
            "pose": pose.as_dict(),
            "camera": render.truth.get("camera"),
            "scene": {k: v for k, v in render.truth.items() if k not in ("camera", "pose")},
            "sensor": sensor_truth(self.sensor, settings.iso),
            "raw_gain": gain,
            "jpeg": {
                "response": self.response,
                "linear_scale": gain / (m.white_level - m.black_level),
            },
            "files": {"frame": {f: f"{stem}.{_EXT[f]}" for f in files}, "truth": {}},
        }
        truth = to_jsonable(truth)  # plain JSON types: the journal can store it as is
        if self.truth_dir is not None:
            truth["files"]["truth"] = self._write_truth(stem, cam_rgb, render, truth)
        thumb = None
        if self.thumbnail:
            thumb = make_thumb(rgb8) if rgb8 is not None else self._preview(render, settings)
        out = []
        for fmt in ("dng", "jpeg", "tiff"):
            if fmt in files:
                out.append(
                    SimFile(
                        f"{stem}.{_EXT[fmt]}",
                        files[fmt],
                        OBJECT_FORMAT[fmt],
                        truth=truth,
                        thumbnail=thumb,
                    )
                )
        return out

    def _preview(self, render: Render, settings: ExposureSettings) -> bytes:
        """A 160-pixel JPEG of the noiseless exposure (DNG-only shots still get a thumb)."""
        import cv2

        from simulators.jpeg import thumbnail as make_thumb
        from simulators.sensor import apply_response

        h, w = render.radiance.shape[:2]
        tw = max(1, min(160, w))
        th = max(1, round(h * tw / w))
        small = cv2.resize(render.radiance, (tw, th), interpolation=cv2.INTER_AREA)
        m = self.sensor.model
        gain = self.sensor.dn_per_radiance_second(settings.f_number, settings.iso)
        lin = small * (settings.exposure_time_s * gain / (m.white_level - m.black_level))
        rgb8 = np.rint(apply_response(lin, self.response) * 255).astype(np.uint8)
        return make_thumb(rgb8)

    def _write_truth(self, stem: str, cam_rgb, render: Render, record: dict) -> dict[str, str]:
        from simulators.sensor import response_curve
        from simulators.truth import write_array, write_json

        folder = self.truth_dir
        assert folder is not None
        arrays = {
            "radiance": cam_rgb,
            "scene_radiance": render.radiance,
            **({"depth": render.depth} if render.depth is not None else {}),
            **render.layers,
        }
        names = {k: write_array(folder, f"{k}_{stem}", v) for k, v in arrays.items()}
        names["response"] = write_array(
            folder, f"response_{self.response}", response_curve(self.response)
        )
        record = {**record, "files": {**record["files"], "truth": names}}
        write_json(folder, f"{stem}.truth.json", record)
        return names


def make_scene(name: str, *, seed: int = 0) -> Scene:
    """A scene from its name, or a chrome ball in a user's lat-long map.

    Names: ``probe``, ``lightfield``, ``wedge``, ``sky``, ``moving``, ``shake``; a path
    ending in ``.hdr``/``.exr`` (any lat-long float image) is seen through the ball.
    """
    from simulators import scenes

    key = str(name).strip().lower()
    if key == "sky":
        return scenes.SkyEnvironment(seed=seed)
    if key == "probe":
        return scenes.ProbeStudio(scenes.SkyEnvironment(seed=seed), seed=seed)
    if key == "lightfield":
        return scenes.LightFieldScene(
            [(600.0, seed * 3 + 1), (1000.0, seed * 3 + 2), (2000.0, seed * 3 + 3)]
        )
    if key == "wedge":
        return scenes.Wedge(24)
    if key == "moving":
        return scenes.Moving(scenes.SkyEnvironment(sun_azimuth_deg=0, seed=seed), seed=seed)
    if key == "shake":
        return scenes.Shake(scenes.SkyEnvironment(sun_azimuth_deg=0, seed=seed), seed=seed)
    path = Path(name)
    if path.suffix.lower() in (".hdr", ".exr", ".tif", ".tiff", ".pfm"):
        return scenes.ProbeStudio(scenes.EnvironmentMap.from_file(path), seed=seed)
    raise ConfigError(
        f"unknown scene {name!r}: use one of {', '.join(SCENE_NAMES)} or a lat-long .hdr/.exr"
    )


def make_frame_source(
    name: str,
    *,
    width: int = 600,
    height: int = 400,
    seed: int = 0,
    **options: Any,
) -> WorldFrameSource:
    """A :class:`WorldFrameSource` for the named scene (``source.scene``).

    Put ``source.scene`` in the :class:`~simulators.world.World` (or leave
    ``world.scene`` None: the source falls back to its own scene). ``options`` go to
    :class:`WorldFrameSource` (``response``, ``sensor``, ``truth_dir``, ``camera``...).
    """
    if width < 2 or height < 2:
        raise ConfigError(f"frame size must be at least 2x2, got {width}x{height}")
    return WorldFrameSource(make_scene(name, seed=seed), width=width, height=height, **options)

"""One simulated rig: a PTP/IP camera and a GRBL controller that share one world.

``rig sim camera`` and ``rig sim motion`` started apart hold two worlds: the camera
never sees the turntable turn, so both probe views are the same picture and a
light-field grid has identical views. :class:`SimulatedRig` serves one
:class:`~simulators.world.World` to both devices (``docs/design.md``, "Seams": one world
holds the scene and the rig pose): the GRBL simulator writes the pose as its axes move
(:mod:`simulators.grbl.firmware`), the camera renders from that pose when its shutter
opens (:mod:`simulators.camera_source`), exactly as the in-process ``sim:`` +
``sim://grbl`` pair of ``rig demo`` does, but over the transports real hardware uses:
PTP/IP on TCP (:mod:`simulators.ptp.ptpip`, CIPA DC-005) and a pseudo-terminal that
pyserial opens as a tty (:mod:`simulators.grbl.serve`).

The body starts set to RAW + JPEG, as a photographer sets it for bracketing
(:data:`RAW_PLUS_JPEG`: the values each body's own property table takes, per
libgphoto2 ``camlibs/ptp2/config.c``).

Ground truth (:class:`TruthRecorder`): the simulator knows what every frame should
show. It writes, into a truth folder, files a processing stage compares its results
with, keyed by what a session's journal records of each file (its sha256), so a truth
record can never be matched to the wrong frame::

    rig.json                     scene, seed, camera body, lens (as EXIF would give it),
                                 ball radius, file names below
    environment.npy              (H, W, 3) float32 lat-long radiance of the environment
                                 the ball reflects (probe scenes; 1024x512 points)
    renders/<id>.npy             (H, W, 3) float32 scene-linear radiance of each distinct
                                 render (one per pose of a static scene)
    frames/<sha256>.json         per file: the frame's truth record (layout of
                                 :mod:`simulators.truth`) and ``render``: its render file

The simulator never imports ``pipeline`` or ``rig``; readers use ``json`` and
``numpy.load``.
"""

from __future__ import annotations

import hashlib
import json
import os
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from simulators.frames import ExposureSettings, SimFile
from simulators.world import RigPose, World

#: the property and value that set each simulated body to RAW + JPEG:
#: standard body: CompressionSetting 0x5004 = 7 (Nikon's code, see simulators.ptp.responder);
#: Nikon: 0x5004 = 7 "NEF+Fine" (config.c ``compressionsetting``);
#: Sony: 0x5004 = 0x13 "RAW+JPEG" (library.c ``camera_sony_capture``);
#: Canon EOS: ImageFormat 0xD120 = RAW + Large Fine JPEG (ptp-pack.c ``ptp_unpack_EOS_ImageFormat``)
RAW_PLUS_JPEG: dict[str, tuple[int, int]] = {
    "generic": (0x5004, 7),
    "nikon": (0x5004, 7),
    "sony": (0x5004, 0x13),
    "canon-eos": (0xD120, 0x0C03),
}
#: size of the environment truth written for probe scenes (lat-long, points)
ENVIRONMENT_SIZE = (1024, 512)


def set_raw_plus_jpeg(camera: Any, personality: str) -> None:
    """Turn the body's quality dial to RAW + JPEG before anyone connects.

    The change events the body posts for it are dropped: no initiator was there to see
    them (a body switched on already set so reports nothing either).
    """
    code, value = RAW_PLUS_JPEG[personality]
    camera.turn_dial(code, value)
    while camera.next_event(0.0) is not None:
        pass
    records = getattr(camera, "_records", None)
    if isinstance(records, list):  # EOS: PropValueChanged records wait for GetEvent
        records.clear()


class TruthRecorder:
    """A frame source that also writes each frame's ground truth to ``folder``.

    Parameters
    ----------
    source : WorldFrameSource
        The physically based source that renders the frames.
    folder : path
        Where the truth goes (layout in the module docstring).
    info : dict
        Facts about the rig (scene name, seed, body) for ``rig.json``.
    """

    def __init__(self, source: Any, folder: str | Path, info: dict[str, Any]) -> None:
        self.source = source
        self.folder = Path(folder)
        self.info = dict(info)
        self._lock = threading.Lock()
        self._renders: dict[tuple[float, ...], str] = {}
        self._started = False

    def __getattr__(self, name: str) -> Any:
        # scene, camera, formats, renders...: the wrapped source's
        return getattr(self.source, name)

    def start(self, world: World) -> None:
        """Write ``rig.json`` and the environment truth (once)."""
        with self._lock:
            if self._started:
                return
            self._started = True
        self.folder.mkdir(parents=True, exist_ok=True)
        (self.folder / "frames").mkdir(exist_ok=True)
        (self.folder / "renders").mkdir(exist_ok=True)
        scene = world.scene if world.scene is not None else self.source.scene
        cam = self.source.camera_for(scene)
        lens = {
            "focal_length_mm": float(cam.focal_length_mm),
            "sensor_width_mm": float(cam.sensor_width_mm),
            "distance_mm": float(cam.distance_mm),
            "focal_px": float(cam.focal_px),
            "width": int(cam.width),
            "height": int(cam.height),
        }
        radius = getattr(scene, "radius", None)
        if radius is not None:
            lens["sphere_radius_mm"] = float(radius)
        record = {**self.info, "lens": lens, "scene_class": type(scene).__name__}
        env = getattr(scene, "env", None) or getattr(scene, "environment", None)
        if env is not None and hasattr(env, "latlong"):
            latlong = np.asarray(env.latlong(*ENVIRONMENT_SIZE), np.float32)
            _save_npy(self.folder / "environment.npy", latlong)
            record["environment"] = "environment.npy"
        _write_text(self.folder / "rig.json", json.dumps(record, indent=1, sort_keys=True))

    def capture(
        self,
        settings: ExposureSettings,
        world: World,
        *,
        frame_index: int,
        formats: Sequence[str],
    ) -> list[SimFile]:
        """Render one shot (see :class:`simulators.frames.FrameSource`) and record its truth."""
        self.start(world)
        files = self.source.capture(settings, world, frame_index=frame_index, formats=formats)
        if not files:
            return files
        truth = files[0].truth or {}
        render_name = self._render_file(world, truth, frame_index)
        for f in files:
            digest = hashlib.sha256(f.data).hexdigest()
            rec = {"file": f.filename, "truth": f.truth, "render": render_name}
            _write_text(self.folder / "frames" / f"{digest}.json", json.dumps(rec, sort_keys=True))
        return files

    def _render_file(self, world: World, truth: dict[str, Any], frame_index: int) -> str | None:
        """The render's radiance file, written the first time this pose is seen."""
        scene = world.scene if world.scene is not None else self.source.scene
        if getattr(scene, "varies_per_frame", False):
            return None  # a moving scene has no one truth per pose
        pose = RigPose(**truth.get("pose", {}))
        key = tuple(pose.as_dict().values())
        with self._lock:
            name = self._renders.get(key)
        if name is not None:
            return name
        render = self.source.render(scene, pose, frame_index)  # the cached render
        # named by what determines it, so a later run at the same pose names the same file
        ident = json.dumps([self.info, list(render.radiance.shape), key], sort_keys=True)
        name = f"renders/{hashlib.sha256(ident.encode()).hexdigest()[:16]}.npy"
        _save_npy(self.folder / name, np.asarray(render.radiance, np.float32))
        with self._lock:
            self._renders[key] = name
        return name


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(text + "\n", encoding="utf-8")
    os.replace(tmp, path)


def _save_npy(path: Path, array: np.ndarray) -> None:
    tmp = path.with_name(path.name + ".part")
    with open(tmp, "wb") as f:
        np.save(f, np.ascontiguousarray(array), allow_pickle=False)
    os.replace(tmp, path)


class SimulatedRig:
    """A PTP/IP camera and a GRBL controller on a pty (or socket), one shared world.

    Parameters
    ----------
    world : World
        The scene, pose and clock both devices share.
    camera : SimulatedCamera
        The responder (any personality), built on ``world``.
    grbl : GrblSim
        The controller, built on ``world`` (its axes move ``world.pose``).
    ptpip : (host, port)
        Where to serve PTP/IP; port 0 picks a free one.
    socket : (host, port), optional
        Serve the controller on TCP (``socket://HOST:PORT``) instead of a pty.
    link : str, optional
        Keep a symlink to the pty at this path.
    """

    def __init__(
        self,
        world: World,
        camera: Any,
        grbl: Any,
        *,
        ptpip: tuple[str, int] = ("127.0.0.1", 15740),
        socket: tuple[str, int] | None = None,
        link: str | None = None,
    ) -> None:
        self.world = world
        self.camera = camera
        self.grbl = grbl
        self._ptpip = ptpip
        self._socket = socket
        self._link = link
        self.server: Any = None
        self.port: Any = None

    def start(self) -> SimulatedRig:
        """Start both servers (OSError if an address is taken; nothing is left running)."""
        from simulators.grbl import PtyPort, SocketPort
        from simulators.ptp import PtpIpServer

        server = PtpIpServer(self.camera, *self._ptpip)
        server.start()
        try:
            if self._socket is not None:
                self.port = SocketPort(self.grbl, *self._socket)
            else:
                self.port = PtyPort(self.grbl, link_path=self._link)
        except BaseException:
            server.stop()
            raise
        self.server = server
        return self

    @property
    def camera_url(self) -> str:
        """``ptpip://HOST:PORT`` (the real port once started)."""
        return str(self.server.url)

    @property
    def motion_url(self) -> str:
        """The pty path (or ``socket://HOST:PORT``) ``--motion`` takes."""
        return str(getattr(self.port, "url", None) or self.port.path)

    def stop(self) -> None:
        """Stop both servers and let a shot in progress finish."""
        if self.port is not None:
            self.port.close()
        self.grbl.close()
        if self.server is not None:
            self.server.stop()
        self.camera.wait_idle(5.0)


__all__ = ["RAW_PLUS_JPEG", "SimulatedRig", "TruthRecorder", "set_raw_plus_jpeg"]

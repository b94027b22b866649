"""Connect devices from URLs and adapt them to the runner's protocols.

``open_camera`` and ``open_rig`` return objects that satisfy
:class:`rig.protocols.Camera` and :class:`rig.protocols.Rig`; :func:`connect` opens
both and, when either URL names a simulator (``sim:``, ``sim://grbl``), builds them in
one shared simulated :class:`~simulators.world.World` so the simulated camera sees
the simulated rig move. This module imports :mod:`simulators` lazily, for simulated
devices only.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import math
from collections.abc import Iterator, Mapping
from fractions import Fraction
from pathlib import Path
from typing import Any

from rig.errors import ConfigError, RigError
from rig.plans import Exposure
from rig.protocols import CapturedObject, Progress, SavedFile

#: what one shot weighs when the camera cannot tell us (a 24 MP raw plus its JPEG)
DEFAULT_SHOT_BYTES = 35_000_000
DEFAULT_LINK_BYTES_PER_S = 35e6

#: scenes the simulated camera shows for each plan
SIM_SCENES = {"probe": "probe", "lightfield": "lightfield", "bracket": "sky"}
#: CompressionSetting (0x5004) codes of the simulated body
SIM_FORMATS = {"jpeg": 2, "raw": 4, "raw+jpeg": 7}


class PtpCamera:
    """A :class:`drivers.ptp.camera.Camera` as the runner's :class:`~rig.protocols.Camera`.

    Parameters
    ----------
    camera : drivers.ptp.camera.Camera
        The open camera.
    raw : bool
        Ask InitiateCapture for the camera's RAW format (else the camera's setting).
    shot_bytes, link_bytes_per_s : float
        For dry-run estimates.
    """

    def __init__(
        self,
        camera: Any,
        *,
        raw: bool = False,
        shot_bytes: int = DEFAULT_SHOT_BYTES,
        link_bytes_per_s: float = DEFAULT_LINK_BYTES_PER_S,
        simulator: Any = None,
    ) -> None:
        self.camera = camera
        self.raw = raw
        self.shot_bytes = int(shot_bytes)
        self.link_bytes_per_s = float(link_bytes_per_s)
        self.simulator = simulator
        self.lens: dict[str, float] | None = None  # known for simulated cameras
        self.label = f"camera {camera.name}"
        # ObjectInfo read when the shot was taken, reused by its download (one
        # GetObjectInfo transaction per file instead of two)
        self._infos: dict[Any, Any] = {}

    def describe(self) -> dict[str, Any]:
        """Identity from DeviceInfo."""
        return dict(self.camera.describe())

    def allowed_exposure_times(self) -> list[Fraction]:
        """Allowed numeric exposure times (bulb and the like left out)."""
        return sorted(
            Fraction(t)
            for t in self.camera.allowed("exposure_time")
            if isinstance(t, (int, Fraction)) and t > 0
        )

    def current_exposure_time(self) -> Fraction:
        """The exposure time set now."""
        return Fraction(self.camera.exposure_time)

    def apply(self, exposure: Exposure) -> Exposure:
        """Set time, f-number and ISO; return what the camera took."""
        results = {
            r.name: r.applied
            for r in self.camera.set_exposure(
                exposure_time=exposure.exposure_time,
                f_number=exposure.f_number,
                iso=exposure.iso,
            )
        }
        # record what the body is really set to, so a merge never guesses
        f_number = results.get("f_number")
        if f_number is None:
            with contextlib.suppress(RigError):
                f_number = self.camera.f_number
        iso = results.get("iso")
        if iso is None:
            with contextlib.suppress(RigError):
                iso = self.camera.iso
        return Exposure(
            Fraction(results.get("exposure_time", exposure.exposure_time)),
            float(f_number) if f_number is not None else None,
            int(iso) if iso is not None else None,
        )

    def trigger(self) -> list[CapturedObject]:
        """Fire; return every file the shot added (folders left out)."""
        fmt = self.camera.raw_format() if self.raw else 0
        out = []
        for handle in self.camera.trigger(object_format=fmt):
            info = self.camera.session.get_object_info(handle)
            if info.object_format == 0x3001:  # an association (folder), not a frame
                continue
            self._infos[handle] = info
            out.append(
                CapturedObject(
                    handle, info.filename, info.object_compressed_size, int(info.object_format)
                )
            )
        return out

    def download(self, obj: CapturedObject, dest: Path, progress: Progress | None) -> SavedFile:
        """Stream to ``dest`` (temporary name, fsync, rename; hashed while streaming)."""
        info = self._infos.pop(obj.handle, None)
        f = self.camera.download(
            obj.handle, dest.parent, name=dest.name, info=info, progress=progress
        )
        return SavedFile(Path(f.path), f.sha256, int(f.size), f.camera_filename)

    def thumbnail(self, obj: CapturedObject) -> bytes | None:
        """GetThumb (None when the camera has no thumbnail for the object)."""
        with contextlib.suppress(RigError):
            thumb = self.camera.session.get_thumb(obj.handle)
            if thumb:
                return bytes(thumb)
        return None

    def preview(self, obj: CapturedObject) -> bytes | None:
        """The whole object when it is a JPEG (metering reads it in memory)."""
        if obj.object_format not in (0x3801, 0x3808):
            return None
        sink = _MemorySink()
        self.camera.session.get_object(obj.handle, sink, size=obj.size)
        return sink.buf.getvalue()

    def delete(self, obj: CapturedObject) -> None:
        """Delete from the card."""
        self._infos.pop(obj.handle, None)
        self.camera.delete(obj.handle)

    def close(self) -> None:
        """Close the PTP session and the transport."""
        self.camera.close()


class _MemorySink:
    """A DataSink keeping a (small) object in memory, for metering JPEGs."""

    def __init__(self) -> None:
        self.buf = io.BytesIO()

    def start(self, total_length: int | None) -> None:
        """Begin."""

    def write(self, chunk: memoryview) -> None:
        """Append bytes."""
        self.buf.write(chunk)


class MotionRig:
    """A :class:`drivers.motion.Motion` and its profile as the runner's :class:`Rig`."""

    def __init__(self, motion: Any, profile: Any) -> None:
        self.motion = motion
        self.profile = profile
        self.label = f"motion controller on {motion.port}"
        self._first_move_done = False

    def describe(self) -> dict[str, Any]:
        """Port, controller identity and the profile."""
        info = self.motion.info
        return {
            "port": self.motion.port,
            "controller": dataclasses.asdict(info) if info is not None else None,
            "profile": self.profile.to_dict(),
        }

    @property
    def can_home(self) -> bool:
        """Whether the profile says the rig has homing switches."""
        return bool(self.profile.homing_enabled)

    def position(self) -> dict[str, float]:
        """Where the controller says the rig is (logical units)."""
        return dict(self.motion.position())

    def check(self, target: Mapping[str, float]) -> None:
        """Refuse a target outside the profile's axes or soft limits (sends nothing)."""
        self.motion.check(dict(target))

    def centre(self) -> dict[str, float]:
        """Middle of each axis's soft limits."""
        return {n: (a.minimum + a.maximum) / 2 for n, a in self.profile.axes.items()}

    def move_to(self, target: Mapping[str, float]) -> dict[str, float]:
        """Move and return the settled position (logical units).

        A rig whose profile requires homing is homed before its first move on this
        connection, as the profile asks. Nothing else homes or unlocks implicitly: after
        an alarm mid-run the run stops, and only a new connection (``rig resume``,
        which homes per the profile) or the operator clears it.

        When the controller reports (fresh status query) that the rig already rests
        Idle at ``target`` within each axis's tolerance, nothing is sent and no settle
        time is spent: GRBL would drop the zero-length block anyway, and nothing moved
        that could sway. A locked controller or a lost position always goes to the
        driver, which refuses with its own message.
        """
        if (
            not self._first_move_done
            and self.profile.homing_required
            and self.profile.homing_enabled
            and self.motion.controller.position_lost
        ):
            self.motion.home()
        self._first_move_done = True
        here = self._resting_at(target)
        if here is not None:
            return here
        report = self.motion.move_to(dict(target))
        return dict(report.position)

    def _resting_at(self, target: Mapping[str, float]) -> dict[str, float] | None:
        """The position, if the controller says the rig is Idle at ``target`` already."""
        self.motion.check(dict(target))  # unknown axes and soft limits fail as for a move
        c = self.motion.controller
        if c.locked_reason or getattr(c, "needs_reset", False) or c.position_lost:
            return None
        st = self.motion.status()
        if st.state != "Idle":
            return None
        for name, value in target.items():
            spec = self.motion.axes[name]
            actual = st.wpos.get(spec.letter)
            if actual is None or abs(actual - float(value)) > spec.tolerance:
                return None
        return {a.name: st.wpos.get(a.letter, math.nan) for a in self.motion.axes.values()}

    def estimate_seconds(self, start: Mapping[str, float], end: Mapping[str, float]) -> float:
        """Trapezoidal move time of the slowest axis plus the settle time."""
        from drivers.motion.grbl import trapezoid_time

        worst = 0.0
        for name, target in end.items():
            axis = self.profile.axes.get(name)
            if axis is None:
                continue
            d = abs(float(target) - float(start.get(name, 0.0)))
            if d > 0:
                worst = max(worst, trapezoid_time(d, axis.max_rate / 60.0, axis.acceleration))
        return worst + float(self.profile.settle_time)

    def hold(self) -> None:
        """Feed hold."""
        self.motion.controller.hold()

    def close(self) -> None:
        """Close the port."""
        self.motion.close()


def sim_lens(frames: Any, width: int, height: int) -> dict[str, float]:
    """The simulated camera's lens and, for a probe, its ball (what EXIF would tell)."""
    from simulators.shoot import default_camera

    lens = frames.camera or default_camera(frames.scene, width, height)
    out = {
        "focal_length_mm": float(lens.focal_length_mm),
        "sensor_width_mm": float(lens.sensor_width_mm),
        "distance_mm": float(lens.distance_mm),
        "focal_px": float(lens.focal_px),
    }
    radius = getattr(frames.scene, "radius", None)
    if radius is not None:
        out["sphere_radius_mm"] = float(radius)
    return out


def bytes_per_shot(camera: Any) -> int:
    """Expected bytes of one shot, for dry runs and the disk preflight."""
    return int(getattr(camera, "shot_bytes", DEFAULT_SHOT_BYTES))


def link_bytes_per_s(camera: Any) -> float:
    """Expected camera link bandwidth, for dry runs."""
    return float(getattr(camera, "link_bytes_per_s", DEFAULT_LINK_BYTES_PER_S))


def open_camera(url: str, *, raw: bool = False, **opts: Any) -> PtpCamera:
    """Open a camera URL as a runner :class:`~rig.protocols.Camera`."""
    from rig.camera_url import open_camera as _open

    link = DEFAULT_LINK_BYTES_PER_S if url.startswith(("usb:", "sim:")) else 10e6
    return PtpCamera(_open(url, **opts), raw=raw, link_bytes_per_s=link)


def open_rig(url: str, profile: str | Path | Any, **opts: Any) -> MotionRig:
    """Open a motion URL with a rig profile as a runner :class:`~rig.protocols.Rig`."""
    from rig.motion_url import open_motion
    from rig.profile import RigProfile, load_profile

    prof = profile if isinstance(profile, RigProfile) else load_profile(profile)
    return MotionRig(open_motion(url, prof, **opts), prof)


def simulated_world(
    scene: str, *, time_scale: float, width: int, height: int, seed: int = 0, **source: Any
) -> tuple[Any, Any]:
    """A fresh shared World with the named scene, and a frame source rendering it."""
    from simulators.camera_source import make_frame_source
    from simulators.clock import Clock
    from simulators.world import reset_shared_world, shared_world

    reset_shared_world()
    frames = make_frame_source(scene, width=width, height=height, seed=seed, **source)
    world = shared_world(clock=Clock(time_scale), scene=frames.scene)
    world.seed = seed
    return world, frames


@contextlib.contextmanager
def connect(
    camera_url: str,
    motion_url: str | None = None,
    profile: str | Path | None = None,
    *,
    time_scale: float | None = None,
    scene_hint: str = "bracket",
    sim_size: tuple[int, int] = (480, 320),
    sim_format: str = "raw+jpeg",
    raw: bool = False,
) -> Iterator[tuple[PtpCamera, MotionRig | None]]:
    """Open the camera (and the rig) for a session; close both afterwards.

    Simulated devices (``sim:`` camera, ``sim://grbl`` rig) share one world whose
    scene follows ``scene_hint`` (probe, lightfield, sky) and whose clock runs at
    ``time_scale`` (1 = real device timings).
    """
    camera: PtpCamera | None = None
    rig: MotionRig | None = None
    sim_camera = camera_url.strip() in ("sim:", "sim://")
    sim_motion = bool(motion_url and motion_url.lower().startswith("sim://"))
    world = None
    try:
        if sim_camera or sim_motion:
            scale = 1.0 if time_scale is None else float(time_scale)
            if not (scale >= 0 and math.isfinite(scale)):
                raise ConfigError(f"--time-scale must be >= 0, got {time_scale}")
            width, height = sim_size
            world, frames = simulated_world(
                SIM_SCENES.get(scene_hint, "sky"), time_scale=scale, width=width, height=height
            )
        if sim_camera:
            from rig.camera_url import open_camera as _open
            from simulators.ptp import SimulatedCamera

            sim = SimulatedCamera(world=world, frame_source=frames)
            lens = sim_lens(frames, width, height)
            shot = width * height * 2 + width * height // 2
            ptp = _open("sim:", simulator=sim)
            # the simulated body takes Nikon's CompressionSetting codes, as libgphoto2 does
            ptp.set_raw_property(0x5004, SIM_FORMATS[sim_format])
            camera = PtpCamera(
                ptp,
                raw=raw,
                shot_bytes=shot,
                link_bytes_per_s=sim.link.bytes_per_s,
                simulator=sim,
            )
            camera.lens = lens
        else:
            camera = open_camera(camera_url, raw=raw)
        if motion_url:
            if profile is None:
                raise ConfigError("a motion controller needs a rig profile: pass --profile FILE")
            opts: dict[str, Any] = {}
            if sim_motion:
                opts = {"world": world, "clock": world.clock}
            rig = open_rig(motion_url, profile, **opts)
        yield camera, rig
    finally:
        for dev in (rig, camera):
            if dev is not None:
                with contextlib.suppress(Exception):
                    dev.close()

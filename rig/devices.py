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

from rig.errors import ConfigError, LimitError, RigError
from rig.plans import Exposure
from rig.protocols import CapturedObject, Progress, SavedFile

#: what one shot weighs when the camera cannot tell us (a 24 MP raw plus its JPEG)
DEFAULT_SHOT_BYTES = 35_000_000
DEFAULT_LINK_BYTES_PER_S = 35e6

#: scenes the simulated camera shows for each plan
SIM_SCENES = {"probe": "probe", "lightfield": "lightfield", "bracket": "sky"}
#: CompressionSetting (0x5004) codes of the simulated standard body
SIM_FORMATS = {"jpeg": 2, "raw": 4, "raw+jpeg": 7}
#: image format names the vendor modules take for the simulated vendor bodies
SIM_FORMAT_NAMES = {"jpeg": "jpeg", "raw": "raw", "raw+jpeg": "raw+jpeg"}
#: what ``rig capture --format`` takes; ``auto`` is raw+jpeg where the body offers RAW
IMAGE_FORMATS = ("auto", "raw+jpeg", "raw", "jpeg")
#: file extensions of camera RAW files (Canon, Nikon, Sony, Fujifilm, Olympus, Panasonic)
RAW_EXTENSIONS = (".dng", ".cr2", ".cr3", ".nef", ".nrw", ".arw", ".raf", ".orf", ".rw2")
#: ObjectFormat codes of JPEG files (EXIF/JPEG 0x3801, JFIF 0x3808)
JPEG_OBJECT_FORMATS = (0x3801, 0x3808)
#: the longest exposure hdrig times in bulb on a body whose driver can (30 minutes;
#: a longer request is far more likely a typo than a plan)
BULB_MAX_S = Fraction(1800)


def file_kind(obj: CapturedObject) -> str:
    """``raw``, ``jpeg`` or ``other`` for a file a shot wrote (by name, then by format)."""
    ext = Path(obj.filename).suffix.lower()
    if ext in RAW_EXTENSIONS:
        return "raw"
    if ext in (".jpg", ".jpeg") or obj.object_format in JPEG_OBJECT_FORMATS:
        return "jpeg"
    return "other"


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
        #: wall seconds per device second (the simulated clock's scale; 1 for hardware)
        self.clock_scale = 1.0
        #: the image format the session shoots (``raw+jpeg``, ``raw``, ``jpeg``), or
        #: None: whatever the body is set to
        self.image_format: str | None = None
        #: ObjectFormat asked of InitiateCapture (0: the body's own setting)
        self._object_format = 0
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

    @property
    def bulb_max(self) -> Fraction | None:
        """The longest time made in bulb (timed by the host), or None without bulb."""
        with contextlib.suppress(RigError):
            if self.camera.capabilities().get("bulb"):
                return BULB_MAX_S
        return None

    def offers_raw(self) -> bool:
        """Whether the body can write RAW files (its format table, or its capture formats)."""
        if "image_format" in self.camera.vendor.properties:
            with contextlib.suppress(RigError):
                names = [str(v).lower() for v in self.camera.allowed("image_format")]
                return any("raw" in n or "nef" in n for n in names)
            return False
        try:
            self.camera.raw_format()
        except RigError:
            return False
        return True

    def set_image_format(self, fmt: str) -> str:
        """Make every shot write ``fmt`` (``auto``, ``raw+jpeg``, ``raw``, ``jpeg``).

        A body whose driver module names its image formats (Canon EOS ImageFormat,
        Nikon and Sony CompressionSetting) is set through that table; the simulated
        standard body takes CompressionSetting codes; any other standard body is asked
        for the format by InitiateCapture's ObjectFormat parameter (ISO 15740 10.4.14:
        the RAW format of its capture formats, or EXIF/JPEG), and for RAW+JPEG keeps its
        own setting (standard PTP cannot ask for two files), checked on every shot.
        ``auto`` is RAW+JPEG where the body offers RAW, else JPEG. Returns the format.

        Raises
        ------
        LimitError
            The body does not offer the format (the message says what it offers).
        """
        if fmt not in IMAGE_FORMATS:
            raise ConfigError(f"--format {fmt!r}: choose one of {', '.join(IMAGE_FORMATS)}")
        if fmt == "auto":
            fmt = "raw+jpeg" if self.offers_raw() else "jpeg"
        elif "raw" in fmt and not self.offers_raw():
            raise LimitError(
                f"{self.label} offers no RAW format over PTP; use --format jpeg (merges then "
                "recover the camera's response from the bracket)"
            )
        cam = self.camera
        if "image_format" in cam.vendor.properties:
            cam.set("image_format", SIM_FORMAT_NAMES[fmt])
            self._object_format = 0
        elif self.simulator is not None:
            cam.set_raw_property(0x5004, SIM_FORMATS[fmt])
            self._object_format = 0
        elif fmt == "raw":
            self._object_format = cam.raw_format()
        elif fmt == "jpeg":
            self._object_format = JPEG_OBJECT_FORMATS[0]
        else:
            self._object_format = 0
        self.image_format = fmt
        return fmt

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

    @contextlib.contextmanager
    def metering(self) -> Iterator[None]:
        """Test shots in JPEG while a RAW-only session meters (then back to RAW).

        Metering reads a full-size JPEG (a thumbnail averages a small sun away, and
        some bodies give none for their RAW files), so a RAW-only body is switched to
        JPEG for its test shots and back afterwards.
        """
        if self.image_format != "raw":
            yield
            return
        self.set_image_format("jpeg")
        try:
            yield
        finally:
            self.set_image_format("raw")

    def trigger(self) -> list[CapturedObject]:
        """Fire; return every file the shot added (folders left out).

        Raises LimitError when the shot lacks a file its image format promises (a body
        left on JPEG when the session shoots RAW+JPEG): the files stay on the card.
        """
        fmt = self.camera.raw_format() if self.raw else self._object_format
        out = []
        for handle in self.camera.trigger(object_format=fmt):
            info = self.camera.object_info(handle)
            if info.object_format == 0x3001:  # an association (folder), not a frame
                continue
            self._infos[handle] = info
            out.append(
                CapturedObject(
                    handle, info.filename, info.object_compressed_size, int(info.object_format)
                )
            )
        self._check_kinds(out)
        return out

    def _check_kinds(self, objects: list[CapturedObject]) -> None:
        if self.image_format is None or not objects:
            return
        kinds = {file_kind(o) for o in objects}
        wanted = {"raw+jpeg": {"raw", "jpeg"}, "raw": {"raw"}, "jpeg": {"jpeg"}}[self.image_format]
        missing = wanted - kinds
        if missing:
            names = ", ".join(o.filename for o in objects)
            raise LimitError(
                f"{self.label} wrote {names} for a {self.image_format.upper()} session (no "
                f"{' or '.join(sorted(k.upper() for k in missing))} file); set the body's "
                "image quality to match, or choose another --format"
            )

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
        self.camera.read(obj.handle, sink, size=obj.size)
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

    @property
    def position_known(self) -> bool:
        """False after a reset the controller has not been homed or told about since."""
        return bool(self.motion.position_known)

    @property
    def unknown_reason(self) -> str:
        """Why the position is unknown ("" when known)."""
        return str(self.motion.unknown_reason)

    def accept_position(self) -> dict[str, float]:
        """Trust the position the controller reports (the operator checked the rig)."""
        return dict(self.motion.accept_position())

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
        """Move time with the profile's speed and acceleration, plus the settle time."""
        return float(self.motion.estimate_seconds(start, end))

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
    image_format: str | None = None,
    truth_dir: Path | None = None,
) -> Iterator[tuple[PtpCamera, MotionRig | None]]:
    """Open the camera (and the rig) for a session; close both afterwards.

    Simulated devices (``sim:`` camera, ``sim://grbl`` rig) share one world whose
    scene follows ``scene_hint`` (probe, lightfield, sky) and whose clock runs at
    ``time_scale`` (1 = real device timings).

    ``image_format`` (``auto``, ``raw+jpeg``, ``raw``, ``jpeg``) is set on the camera
    and checked on every shot (:meth:`PtpCamera.set_image_format`); None leaves a real
    body as it is and gives a simulated one ``sim_format``.

    With ``truth_dir`` a simulated camera also writes its ground truth there
    (:mod:`simulators.rig` layout, read by :mod:`rig.truth`), from its first shot on.
    """
    camera: PtpCamera | None = None
    rig: MotionRig | None = None
    from rig.camera_url import is_sim, sim_personality

    sim_camera = is_sim(camera_url)
    vendor = sim_personality(camera_url) if sim_camera else ""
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
            from simulators.ptp.personalities import make_camera

            source: Any = frames
            if truth_dir is not None:
                from simulators.rig import TruthRecorder

                info = {"scene": SIM_SCENES.get(scene_hint, "sky"), "seed": 0, "vendor": vendor}
                source = TruthRecorder(frames, truth_dir, info)
            sim = make_camera(vendor, world=world, frame_source=source)
            lens = sim_lens(frames, width, height)
            shot = width * height * 2 + width * height // 2
            ptp = _open("sim:", simulator=sim)
            camera = PtpCamera(
                ptp,
                raw=raw,
                shot_bytes=shot,
                link_bytes_per_s=sim.link.bytes_per_s,
                simulator=sim,
            )
            camera.lens = lens
            camera.clock_scale = scale
            # a vendor body's module names the formats (EOS ImageFormat, Nikon and Sony
            # CompressionSetting tables); the standard body takes Nikon's
            # CompressionSetting codes, as libgphoto2 labels them
            camera.set_image_format(image_format or sim_format)
            if image_format is None:
                camera.image_format = None  # as before: not checked shot by shot
        else:
            camera = open_camera(camera_url, raw=raw)
            if image_format is not None:
                camera.set_image_format(image_format)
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

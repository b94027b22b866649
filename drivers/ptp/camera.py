"""The camera API rig uses: identify, read and set exposure, capture and download.

A :class:`Camera` wraps an open :class:`~drivers.ptp.session.Session` and the vendor
extension chosen from its DeviceInfo (:func:`drivers.ptp.vendors.vendor_for`). It knows
nothing of the link: ``Camera.open(UsbTransport.open("..."))`` and
``Camera.open(PtpIpTransport(host))`` behave the same.

Capture follows ISO 15740 §10.4.14: InitiateCapture, then one ObjectAdded event per
file the shot wrote (two for a RAW+JPEG pair), then CaptureComplete; vendor modules
replace the release and the events (Canon EOS: RemoteReleaseOn and GetEvent records).
Each object is downloaded (GetObjectInfo then GetObject, or the vendor's way),
streamed to a temporary file in the target directory while its SHA-256 is computed,
fsynced, and renamed into place, so a frame either exists complete under its name or
not at all. Names the camera supplies are sanitised first (:func:`sanitize_filename`):
a camera may send ``../../x`` or a right-to-left override.

Some responders never send ObjectAdded after InitiateCapture (reported for Fujifilm
bodies; libgphoto2 ``camera_fuji_capture`` works around it the same way): when a
standard body has not yet proven that it sends the event, the object handle list is
read before the release, and if no ObjectAdded arrives within
:data:`ADDED_EVENT_GRACE` seconds the list is polled every :data:`HANDLE_POLL` seconds
and the new handles are the shot's files. A file found by polling may only have beaten
its event: the body is taken to send none (said once, and polled from the start of
every later shot, without waiting for CaptureComplete) only when the event stays away
for another :data:`ADDED_EVENT_GRACE` seconds; once an ObjectAdded arrives, polling
stops for good.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import logging
import numbers
import os
import re
import tempfile
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from drivers.ptp.codec import DeviceInfo, DevicePropDesc, EnumForm, ObjectInfo, RangeForm
from drivers.ptp.constants import EventCode, ObjectFormat, name_of
from drivers.ptp.constants import OperationCode as Op
from drivers.ptp.errors import PTPProtocolError
from drivers.ptp.session import PTPStoreFull, Session, Timeouts
from drivers.ptp.transport import DataSink, Event, Transport
from drivers.ptp.vendors import vendor_for, vendor_name
from drivers.ptp.vendors.generic import PropertySpec, Vendor
from rig.errors import ConfigError, DeviceTimeout, LimitError, StorageError

log = logging.getLogger("drivers.ptp.camera")

#: progress callback: (bytes received so far, total bytes or None). During a large
#: download it runs on the transport's sink thread, next to the disk writes.
Progress = Callable[[int, int | None], None]

_UNKNOWN_SIZE = 0xFFFFFFFF
_EXTENSIONS = {
    ObjectFormat.EXIF_JPEG: ".JPG",
    ObjectFormat.TIFF: ".TIF",
    ObjectFormat.DNG: ".DNG",
    ObjectFormat.PNG: ".PNG",
}
#: seconds to wait for further files of a shot on bodies without CaptureComplete
PAIR_GRACE = 1.0
#: seconds without ObjectAdded after which a standard body's handle list is polled
ADDED_EVENT_GRACE = 1.0
#: seconds between two reads of the handle list while polling
HANDLE_POLL = 0.5
_RESERVED = {"CON", "PRN", "AUX", "NUL"} | {f"{p}{i}" for p in ("COM", "LPT") for i in range(10)}
_BAD_CHARS = re.compile(r'[<>:"|?*\x00-\x1f\x7f-\x9f]')
#: format characters a name must not carry: bidirectional embeddings, overrides and
#: isolates (U+202A-U+202E, U+2066-U+2069), marks (U+200E, U+200F, U+061C), zero
#: widths (U+200B-U+200D, U+2060, U+FEFF): they make ``IMG_<RLO>GPJ.exe`` display as
#: ``IMG_exe.JPG``
_FORMAT_CHARS = re.compile("[\u061c\u200b-\u200f\u202a-\u202e\u2060-\u2069\ufeff]")


# --------------------------------------------------------------------------- names


def sanitize_filename(name: str, *, fallback: str) -> str:
    """A safe file name for a camera-supplied object name.

    Keeps only the last path component (``../../x`` -> ``x``, ``/etc/passwd`` ->
    ``passwd``, a Windows path -> its last part), cuts at the first NUL (PTP strings are C strings
    on many bodies), drops bidirectional and zero-width format characters (U+202E,
    right-to-left override, would show ``IMG_<RLO>GPJ.exe`` as ``IMG_exe.JPG``),
    replaces control and
    Windows-reserved characters with ``_``,
    strips leading dots (no hidden files, never ``..``) and trailing dots/spaces,
    prefixes Windows device names (``CON``, ``NUL.JPG``, ``COM1``) with ``_`` and
    keeps the name within 255 UTF-8 bytes. An empty result becomes ``fallback``.
    """
    s = str(name).split("\x00", 1)[0]
    s = _FORMAT_CHARS.sub("", s)
    s = s.replace("\\", "/").rsplit("/", 1)[-1]
    if len(s) >= 2 and s[1] == ":":
        s = s[2:]  # drive letter left after the split ("C:x")
    s = _BAD_CHARS.sub("_", s)
    s = s.strip().lstrip(".").rstrip(". ")
    if not s or set(s) <= {"_"}:
        s = fallback
    if s.split(".", 1)[0].upper() in _RESERVED:
        s = "_" + s
    while len(s.encode("utf-8")) > 255:
        stem, dot, ext = s.rpartition(".")
        s = f"{stem[:-1]}.{ext}" if dot and stem and len(ext) < 16 else s[:-1]
    return s


def _unique(path: Path) -> Path:
    """``path`` if free, else ``stem-1.ext``, ``stem-2.ext``: never overwrite a frame."""
    if not path.exists():
        return path
    for i in range(1, 100000):
        candidate = path.with_name(f"{path.stem}-{i}{path.suffix}")
        if not candidate.exists():
            return candidate
    raise StorageError(f"{path.parent} holds too many files named like {path.name}")


def _fsync_dir(directory: Path) -> None:
    if os.name != "posix":
        return
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


# --------------------------------------------------------------------------- results


@dataclasses.dataclass(frozen=True)
class SetResult:
    """What setting a property did.

    Attributes
    ----------
    name : str
        Logical property (``exposure_time``).
    requested : Any
        The value asked for (parsed: ``Fraction(1, 250)``).
    applied : Any
        The value the camera reports afterwards (read back).
    raw : int
        The wire value sent (and read back).
    stops_off : float
        Distance in stops between requested and applied (0 when exact).
    """

    name: str
    requested: Any
    applied: Any
    raw: int
    stops_off: float = 0.0

    @property
    def exact(self) -> bool:
        """Whether the camera took the requested value itself."""
        return self.requested == self.applied or self.stops_off < 1e-9


@dataclasses.dataclass(frozen=True)
class PropertyState:
    """A camera setting as read: current value, allowed values, writability."""

    name: str
    label: str
    code: int
    value: Any
    raw: Any
    allowed: tuple[Any, ...]
    writable: bool
    spec: PropertySpec

    def formatted(self, value: Any | None = None) -> str:
        """Display text of ``value`` (the current value if omitted)."""
        return self.spec.format(self.value if value is None else value)


@dataclasses.dataclass(frozen=True)
class DownloadedFile:
    """One file saved from the camera.

    Attributes
    ----------
    handle : int
        PTP object handle on the camera.
    path : Path
        Where it was saved (complete, fsynced).
    camera_filename : str
        The name the camera gave (before sanitising).
    sha256 : str
        Hex SHA-256 of the bytes written, computed while streaming.
    size : int
        Bytes written.
    object_format : int
        PTP ObjectFormat code (0x3801 JPEG, 0x3811 DNG...).
    info : ObjectInfo
        The camera's ObjectInfo dataset.
    """

    handle: int
    path: Path
    camera_filename: str
    sha256: str
    size: int
    object_format: int
    info: ObjectInfo


def _file_mode() -> int:
    """Mode for new files: what ``open()`` would give under the process umask."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


class _FileSink:
    """DataSink writing to a temporary file in the target directory, hashing as it goes."""

    def __init__(self, directory: Path, final_name: str, progress: Progress | None) -> None:
        self.directory = directory
        self.final_name = final_name
        self.progress = progress
        self.total: int | None = None
        self.count = 0
        self._hash = hashlib.sha256()
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{final_name}.", suffix=".part")
        os.fchmod(fd, _file_mode())  # mkstemp's 0600 would hide frames from other users
        self.tmp = Path(tmp)
        self._file = os.fdopen(fd, "wb", buffering=0)

    def start(self, total_length: int | None) -> None:
        self._file.seek(0)
        self._file.truncate()
        self._hash = hashlib.sha256()
        self.count = 0
        self.total = total_length
        if self.progress is not None:
            self.progress(0, total_length)

    def write(self, chunk: memoryview) -> None:
        try:
            view = memoryview(chunk)
            while view:
                n = self._file.write(view)
                view = view[n:]
        except OSError as exc:
            raise StorageError(
                f"writing {self.directory / self.final_name} failed: {exc}; free disk space "
                "or pick another output directory (files already saved are kept)"
            ) from exc
        self._hash.update(chunk)
        self.count += len(chunk)
        if self.progress is not None:
            self.progress(self.count, self.total)

    def finish(self) -> tuple[Path, str]:
        try:
            os.fsync(self._file.fileno())
            self._file.close()
            final = _unique(self.directory / self.final_name)
            os.replace(self.tmp, final)
            _fsync_dir(self.directory)
        except OSError as exc:
            self.abort()
            raise StorageError(f"saving {self.directory / self.final_name} failed: {exc}") from exc
        return final, self._hash.hexdigest()

    def abort(self) -> None:
        with contextlib.suppress(OSError):
            self._file.close()
        with contextlib.suppress(OSError):
            self.tmp.unlink()


# --------------------------------------------------------------------------- camera


class Camera:
    """A PTP camera over any transport.

    Parameters
    ----------
    session : Session
        An open session (see :meth:`open`).
    vendor : Vendor, optional
        Vendor extension; chosen from DeviceInfo (:func:`drivers.ptp.vendors.vendor_for`)
        if omitted.
    """

    def __init__(self, session: Session, *, vendor: Vendor | None = None) -> None:
        self.session = session
        if not session.is_open:
            session.open()
        self.info: DeviceInfo = session.get_device_info()
        self.vendor: Vendor = vendor if vendor is not None else vendor_for(self.info)
        session.names.update(getattr(self.vendor, "names", {}))
        session.device = f"{self.name} at {session.transport.url}"
        #: whether this standard body has delivered a shot's files through ObjectAdded
        self._added_events_seen = False
        #: whether it has been caught not sending ObjectAdded (handles are polled then)
        self._added_events_missing = EventCode.OBJECT_ADDED not in set(self.info.events_supported)
        self._infos: dict[int, ObjectInfo] = {}
        self.vendor.prepare(session)

    @classmethod
    def open(
        cls,
        transport: Transport,
        *,
        timeouts: Timeouts | None = None,
        session_id: int = 1,
        vendor: Vendor | None = None,
        clock: Any = None,
    ) -> Camera:
        """Open a session on ``transport`` and identify the camera."""
        session = Session(transport, timeouts=timeouts, session_id=session_id, clock=clock)
        try:
            session.open()
            return cls(session, vendor=vendor)
        except BaseException:
            session.close()
            raise

    def close(self) -> None:
        """Close the session and release the device."""
        with contextlib.suppress(Exception):
            self.vendor.liveview_stop(self.session)
        self.session.close()

    def __enter__(self) -> Camera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ identity
    @property
    def name(self) -> str:
        """``Manufacturer Model`` as the camera reports it."""
        parts = [self.info.manufacturer.strip(), self.info.model.strip()]
        if len(parts[1].split()) > 1 and parts[1].lower().startswith(parts[0].lower()[:5]):
            parts = parts[1:]  # "Canon Inc. Canon EOS R5" reads better as the model
        return " ".join(p for p in parts if p) or "PTP camera"

    @property
    def url(self) -> str:
        """Where the camera is (``usb:001.004``, ``ptpip://host:15740``)."""
        return self.session.transport.url

    def capabilities(self) -> dict[str, Any]:
        """What the driver module can do with this body (exposure, capture, RAW, live view)."""
        return dict(self.vendor.capabilities())

    def describe(self) -> dict[str, Any]:
        """JSON-ready identity for session.json."""
        i = self.info
        return {
            "url": self.url,
            "manufacturer": i.manufacturer,
            "model": i.model,
            "serial_number": i.serial_number,
            "device_version": i.device_version,
            "standard_version": i.standard_version,
            "vendor_extension": vendor_name(i.vendor_extension_id),
            "vendor_extension_desc": i.vendor_extension_desc,
            "vendor_module": self.vendor.name,
            "vendor_key": self.vendor.key,
            "maker": self.vendor.maker,
            "unsupported": self.vendor.unsupported,
            "capabilities": self.capabilities(),
            "operations_supported": [f"0x{c:04X}" for c in i.operations_supported],
            "events_supported": [f"0x{c:04X}" for c in i.events_supported],
            "device_properties_supported": [f"0x{c:04X}" for c in i.device_properties_supported],
            "capture_formats": [name_of(c) for c in i.capture_formats],
        }

    def storages(self) -> list[tuple[int, Any]]:
        """``(storage_id, StorageInfo)`` for every storage (card) present."""
        return [(sid, self.session.get_storage_info(sid)) for sid in self.session.get_storage_ids()]

    # ------------------------------------------------------------------ properties
    def _spec(self, name: str) -> PropertySpec:
        spec = self.vendor.properties.get(name)
        if spec is None:
            known = ", ".join(self.vendor.properties) or "none"
            extra = f"; {self.vendor.unsupported}" if self.vendor.unsupported else ""
            raise ConfigError(
                f"camera {self.session.device} has no {name.replace('_', ' ')} setting over "
                f"PTP (it offers: {known}){extra}"
            )
        return spec

    def read_property(self, name: str) -> PropertyState:
        """Read one setting: current value and the camera's allowed values."""
        spec = self._spec(name)
        desc = self.vendor.read_desc(self.session, spec)
        return self._state(spec, desc)

    def _state(self, spec: PropertySpec, desc: DevicePropDesc) -> PropertyState:
        allowed_raw = desc.allowed or ()
        return PropertyState(
            name=spec.name,
            label=spec.label,
            code=spec.code,
            value=spec.decode(desc.current_value),
            raw=desc.current_value,
            allowed=tuple(spec.decode(v) for v in allowed_raw),
            writable=desc.get_set == 1,
            spec=spec,
        )

    def properties(self) -> dict[str, PropertyState]:
        """Every setting the driver module exposes (exposure time, f-number, ISO...)."""
        return {name: self.read_property(name) for name in self.vendor.properties}

    def get(self, name: str) -> Any:
        """Current value of a setting (``Fraction`` seconds, float f-number, int ISO)."""
        spec = self._spec(name)
        desc = self.vendor.read_desc(self.session, spec)
        return spec.decode(desc.current_value)

    def allowed(self, name: str) -> tuple[Any, ...]:
        """The camera's allowed values of a setting, as user values."""
        return self.read_property(name).allowed

    @property
    def exposure_time(self) -> Any:
        """Exposure time in seconds, exact (``Fraction(code, 10000)``)."""
        return self.get("exposure_time")

    @property
    def f_number(self) -> Any:
        """Aperture f-number."""
        return self.get("f_number")

    @property
    def iso(self) -> Any:
        """ISO speed."""
        return self.get("iso")

    def set(self, name: str, value: Any) -> SetResult:
        """Set a setting to the allowed value nearest ``value`` (in stops); say which.

        Raises :class:`rig.errors.LimitError` when the setting is read-only (mode dial
        not on M) or a named value (``bulb``, ``auto``) is not offered. An exposure
        longer than the body's longest timed one is made in bulb where the module
        supports it (Canon EOS: BulbStart/BulbEnd timed by the host).
        """
        spec = self._spec(name)
        requested = spec.parse(value)
        session, vendor = self.session, self.vendor
        desc = vendor.read_desc(session, spec)
        if desc.get_set != 1:
            raise LimitError(
                f"camera {session.device}: {spec.label.lower()} is read-only right now; "
                "turn the mode dial to M (manual) and retry"
            )
        long_exposure = getattr(vendor, "long_exposure", None)
        if long_exposure is not None and name == "exposure_time":
            planned = long_exposure(session, spec, desc, requested)
            if planned is not None:
                return planned
        raw, off = self._snap(spec, desc, requested)
        vendor.write_value(session, spec, desc, raw)
        applied_raw = vendor.read_value(session, spec, desc)
        applied = spec.decode(applied_raw)
        if applied_raw != raw:
            log.warning(
                "%s: asked for %s, camera kept %s",
                session.device,
                spec.format(spec.decode(raw)),
                spec.format(applied),
            )
            off = _distance(spec, requested, applied)
        result = SetResult(spec.name, requested, applied, int(applied_raw), off)
        if not result.exact:
            log.info(
                "%s: %s %s snapped to %s",
                session.device,
                spec.label,
                spec.format(requested),
                spec.format(applied),
            )
        return result

    def set_exposure(
        self,
        *,
        exposure_time: Any = None,
        f_number: Any = None,
        iso: Any = None,
    ) -> list[SetResult]:
        """Set any of exposure time, f-number and ISO; return what each became."""
        results = []
        for name, value in (("exposure_time", exposure_time), ("f_number", f_number), ("iso", iso)):
            if value is not None:
                results.append(self.set(name, value))
        return results

    def _snap(self, spec: PropertySpec, desc: DevicePropDesc, requested: Any) -> tuple[int, float]:
        allowed = desc.allowed
        if isinstance(requested, str):
            for raw in allowed or ():
                if spec.decode(raw) == requested:
                    return int(raw), 0.0
            raise LimitError(
                f"camera {self.session.device}: {spec.label.lower()} {requested!r} is not "
                f"offered; choose from {self._choices(spec, allowed)}"
            )
        if allowed:
            decoded = [(int(raw), spec.decode(raw)) for raw in allowed]
            numeric = [(r, v) for r, v in decoded if _is_number(v) and v > 0]
            if not numeric and any(_is_number(v) for _, v in decoded):
                numeric = [(r, v) for r, v in decoded if _is_number(v)]
            if not numeric:
                raise LimitError(
                    f"camera {self.session.device}: {spec.label.lower()} offers no numeric "
                    f"value ({self._choices(spec, allowed)})"
                )
            raw, value = min(numeric, key=lambda rv: spec.stops(rv[1], requested))
            return raw, spec.stops(value, requested)
        raw = spec.encode(requested)
        if isinstance(desc.form, RangeForm):
            lo, hi, step = desc.form.minimum, desc.form.maximum, desc.form.step
            raw = min(max(raw, lo), hi)
            if step:
                raw = lo + round((raw - lo) / step) * step
                raw = min(raw, hi)
        return int(raw), _distance(spec, requested, spec.decode(raw))

    @staticmethod
    def _choices(spec: PropertySpec, allowed: Iterable[Any] | None) -> str:
        values = [spec.format(spec.decode(v)) for v in (allowed or ())]
        if len(values) > 12:
            values = [*values[:6], "...", *values[-5:]]
        return ", ".join(values) or "nothing"

    def set_raw_property(self, code: int, value: int) -> int:
        """Set any device property by code to a wire value; return the read-back value.

        For vendor settings without a logical name (image quality 0x5004...). A code the
        driver module knows under a name goes through the module's own operations.
        """
        for spec in self.vendor.properties.values():
            if spec.code == code:
                desc = self.vendor.read_desc(self.session, spec)
                if isinstance(desc.form, EnumForm) and value not in desc.form.values:
                    raise LimitError(
                        f"camera {self.session.device}: {spec.label} does not offer "
                        f"{value}; allowed: {list(desc.form.values)}"
                    )
                self.vendor.write_value(self.session, spec, desc, value)
                return self.vendor.read_value(self.session, spec, desc)
        desc = self.session.get_prop_desc(code)
        if isinstance(desc.form, EnumForm) and value not in desc.form.values:
            raise LimitError(
                f"camera {self.session.device}: {name_of(code)} does not offer {value}; "
                f"allowed: {list(desc.form.values)}"
            )
        self.session.set_prop_value(code, desc.datatype, value)
        return self.session.get_prop_value(code, desc.datatype)

    # ------------------------------------------------------------------ capture
    def raw_format(self) -> int:
        """The RAW ObjectFormat this camera captures, from the vendor's table.

        Canon CR2 0xB103 / CR3 0xB108, Nikon NEF, Sony ARW 0xB101, Fujifilm RAF 0xB103,
        DNG 0x3811 on standard bodies; never UndefinedImage 0x3800.
        """
        return int(self.vendor.raw_format(self.info))

    def _poll_handles(self) -> bool:
        """Whether to read the handle list before this release (see the module doc)."""
        if not getattr(self.vendor, "polls_handles", False):
            return False
        if Op.GET_OBJECT_HANDLES not in set(self.info.operations_supported):
            return False
        return self._added_events_missing or not self._added_events_seen

    def trigger(self, *, object_format: int = 0, timeout: float | None = None) -> list[int]:
        """Fire once; return the handles of every object the shot added.

        Waits for CaptureComplete when the body reports it (so a RAW+JPEG pair yields
        both handles), for as many files as the vendor knows the shot writes, else for
        ObjectAdded plus :data:`PAIR_GRACE` seconds.
        """
        session = self.session
        stale = session.drain_events()
        if stale:
            log.info("%s: discarding %d stale events", session.device, len(stale))
        before: set[int] | None = None
        if self._poll_handles():
            before = set(session.get_object_handles())
        self.vendor.trigger(session, object_format)
        limit = timeout if timeout is not None else session.timeouts.capture
        return self._wait_for_objects(limit, before)

    def _new_handles(self, before: set[int], known: list[int]) -> list[int]:
        """Handles on the card now that were not there before the release (files only)."""
        found = []
        for h in self.session.get_object_handles():
            if h in before or h in known:
                continue
            info = self.vendor.object_info(self.session, h)
            before.add(h)
            if info.object_format == ObjectFormat.ASSOCIATION:
                continue  # a folder the shot created
            self._infos[h] = info
            found.append(h)
        return found

    def _wait_for_objects(self, limit: float, before: set[int] | None = None) -> list[int]:
        session, vendor = self.session, self.vendor
        start = time.monotonic()
        deadline = start + limit
        until = {EventCode.CAPTURE_COMPLETE} if vendor.reports_capture_complete else None
        expected = vendor.files_per_shot()
        interval = float(getattr(vendor, "event_poll_interval", 0.5))
        handles: list[int] = []
        complete = False
        grace_until: float | None = None
        # a body known to send no ObjectAdded is polled from the start
        next_poll = start + (HANDLE_POLL if self._added_events_missing else ADDED_EVENT_GRACE)
        # polled: this shot relies on polling (its files came without ObjectAdded)
        polled = self._added_events_missing
        event_seen = False
        found_by_poll: float | None = None  # when polling first found a file of the shot
        while not complete:
            now = time.monotonic()
            end = deadline if grace_until is None else min(deadline, grace_until)
            if now >= end:
                break
            wait = min(end - now, interval)
            if before is not None and (not handles or found_by_poll is not None):
                wait = min(wait, max(0.0, next_poll - now))
            events: list[Event] = session.wait_events(
                until if grace_until is None else {EventCode.CAPTURE_COMPLETE},
                timeout=wait,
            )
            events = vendor.poll_events(session, events)
            for ev in events:
                if ev.code == EventCode.OBJECT_ADDED and ev.params:
                    event_seen = True
                    self._added_events_seen = True
                    if ev.params[0] not in handles:
                        handles.append(ev.params[0])
                elif ev.code == EventCode.CAPTURE_COMPLETE:
                    complete = True
                elif ev.code == EventCode.STORE_FULL:
                    raise PTPStoreFull(
                        f"camera {session.device}: the card is full; free space on it or let "
                        "rig delete frames after download",
                        code=0x200C,
                        operation=0x100E,
                    )
                else:
                    log.debug("%s: event %s %s", session.device, ev.name, ev.params)
            now = time.monotonic()
            if before is not None and not event_seen and now >= next_poll:
                new = self._new_handles(before, handles)
                if new and found_by_poll is None:
                    found_by_poll = now
                handles.extend(new)
                next_poll = now + HANDLE_POLL
            # a file found by polling may just have beaten its ObjectAdded: conclude that
            # the body sends none only when the event stays away for ADDED_EVENT_GRACE
            if (
                found_by_poll is not None
                and not event_seen
                and not polled
                and now - found_by_poll >= ADDED_EVENT_GRACE
            ):
                if not self._added_events_missing:  # say it once per session
                    log.warning(
                        "%s: the camera sent no ObjectAdded; found the shot's files by "
                        "polling its object list every %g s",
                        session.device,
                        HANDLE_POLL,
                    )
                self._added_events_missing = True
                polled = True
            if expected is not None and len(handles) >= expected:
                break
            # without CaptureComplete to wait for (or from a body that sends no events
            # at all), take what arrives within PAIR_GRACE of the first file
            silent = (polled and not event_seen) or not vendor.reports_capture_complete
            if handles and silent and grace_until is None:
                grace_until = now + PAIR_GRACE
        if not handles:
            raise DeviceTimeout(
                f"camera {session.device} reported no new file within {limit:g} s of the "
                "shutter release; check that it can fire (focus: set the lens to MF; card "
                "present and writable; battery) and retry"
            )
        if until and event_seen and not complete and not (expected and len(handles) >= expected):
            log.warning(
                "%s: no CaptureComplete within %g s; got %d file(s)",
                session.device,
                limit,
                len(handles),
            )
        return handles

    def object_info(self, handle: int) -> ObjectInfo:
        """ObjectInfo of a captured object (cached from the shot when known)."""
        info = self._infos.pop(handle, None)
        return info if info is not None else self.vendor.object_info(self.session, handle)

    def capture(
        self,
        directory: str | os.PathLike[str],
        *,
        raw: bool = False,
        delete: bool = False,
        progress: Progress | None = None,
        timeout: float | None = None,
    ) -> list[DownloadedFile]:
        """Fire once and download every file the shot wrote (both of a RAW+JPEG pair).

        Parameters
        ----------
        directory : path
            Where the files go (created if missing).
        raw : bool
            Ask for the RAW format (InitiateCapture ObjectFormat, ISO 15740 §10.4.14).
        delete : bool
            Delete each file from the card after it is safely on disk.
        progress : callable, optional
            ``progress(bytes_done, total)`` during each download.
        timeout : float, optional
            Seconds to wait for the shot's files (default: the capture timeout, 100 s).
        """
        handles = self.trigger(object_format=self.raw_format() if raw else 0, timeout=timeout)
        files = []
        for handle in handles:
            info = self.object_info(handle)
            if info.object_format == ObjectFormat.ASSOCIATION:
                continue  # a folder the shot created, not a frame
            files.append(self.download(handle, directory, info=info, progress=progress))
        if delete:
            for f in files:
                self.delete(f.handle)
        return files

    def download(
        self,
        handle: int,
        directory: str | os.PathLike[str],
        *,
        name: str | None = None,
        info: ObjectInfo | None = None,
        progress: Progress | None = None,
    ) -> DownloadedFile:
        """Stream one object to ``directory``; return where it went and its SHA-256.

        The bytes go to a temporary file in ``directory``, are fsynced, then renamed to
        the camera's (sanitised) filename, or ``name``; an existing file is never
        overwritten (``-1``, ``-2`` suffixes). On any failure the temporary file is
        removed and nothing else is touched. Once the file is on disk the vendor is told
        (Canon EOS: TransferComplete; Nikon: the SDRAM object is dropped).
        """
        info = info if info is not None else self.object_info(handle)
        ext = _EXTENSIONS.get(info.object_format, ".BIN")
        fallback = f"OBJ_{handle:08X}{ext}"
        final_name = sanitize_filename(
            name if name is not None else info.filename, fallback=fallback
        )
        out = Path(directory)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StorageError(f"cannot create output directory {out}: {exc}") from exc
        size = None if info.object_compressed_size == _UNKNOWN_SIZE else info.object_compressed_size
        sink = _FileSink(out, final_name, progress)
        try:
            # an object of unknown (>= 4 GiB) size gets the timeout of a 4 GiB transfer
            self.vendor.download(self.session, handle, sink, size if size is not None else 1 << 32)
            if size is not None and sink.count != size:
                raise PTPProtocolError(
                    f"camera {self.session.device}: {info.filename!r} should be {size} bytes "
                    f"(ObjectInfo), the camera sent {sink.count}",
                    field="ObjectInfo.object_compressed_size",
                )
            path, digest = sink.finish()
        except BaseException:
            sink.abort()
            raise
        self.vendor.finish_download(self.session, handle)
        return DownloadedFile(
            handle=handle,
            path=path,
            camera_filename=info.filename,
            sha256=digest,
            size=sink.count,
            object_format=int(info.object_format),
            info=info,
        )

    def read(self, handle: int, sink: DataSink, *, size: int) -> None:
        """Read an object into ``sink`` the vendor's way, without releasing it.

        For a look at a shot before it is saved (metering a JPEG): a Canon EOS shot held
        for the PC stays held until :meth:`download` has it on disk.
        """
        self.vendor.download(self.session, handle, sink, size)

    def delete(self, handle: int) -> None:
        """Delete an object from the card (the vendor's way; see ``Vendor.delete``)."""
        self.vendor.delete(self.session, handle)

    # ------------------------------------------------------------------ live view
    def liveview_start(self) -> None:
        """Start live view (Canon EVF to PC, Nikon StartLiveView, Sony's live handle).

        Raises :class:`~drivers.ptp.vendors.generic.LiveViewUnsupported` on a body or
        module without live view.
        """
        self.vendor.liveview_start(self.session)

    def liveview_frame(self) -> bytes:
        """One live-view frame as JPEG bytes."""
        return self.vendor.liveview_frame(self.session)

    def liveview_stop(self) -> None:
        """Stop live view."""
        self.vendor.liveview_stop(self.session)


def _is_number(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def _distance(spec: PropertySpec, a: Any, b: Any) -> float:
    try:
        return spec.stops(a, b)
    except (TypeError, ValueError, ZeroDivisionError):
        return 0.0 if a == b else float("inf")


__all__ = [
    "ADDED_EVENT_GRACE",
    "HANDLE_POLL",
    "PAIR_GRACE",
    "Camera",
    "DownloadedFile",
    "Progress",
    "PropertyState",
    "SetResult",
    "sanitize_filename",
]

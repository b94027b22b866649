"""The standard PTP vendor: ISO 15740 properties and InitiateCapture, nothing else.

Also defines what every vendor module provides (:class:`Vendor`) and how a camera
property maps between wire codes and user values (:class:`PropertySpec`).

Standard properties (ISO 15740 §13.5):

- ExposureTime 0x500D, u32 in units of 0.1 ms: the value is kept exact as
  ``Fraction(code, 10000)`` seconds; 0xFFFFFFFF is bulb (Nikon, libgphoto2
  ``_get_ExpTime``);
- FNumber 0x5007, u16 f-number x 100;
- ExposureIndex 0x500F, u16 ISO speed; 0xFFFF is auto ISO on bodies that offer it;
- ExposureBiasCompensation 0x5010, i16 in units of 0.001 EV.

Snapping a requested value to an allowed one uses the distance in stops,
``|log2(a / b)|`` (an f-number's stop is a factor of sqrt 2, so its distance uses
``2 log2``).
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable
from fractions import Fraction
from typing import TYPE_CHECKING, Any, Protocol

from drivers.ptp.codec import DeviceInfo, DevicePropDesc, ObjectInfo
from drivers.ptp.constants import EventCode, ObjectFormat, OperationCode, PropertyCode, name_of
from rig.errors import ConfigError, LimitError

if TYPE_CHECKING:
    from drivers.ptp.session import Session
    from drivers.ptp.transport import DataSink, Event

BULB = "bulb"
AUTO = "auto"
_BULB_CODE = 0xFFFFFFFF
_AUTO_ISO_CODE = 0xFFFF


@dataclasses.dataclass(frozen=True)
class PropertySpec:
    """How one camera setting maps between its wire code and the user's value.

    Attributes
    ----------
    name : str
        Logical name used by the camera API and CLI (``exposure_time``).
    code : int
        Device property code.
    label : str
        Heading for tables (``Exposure time``).
    decode : callable
        Wire value -> user value (``Fraction`` seconds, float f-number, int ISO, or a
        string such as ``"bulb"``).
    parse : callable
        User text or number -> user value; raises :class:`rig.errors.ConfigError`.
    format : callable
        User value -> display text (``1/250 s``, ``f/8``, ``ISO 100``).
    stops : callable
        Distance in stops between two numeric user values (for snapping).
    encode : callable
        Numeric user value -> nearest wire value (for range forms and form-less
        properties; enumerations are snapped by :attr:`stops` on decoded values).
    """

    name: str
    code: int
    label: str
    decode: Callable[[Any], Any]
    parse: Callable[[Any], Any]
    format: Callable[[Any], str]
    stops: Callable[[Any, Any], float]
    encode: Callable[[Any], int]


class Vendor(Protocol):
    """What a vendor module provides to :class:`drivers.ptp.camera.Camera`.

    :class:`GenericVendor` implements every method with the standard ISO 15740
    operations; a vendor module subclasses it and replaces what its bodies do
    differently (Canon EOS: properties from the GetEvent stream, release by
    RemoteReleaseOn; Nikon: capture to SDRAM; Sony: SDIO control).
    """

    #: human name of the driver module (``Canon EOS``)
    name: str
    #: short key used on the command line and in session.json (``canon-eos``)
    key: str
    #: the maker recognised from DeviceInfo (``Canon``), ``""`` when none
    maker: str
    #: one line saying why a recognised body is not driven by a vendor module, or None
    unsupported: str | None
    properties: dict[str, PropertySpec]
    #: whether the body reports CaptureComplete (0x400D) after the last ObjectAdded
    reports_capture_complete: bool

    def prepare(self, session: Session) -> None:
        """Set the body up after OpenSession (Canon: SetRemoteMode, SetEventMode)."""
        ...

    def read_desc(self, session: Session, spec: PropertySpec) -> DevicePropDesc:
        """The property's current value, datatype, writability and allowed values."""
        ...

    def read_value(self, session: Session, spec: PropertySpec, desc: DevicePropDesc) -> Any:
        """The property's wire value as the body reports it now (after a write)."""
        ...

    def write_value(
        self, session: Session, spec: PropertySpec, desc: DevicePropDesc, raw: Any
    ) -> None:
        """Send a new wire value for the property."""
        ...

    def trigger(self, session: Session, object_format: int = 0) -> None:
        """Start one capture (standard: InitiateCapture; Canon: RemoteReleaseOn/Off).

        ``object_format`` 0 lets the body choose (its image-quality setting); a format
        code (0x3811 DNG) asks for that file, where the body honours it.
        """
        ...

    def poll_events(self, session: Session, pushed: list[Event]) -> list[Event]:
        """The events to act on while waiting for a shot's files.

        ``pushed`` are the events the transport delivered (interrupt endpoint, PTP/IP
        event channel); a vendor adds the ones its body only reports when asked
        (Canon GetEvent, Nikon CheckEvent) and turns vendor events into ObjectAdded.
        """
        ...

    def files_per_shot(self) -> int | None:
        """Files one release writes when the body's settings say so (RAW+JPEG: 2)."""
        ...

    def object_info(self, session: Session, handle: int) -> ObjectInfo:
        """ObjectInfo of a captured object (a vendor may know it from its events)."""
        ...

    def download(self, session: Session, handle: int, sink: DataSink, size: int) -> None:
        """Stream the object into ``sink`` (standard: GetObject)."""
        ...

    def finish_download(self, session: Session, handle: int) -> None:
        """What the body needs once an object is safely on disk (Canon TransferComplete)."""
        ...

    def delete(self, session: Session, handle: int) -> None:
        """Delete a captured object from the card (standard: DeleteObject)."""
        ...

    def raw_format(self, info: DeviceInfo) -> int:
        """The RAW ObjectFormat this body writes; LimitError when it has none."""
        ...

    def capabilities(self) -> dict[str, Any]:
        """What the module can do with this body, for ``rig camera info``."""
        ...

    def liveview_start(self, session: Session) -> None:
        """Start live view output to the host; LiveViewUnsupported if the body has none."""
        ...

    def liveview_frame(self, session: Session) -> bytes:
        """One live-view JPEG."""
        ...

    def liveview_stop(self, session: Session) -> None:
        """Stop live view."""
        ...


class LiveViewUnsupported(LimitError):
    """The camera (or its driver module) offers no live view over PTP."""


# --------------------------------------------------------------------------- values


_TIME = re.compile(r"^\s*(\d+(?:\.\d*)?|\.\d+)\s*(?:/\s*(\d+(?:\.\d*)?))?\s*(s|sec|\"|'')?\s*$")


def parse_exposure_time(value: Any) -> Fraction | str:
    """Parse ``1/250``, ``0.5``, ``2``, ``30s``, ``30"``, a number, or ``bulb`` into seconds.

    Fractions stay exact: ``"1/3"`` is ``Fraction(1, 3)``, not 0.333.
    """
    if isinstance(value, Fraction | int) and not isinstance(value, bool):
        t = Fraction(value)
    elif isinstance(value, float):
        t = Fraction(value).limit_denominator(1_000_000)
    else:
        text = str(value).strip().lower()
        if text == BULB:
            return BULB
        m = _TIME.match(text)
        if not m:
            raise ConfigError(
                f"exposure time {value!r} is not a duration; write seconds like 1/250, "
                "0.5, 2 or 30s"
            )
        t = Fraction(m[1])
        if m[2] is not None:
            den = Fraction(m[2])
            if den == 0:
                raise ConfigError(f"exposure time {value!r} divides by zero")
            t /= den
    if t <= 0:
        raise ConfigError(f"exposure time {value!r} must be longer than 0 s")
    return t


#: shutter speeds as cameras mark them (third- and half-stop scales, 1/8000 s to 30 s)
MARKED_SHUTTER_SPEEDS: tuple[str, ...] = (
    "1/8000", "1/6400", "1/6000", "1/5000", "1/4000", "1/3200", "1/3000", "1/2500",
    "1/2000", "1/1600", "1/1500", "1/1250", "1/1000", "1/800", "1/750", "1/640", "1/500",
    "1/400", "1/350", "1/320", "1/250", "1/200", "1/180", "1/160", "1/125", "1/100",
    "1/90", "1/80", "1/60", "1/50", "1/45", "1/40", "1/30", "1/25", "1/20", "1/15",
    "1/13", "1/10", "1/8", "1/6", "1/5", "1/4", "0.3", "0.4", "0.5", "0.6", "0.7",
    "0.8", "1", "1.3", "1.5", "1.6", "2", "2.5", "3", "3.2", "4", "5", "6", "8", "10",
    "12", "13", "15", "20", "25", "30",
)  # fmt: skip
_MARKED = tuple((math.log2(Fraction(s)), s) for s in MARKED_SHUTTER_SPEEDS)
#: a time within this many stops of a marked speed is shown as that mark (a body that
#: reports 62 units of 0.1 ms for its 1/160 setting); tighter than half the 0.093-stop
#: gap between neighbouring third- and half-stop marks (1/1500 and 1/1600)
MARK_TOLERANCE_STOPS = 0.07


def format_exposure_time(t: Any) -> str:
    """An exposure time as photographers write it: ``1/160``, ``1/4``, ``0.8"``, ``2"``.

    A time within :data:`MARK_TOLERANCE_STOPS` of a marked shutter speed is shown as
    that mark (ExposureTime 62, i.e. 6.2 ms, is the body's 1/160); an exact unit
    fraction as itself (``1/3``); any other time below 0.3 s as ``1/N`` with N
    rounded, longer ones in seconds with the seconds mark (``45"``). Names (``bulb``) are
    shown as they are. The exact value is never lost: this is display only.
    """
    if isinstance(t, int) and not isinstance(t, bool):
        t = Fraction(t)
    if not isinstance(t, Fraction):
        return str(t)
    if t <= 0:
        return str(t)
    x = math.log2(t.numerator) - math.log2(t.denominator)
    mark, label = min(_MARKED, key=lambda m: abs(m[0] - x))
    if abs(mark - x) <= MARK_TOLERANCE_STOPS:
        return label if "/" in label else f'{label}"'
    if t.numerator == 1 and t.denominator < 10**7:
        return f"1/{t.denominator}"
    if t < Fraction(3, 10):
        inverse = 1 / t
        return f"1/{round(inverse)}" if inverse < 10**7 else f"1/{float(inverse):.3g}"
    if t < 1000:
        return f'{float(t):.3g}"'
    return f'{float(t):.0f}"' if t < 10**7 else f'{float(t):.3g}"'


def decode_exposure_time(code: int) -> Fraction | str:
    """ExposureTime 0x500D wire value (0.1 ms units) -> exact seconds, or ``"bulb"``."""
    if code == _BULB_CODE:
        return BULB
    return Fraction(int(code), 10000)


def parse_f_number(value: Any) -> float:
    """``8``, ``5.6``, ``f/5.6``, ``F8`` -> the f-number as a float."""
    text = str(value).strip().lower().removeprefix("f/").removeprefix("f")
    try:
        f = float(text)
    except ValueError:
        raise ConfigError(f"f-number {value!r} is not a number; write 8 or f/5.6") from None
    if not f > 0 or not math.isfinite(f):
        raise ConfigError(f"f-number {value!r} must be a positive number")
    return f


def parse_iso(value: Any) -> int | str:
    """``100``, ``ISO 400`` or ``auto`` -> the ISO speed."""
    text = str(value).strip().lower().removeprefix("iso").strip()
    if text == AUTO:
        return AUTO
    try:
        f = float(text)
    except ValueError:
        raise ConfigError(f"ISO {value!r} is not a number; write 100 or 400") from None
    if not f > 0 or not math.isfinite(f) or f != int(f):
        raise ConfigError(f"ISO {value!r} must be a positive whole number")
    return int(f)


def parse_ev(value: Any) -> float:
    """``+1``, ``-0.7``, ``1/3``, ``-2/3 EV`` -> exposure compensation in EV."""
    text = str(value).strip().lower().removesuffix("ev").strip()
    sign = -1.0 if text.startswith("-") else 1.0
    body = text.lstrip("+-").strip()
    try:
        ev = float(Fraction(body))
    except (ValueError, ZeroDivisionError):
        raise ConfigError(
            f"exposure compensation {value!r} is not a number of stops; write +1, -0.7 or 1/3"
        ) from None
    if not math.isfinite(ev) or ev > 10:
        raise ConfigError(f"exposure compensation {value!r} is outside +/-10 EV")
    return sign * ev


def format_ev(ev: Any) -> str:
    """``+0.7 EV``, ``-1 EV``, ``0 EV``."""
    if not isinstance(ev, int | float):
        return str(ev)
    return f"{ev:+.2g} EV" if ev else "0 EV"


def _ev_distance(a: Any, b: Any) -> float:
    return abs(float(a) - float(b))


def _log_stops(a: Any, b: Any) -> float:
    return abs(math.log2(float(a) / float(b)))


def _aperture_stops(a: Any, b: Any) -> float:
    return 2 * abs(math.log2(float(a) / float(b)))


STANDARD_PROPERTIES: dict[str, PropertySpec] = {
    "exposure_time": PropertySpec(
        name="exposure_time",
        code=PropertyCode.EXPOSURE_TIME,
        label="Exposure time",
        decode=decode_exposure_time,
        parse=parse_exposure_time,
        format=format_exposure_time,
        stops=_log_stops,
        encode=lambda t: max(1, round(Fraction(t) * 10000)),
    ),
    "f_number": PropertySpec(
        name="f_number",
        code=PropertyCode.F_NUMBER,
        label="F-number",
        decode=lambda code: round(int(code) / 100, 2),
        parse=parse_f_number,
        format=lambda f: f"f/{f:g}" if isinstance(f, float | int) else str(f),
        stops=_aperture_stops,
        encode=lambda f: round(float(f) * 100),
    ),
    "iso": PropertySpec(
        name="iso",
        code=PropertyCode.EXPOSURE_INDEX,
        label="ISO",
        decode=lambda code: AUTO if code == _AUTO_ISO_CODE else int(code),
        parse=parse_iso,
        format=lambda iso: f"ISO {iso}" if isinstance(iso, int) else str(iso),
        stops=_log_stops,
        encode=int,
    ),
    "exposure_compensation": PropertySpec(
        name="exposure_compensation",
        code=PropertyCode.EXPOSURE_BIAS_COMPENSATION,
        label="Exposure compensation",
        decode=lambda code: round(int(code) / 1000, 3),
        parse=parse_ev,
        format=format_ev,
        stops=_ev_distance,
        encode=lambda ev: round(float(ev) * 1000),
    ),
}


def _same(a: Any, b: Any) -> float:
    return 0.0 if a == b else float("inf")


def named_spec(
    name: str, code: int, label: str, table: dict[int, str], aliases: dict[str, str]
) -> PropertySpec:
    """A setting whose values are names (image formats): wire code <-> table name.

    ``aliases`` maps short spellings (``raw+jpeg``) to table names; matching ignores
    case and spaces.
    """

    def key(text: Any) -> str:
        return "".join(str(text).lower().split())

    by_key = {key(v): v for v in table.values()}
    by_key.update({key(a): v for a, v in aliases.items()})

    def parse(value: Any) -> str:
        found = by_key.get(key(value))
        if found is None:
            raise ConfigError(
                f"{label.lower()} {value!r}: choose one of {', '.join(table.values())}"
            )
        return found

    def encode(value: Any) -> int:
        for c, text in table.items():
            if text == value:
                return c
        raise ConfigError(f"{label.lower()} {value!r} has no code")

    return PropertySpec(
        name, code, label, lambda c: table.get(int(c), f"0x{int(c):04X}"), parse, str,
        _same, encode,
    )  # fmt: skip


#: ObjectFormats that are never a camera's RAW file
_NOT_RAW = frozenset(
    {
        ObjectFormat.UNDEFINED_IMAGE,
        ObjectFormat.EXIF_JPEG,
        ObjectFormat.JFIF,
        ObjectFormat.ASSOCIATION,
        ObjectFormat.UNDEFINED,
        ObjectFormat.TIFF,
        ObjectFormat.PNG,
        ObjectFormat.BMP,
        ObjectFormat.GIF,
    }
)


class GenericVendor:
    """Standard ISO 15740 behaviour; the fallback for every VendorExtensionID.

    Parameters
    ----------
    info : DeviceInfo
        The body's DeviceInfo.
    maker : str
        Maker recognised from DeviceInfo (``Fujifilm``) when no module drives it.
    unsupported : str, optional
        One line saying what a recognised body needs that this module lacks.
    """

    name = "generic PTP"
    key = "generic"
    #: read the object handle list around a release when ObjectAdded may not come
    polls_handles = True
    #: seconds between two looks for the shot's files while waiting
    event_poll_interval = 0.5
    #: vendor names of vendor operation codes, for messages
    names: dict[int, str] = {}  # noqa: RUF012 - read-only class table

    def __init__(
        self, info: DeviceInfo, *, maker: str = "", unsupported: str | None = None
    ) -> None:
        self.info = info
        self.maker = maker
        self.unsupported = unsupported
        self.operations = frozenset(int(c) for c in info.operations_supported)
        supported = set(info.device_properties_supported)
        self.properties = {
            k: spec for k, spec in STANDARD_PROPERTIES.items() if spec.code in supported
        }
        self.reports_capture_complete = EventCode.CAPTURE_COMPLETE in set(info.events_supported)

    def supports(self, op: int) -> bool:
        """Whether DeviceInfo lists operation ``op``."""
        return int(op) in self.operations

    # ------------------------------------------------------------------ session
    def prepare(self, session: Session) -> None:
        """Nothing to do for a standard body."""

    # ------------------------------------------------------------------ properties
    def read_desc(self, session: Session, spec: PropertySpec) -> DevicePropDesc:
        """GetDevicePropDesc (0x1014)."""
        return session.get_prop_desc(spec.code)

    def read_value(self, session: Session, spec: PropertySpec, desc: DevicePropDesc) -> Any:
        """GetDevicePropValue (0x1015)."""
        return session.get_prop_value(spec.code, desc.datatype)

    def write_value(
        self, session: Session, spec: PropertySpec, desc: DevicePropDesc, raw: Any
    ) -> None:
        """SetDevicePropValue (0x1016)."""
        session.set_prop_value(spec.code, desc.datatype, raw)

    # ------------------------------------------------------------------ capture
    def trigger(self, session: Session, object_format: int = 0) -> None:
        """InitiateCapture (0x100E) to the default storage, in ``object_format``."""
        session.initiate_capture(0, object_format)

    def poll_events(self, session: Session, pushed: list[Event]) -> list[Event]:
        """Standard bodies push every event on the interrupt endpoint / event channel."""
        return pushed

    def files_per_shot(self) -> int | None:
        """Unknown for a standard body: wait for CaptureComplete or a short grace."""
        return None

    def object_info(self, session: Session, handle: int) -> ObjectInfo:
        """GetObjectInfo (0x1008)."""
        return session.get_object_info(handle)

    def download(self, session: Session, handle: int, sink: DataSink, size: int) -> None:
        """GetObject (0x1009) streamed into ``sink``."""
        session.get_object(handle, sink, size=size)

    def finish_download(self, session: Session, handle: int) -> None:
        """Nothing: the file stays on the card."""

    def delete(self, session: Session, handle: int) -> None:
        """DeleteObject 0x100B."""
        session.delete_object(handle)

    def raw_format(self, info: DeviceInfo) -> int:
        """DNG when offered, else the first capture format that is not JPEG or undefined.

        UndefinedImage (0x3800) is never a RAW choice: bodies list it for "anything",
        and InitiateCapture with it is answered InvalidObjectFormatCode.
        """
        formats = [int(f) for f in info.capture_formats]
        if ObjectFormat.DNG in formats:
            return int(ObjectFormat.DNG)
        for f in formats:
            if f not in _NOT_RAW:
                return f
        shown = ", ".join(name_of(f) for f in formats) or "none"
        raise LimitError(
            f"camera {info.manufacturer} {info.model} lists no RAW capture format "
            f"({shown}); shoot JPEG"
        )

    def capabilities(self) -> dict[str, Any]:
        """Settable exposure, capture, RAW and live view as this module sees the body."""
        settable = sorted(self.properties)
        try:
            raw = name_of(self.raw_format(self.info))
        except LimitError:
            raw = None
        return {
            "exposure": settable,
            "capture": self.supports(OperationCode.INITIATE_CAPTURE),
            "raw": raw,
            "liveview": False,
        }

    # ------------------------------------------------------------------ live view
    def liveview_start(self, session: Session) -> None:
        """Standard PTP has no live view; say so plainly."""
        raise LiveViewUnsupported(
            f"camera {session.device}: live view is not available over standard PTP "
            f"(driver module {self.name}); frame the ball through the viewfinder or "
            "the camera's own screen"
        )

    def liveview_frame(self, session: Session) -> bytes:
        """Unsupported (see :meth:`liveview_start`)."""
        self.liveview_start(session)
        return b""

    def liveview_stop(self, session: Session) -> None:
        """Nothing to stop."""


__all__ = [
    "AUTO",
    "BULB",
    "MARKED_SHUTTER_SPEEDS",
    "STANDARD_PROPERTIES",
    "GenericVendor",
    "LiveViewUnsupported",
    "PropertySpec",
    "Vendor",
    "decode_exposure_time",
    "format_ev",
    "format_exposure_time",
    "named_spec",
    "parse_ev",
    "parse_exposure_time",
    "parse_f_number",
    "parse_iso",
]

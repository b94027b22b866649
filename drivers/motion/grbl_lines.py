"""Parse every line a GRBL 1.1 controller may send.

Reference: GRBL 1.1 interface document (gnea/grbl ``doc/markdown/interface.md``). Lines are
``ok``, ``error:N``, ``ALARM:N``, the welcome banner ``Grbl 1.1h ['$' for help]``, push
messages in brackets (``[MSG:...]``, ``[GC:...]``, ``[HLP:...]``, ``[PRB:...]``,
``[VER:...]``, ``[OPT:...]``, ``[echo:...]``, ``[G54:...]``...), settings ``$N=V``,
startup-line echoes ``>...:ok`` and status reports ``<State|field|field...>``.

A status report carries the fields selected by ``$10`` (``MPos`` or ``WPos``, ``Bf``) and
those GRBL adds on its own (``FS``/``F``, ``Ln``, ``WCO``, ``Ov``, ``Pn``, ``A``). ``WPos =
MPos - WCO`` (interface.md); when a report carries only one of them the other is derived
from the last ``WCO`` seen.
"""

from __future__ import annotations

import dataclasses
import re

from rig.errors import ProtocolError

AXIS_LETTERS = "XYZABC"
STATES = ("Idle", "Run", "Hold", "Jog", "Alarm", "Door", "Check", "Home", "Sleep")

_NUMBER = re.compile(r"^-?\d+(\.\d+)?$")
_BANNER = re.compile(r"^Grbl (\d+\.\d+[a-z]?) \['\$' for help\]$")
_OTHER_BANNER = re.compile(r"^(Grbl|GrblHAL|grblHAL)\b")


@dataclasses.dataclass(frozen=True)
class Status:
    """One status report (positions in controller units, i.e. the profile's user units).

    Attributes
    ----------
    state : str
        One of :data:`STATES`.
    substate : int or None
        ``Hold:0``/``Hold:1``, ``Door:0..3``.
    mpos, wpos : dict
        Axis letter -> machine / work position.
    wco : dict or None
        Work coordinate offset when this report carried one.
    feed : float or None
        Current feed rate (units/min) from ``FS:`` or ``F:``.
    spindle : float or None
        Spindle speed from ``FS:``.
    planner_free, rx_free : int or None
        ``Bf:`` free planner blocks and free receive-buffer bytes.
    line_number : int or None
        ``Ln:``.
    pins : str
        ``Pn:`` input pins active (``XYZPDHRS``), empty when none.
    overrides : tuple or None
        ``Ov:`` feed, rapid, spindle override percentages.
    accessories : str
        ``A:`` accessory state.
    raw : str
        The line as received.
    """

    state: str
    substate: int | None
    mpos: dict[str, float]
    wpos: dict[str, float]
    wco: dict[str, float] | None = None
    feed: float | None = None
    spindle: float | None = None
    planner_free: int | None = None
    rx_free: int | None = None
    line_number: int | None = None
    pins: str = ""
    overrides: tuple[int, int, int] | None = None
    accessories: str = ""
    raw: str = ""


@dataclasses.dataclass(frozen=True)
class Ok:
    """``ok``."""


@dataclasses.dataclass(frozen=True)
class Error:
    """``error:N``."""

    code: int


@dataclasses.dataclass(frozen=True)
class Alarm:
    """``ALARM:N``."""

    code: int


@dataclasses.dataclass(frozen=True)
class Banner:
    """Welcome line after a reset, e.g. ``Grbl 1.1h ['$' for help]``."""

    version: str
    text: str


@dataclasses.dataclass(frozen=True)
class Feedback:
    """A bracketed push message: ``[KIND:body]`` (``MSG``, ``GC``, ``PRB``, ``VER``...)."""

    kind: str
    body: str


@dataclasses.dataclass(frozen=True)
class Setting:
    """A ``$N=V`` line from ``$$``."""

    number: int
    value: float


@dataclasses.dataclass(frozen=True)
class StartupEcho:
    """``>G54G20:ok``: a startup line GRBL ran after reset."""

    text: str


Message = Status | Ok | Error | Alarm | Banner | Feedback | Setting | StartupEcho


def _floats(text: str, raw: str) -> list[float]:
    parts = text.split(",")
    if not parts or not all(_NUMBER.match(p) for p in parts):
        raise ProtocolError(f"malformed number list {text!r} in status report {raw!r}")
    return [float(p) for p in parts]


def _axes(values: list[float]) -> dict[str, float]:
    return dict(zip(AXIS_LETTERS, values, strict=False))


def parse_status(raw: str, last_wco: dict[str, float] | None = None) -> Status:
    """Parse ``<State|MPos:...|...>``; raise ProtocolError when it is malformed."""
    if not (raw.startswith("<") and raw.endswith(">")):
        raise ProtocolError(f"status report not enclosed in <>: {raw!r}")
    fields = raw[1:-1].split("|")
    head = fields[0]
    name, _, sub = head.partition(":")
    if name not in STATES:
        raise ProtocolError(f"unknown machine state {head!r} in status report {raw!r}")
    substate = None
    if sub:
        if not sub.isdigit():
            raise ProtocolError(f"malformed sub-state {head!r} in status report {raw!r}")
        substate = int(sub)
    out: dict[str, object] = {}
    mpos = wpos = wco = None
    for field in fields[1:]:
        key, sep, value = field.partition(":")
        if not sep:
            raise ProtocolError(f"status field without ':' ({field!r}) in {raw!r}")
        if key == "MPos":
            mpos = _axes(_floats(value, raw))
        elif key == "WPos":
            wpos = _axes(_floats(value, raw))
        elif key == "WCO":
            wco = _axes(_floats(value, raw))
        elif key == "Bf":
            vals = _floats(value, raw)
            if len(vals) != 2:
                raise ProtocolError(f"Bf needs two values in {raw!r}")
            out["planner_free"], out["rx_free"] = int(vals[0]), int(vals[1])
        elif key == "FS":
            vals = _floats(value, raw)
            if len(vals) != 2:
                raise ProtocolError(f"FS needs two values in {raw!r}")
            out["feed"], out["spindle"] = vals
        elif key == "F":
            out["feed"] = _floats(value, raw)[0]
        elif key == "Ln":
            if not value.isdigit():
                raise ProtocolError(f"malformed Ln in {raw!r}")
            out["line_number"] = int(value)
        elif key == "Pn":
            if not re.fullmatch(r"[XYZABCPDHRS]*", value):
                raise ProtocolError(f"malformed Pn in {raw!r}")
            out["pins"] = value
        elif key == "Ov":
            vals = _floats(value, raw)
            if len(vals) != 3:
                raise ProtocolError(f"Ov needs three values in {raw!r}")
            out["overrides"] = (int(vals[0]), int(vals[1]), int(vals[2]))
        elif key == "A":
            out["accessories"] = value
        # unknown fields (grblHAL extensions) are ignored: the interface doc allows new ones
    if mpos is None and wpos is None:
        raise ProtocolError(f"status report without MPos or WPos: {raw!r}")
    offset = wco if wco is not None else last_wco
    if mpos is None:
        assert wpos is not None
        mpos = {k: v + (offset or {}).get(k, 0.0) for k, v in wpos.items()}
    elif wpos is None:
        wpos = {k: v - (offset or {}).get(k, 0.0) for k, v in mpos.items()}
    return Status(state=name, substate=substate, mpos=mpos, wpos=wpos, wco=wco, raw=raw, **out)  # type: ignore[arg-type]


def parse_line(raw: str, last_wco: dict[str, float] | None = None) -> Message:
    """Classify and parse one line (without its line ending); ProtocolError if garbage."""
    line = raw.strip()
    if line == "ok":
        return Ok()
    if line.startswith("<"):
        return parse_status(line, last_wco)
    if line.startswith("error:"):
        code = line[6:]
        if not code.isdigit():
            raise ProtocolError(f"malformed error line {line!r}")
        return Error(int(code))
    if line.startswith("ALARM:"):
        code = line[6:]
        if not code.isdigit():
            raise ProtocolError(f"malformed alarm line {line!r}")
        return Alarm(int(code))
    if line.startswith("[") and line.endswith("]"):
        kind, sep, body = line[1:-1].partition(":")
        if not sep or not kind.isalnum():
            raise ProtocolError(f"malformed feedback line {line!r}")
        return Feedback(kind, body)
    if line.startswith("$") and "=" in line:
        key, _, value = line[1:].partition("=")
        if key.isdigit() and _NUMBER.match(value):
            return Setting(int(key), float(value))
        raise ProtocolError(f"malformed setting line {line!r}")
    if line.startswith(">") and line.endswith(":ok"):
        return StartupEcho(line[1:-3])
    m = _BANNER.match(line)
    if m:
        return Banner(m.group(1), line)
    if _OTHER_BANNER.match(line):
        return Banner(line.split()[1] if len(line.split()) > 1 else "", line)
    raise ProtocolError(f"unrecognised line {line!r}")

"""Plans: generators of steps that the session runner executes, journals and resumes.

A plan is a generator function. It yields :class:`Move`, :class:`Settle`,
:class:`Meter` and :class:`Expose` steps; the runner executes each and sends the
result back into the generator (a :class:`Meter` step receives the chosen bracket, as
in Bluesky's ``yield from`` plan stubs). Saving is not a step of its own: every
:class:`Expose` is downloaded, fsynced, hashed and journaled by the runner, which may
overlap that download with the next move.

Positions are named (``here``, ``az090``, ``r01c02``): a frame lives at
``frames/<position>/<index>.<ext>``, and a position name must be stable across runs of
the same plan so that ``rig resume`` can tell what is already there.

Write your own plan like this::

    def my_plan():
        for az in (0, 120, 240):
            pos = f"az{az:03d}"
            yield Move(pos, {"azimuth": az})
            yield Settle(pos)
            exposures = yield Meter(pos, Auto())
            for k, exposure in enumerate(exposures):
                yield Expose(pos, k, exposure)

and run it with ``rig capture plan my_plans.py:my_plan OUT --camera ... [--param k=v]``.
Every exposure time a plan asks for is checked against the camera: within 1/3 stop of
one of its settings it is snapped (with a note), farther off it is refused with the
camera's range; two times shot alike in one bracket are refused.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Generator, Mapping, Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

from rig.errors import ConfigError
from rig.exposure import (
    ExposureRange,
    ev_time,
    format_ev,
    format_time,
    snap_bracket,
    snap_time,
)

_POSITION = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


@dataclass(frozen=True)
class Exposure:
    """One exposure: exact time in seconds; f-number and ISO (None = leave as set)."""

    exposure_time: Fraction
    f_number: float | None = None
    iso: int | None = None

    def describe(self) -> str:
        """``1/250 f/8 ISO 100``, ``2" f/8`` (the time as photographers write it)."""
        parts = [format_time(self.exposure_time)]
        if self.f_number:
            parts.append(f"f/{self.f_number:g}")
        if self.iso:
            parts.append(f"ISO {self.iso}")
        return " ".join(parts)

    def as_json(self) -> dict[str, Any]:
        """JSON form (time as an exact fraction string)."""
        return {
            "exposure_time": str(Fraction(self.exposure_time)),
            "f_number": self.f_number,
            "iso": self.iso,
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Exposure:
        """Inverse of :meth:`as_json`."""
        return cls(Fraction(d["exposure_time"]), d.get("f_number"), d.get("iso"))


def _check_position(name: str) -> str:
    if not _POSITION.match(name):
        raise ConfigError(
            f"position name {name!r} must be 1-64 letters, digits, '-' or '_' (it names a folder)"
        )
    return name


@dataclass(frozen=True)
class Move:
    """Move the rig to ``target`` (logical axes: azimuth in degrees, x/y in mm)."""

    position: str
    target: Mapping[str, float]

    def __post_init__(self) -> None:
        _check_position(self.position)


@dataclass(frozen=True)
class Settle:
    """Wait until the rig has truly stopped (the motion driver's settled rule)."""

    position: str


@dataclass(frozen=True)
class Auto:
    """Meter the scene and choose the fewest exposures that cover it."""

    target_snr: float = 10.0
    max_shots: int = 9


@dataclass(frozen=True)
class EVs:
    """EV offsets around a base time: ``base`` or, when it is None, the metered exposure.

    The metered exposure puts the scene's log-average at middle grey
    (:meth:`rig.exposure.Metering.metered_time`), measured by test shots at the
    position; never the time the camera happens to be set to.
    """

    steps: tuple[Fraction | float, ...]
    base: Fraction | None = None


@dataclass(frozen=True)
class Times:
    """Explicit exposure times."""

    times: tuple[Fraction, ...]


BracketPolicy = Auto | EVs | Times


@dataclass(frozen=True)
class Meter:
    """Decide this position's exposures; the runner sends back a list of Exposure."""

    position: str
    policy: BracketPolicy
    f_number: float | None = None
    iso: int | None = None


@dataclass(frozen=True)
class Expose:
    """Shoot frame ``index`` of ``position`` with ``exposure``."""

    position: str
    index: int
    exposure: Exposure


Step = Move | Settle | Meter | Expose
Plan = Generator[Step, Any, None]


def bracket_at(position: str, policy: BracketPolicy, *, f_number=None, iso=None) -> Plan:
    """Meter (or take the given times) and shoot one bracket at ``position``."""
    exposures = yield Meter(position, policy, f_number, iso)
    for k, exposure in enumerate(exposures):
        yield Expose(position, k, exposure)


def bracket(policy: BracketPolicy, *, f_number=None, iso=None) -> Plan:
    """One bracket where the rig is now."""
    yield from bracket_at("here", policy, f_number=f_number, iso=iso)


def probe(
    policy: BracketPolicy,
    *,
    azimuths: Sequence[float] = (0.0, 90.0),
    f_number=None,
    iso=None,
) -> Plan:
    """A light probe: a bracket of the mirror ball at each azimuth (default 0 and 90)."""
    if len(azimuths) < 1:
        raise ConfigError("a probe needs at least one azimuth")
    for az in azimuths:
        if not math.isfinite(az):
            raise ConfigError(f"azimuth {az} is not a number")
        pos = position_for_azimuth(az)
        yield Move(pos, {"azimuth": float(az)})
        yield Settle(pos)
        yield from bracket_at(pos, policy, f_number=f_number, iso=iso)


def position_for_azimuth(az: float) -> str:
    """Folder name of a probe view: ``az000``, ``az090``, ``az012p5``, ``azm045``."""
    a = round(az * 10) / 10
    text = f"{int(abs(a)):03d}" if a == int(a) else f"{abs(a):05.1f}".replace(".", "p")
    return ("azm" if a < 0 else "az") + text


def grid_positions(
    nx: int, ny: int, spacing_mm: float, centre: tuple[float, float] = (0.0, 0.0)
) -> list[tuple[str, dict[str, float]]]:
    """Serpentine order of an ``nx`` x ``ny`` grid centred on ``centre`` (x, y in mm)."""
    if nx < 1 or ny < 1 or not (spacing_mm > 0 and math.isfinite(spacing_mm)):
        raise ConfigError(
            f"a light-field grid needs nx, ny >= 1 and spacing > 0; got {nx}x{ny} "
            f"at {spacing_mm} mm"
        )
    out = []
    for row in range(ny):
        cols = range(nx) if row % 2 == 0 else range(nx - 1, -1, -1)
        for col in cols:
            x = centre[0] + (col - (nx - 1) / 2) * spacing_mm
            y = centre[1] + ((ny - 1) / 2 - row) * spacing_mm
            out.append((f"r{row:02d}c{col:02d}", {"x": x, "y": y}))
    return out


def lightfield(
    nx: int,
    ny: int,
    spacing_mm: float,
    policy: BracketPolicy,
    *,
    centre: tuple[float, float] = (0.0, 0.0),
    f_number=None,
    iso=None,
) -> Plan:
    """A light-field grid, serpentine, one bracket (or one exposure) per position."""
    for pos, target in grid_positions(nx, ny, spacing_mm, centre):
        yield Move(pos, target)
        yield Settle(pos)
        yield from bracket_at(pos, policy, f_number=f_number, iso=iso)


@dataclass(frozen=True)
class ShotCost:
    """What shots and moves cost in wall seconds, measured by test shots or assumed.

    Attributes
    ----------
    bytes_per_shot : int
        Bytes of every file one shot writes (the camera's reported sizes).
    link_bytes_per_s : float
        Download bandwidth, used when ``download_s`` is not measured.
    overhead_s : float
        Wall seconds per shot besides its exposure and download: setting the
        exposure, the camera's processing and card write, bookkeeping.
    download_s : float, optional
        Measured wall seconds to download ``bytes_per_shot`` (to disk, hashed).
    test_shot_s : float
        Wall seconds per metering test shot besides its exposure.
    clock_scale : float
        Wall seconds per device second: 1 for real devices, the ``--time-scale`` of
        simulated ones.
    move_overhead_s : float
        Wall seconds per move beyond the profile's motion and settle time.
    first_shot_extra_s : float
        What the first shot of a run takes beyond the others (a camera waking up, a
        simulated one building its scene), counted once.
    source : str
        Where the figures come from (``"a test shot"``, ``"defaults"``).
    """

    bytes_per_shot: int = 30_000_000
    link_bytes_per_s: float = 35e6
    overhead_s: float = 0.0
    download_s: float | None = None
    test_shot_s: float = 0.0
    clock_scale: float = 1.0
    move_overhead_s: float = 0.0
    first_shot_extra_s: float = 0.0
    source: str = "defaults"

    def shot_download_s(self, n_bytes: int | None = None) -> float:
        """Wall seconds to download ``n_bytes`` (default: one shot)."""
        n = self.bytes_per_shot if n_bytes is None else n_bytes
        if self.download_s is not None and self.bytes_per_shot > 0:
            return self.download_s * n / self.bytes_per_shot
        return n / self.link_bytes_per_s if self.link_bytes_per_s > 0 else 0.0


@dataclass(frozen=True)
class Metered:
    """What metering a position gave: the bracket, its test shots, notes."""

    exposures: list[Exposure]
    test_times: list[Fraction] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    reason: str = ""


@dataclass
class PlanSummary:
    """What a dry run found: shots, positions, estimated time and disk use.

    Times are wall seconds (device seconds times the cost's clock scale, plus the
    measured overheads).
    """

    positions: list[str] = field(default_factory=list)
    shots: list[Expose] = field(default_factory=list)
    moves: list[Move] = field(default_factory=list)
    exposure_s: float = 0.0
    motion_s: float = 0.0
    transfer_s: float = 0.0
    overhead_s: float = 0.0
    metering_s: float = 0.0
    homing_s: float = 0.0
    #: the homing cycle from the far end of travel (the worst case), wall seconds
    homing_max_s: float = 0.0
    hidden_s: float = 0.0
    test_shots: int = 0
    disk_bytes: int = 0
    metered: bool = False
    notes: list[str] = field(default_factory=list)
    cost: ShotCost = field(default_factory=ShotCost)

    @property
    def total_s(self) -> float:
        """Estimated wall time of the run (downloads overlapping moves taken off)."""
        return max(
            0.0,
            self.exposure_s * self.cost.clock_scale
            + self.overhead_s
            + self.transfer_s
            + self.motion_s
            + self.metering_s
            + self.homing_s
            + (self.cost.first_shot_extra_s if self.shots or self.test_shots else 0.0)
            - self.hidden_s,
        )

    def as_json(self) -> dict[str, Any]:
        """The dry run as one JSON document (times as exact fractions and as shown)."""
        return {
            "positions": list(self.positions),
            "shots": [
                {
                    "position": s.position,
                    "index": s.index,
                    "exposure_time": str(Fraction(s.exposure.exposure_time)),
                    "shown": format_time(s.exposure.exposure_time),
                }
                for s in self.shots
            ],
            "moves": [{"position": m.position, "target": dict(m.target)} for m in self.moves],
            "metered": self.metered,
            "notes": list(self.notes),
            "estimate": {
                "total_s": self.total_s,
                "exposure_s": self.exposure_s * self.cost.clock_scale,
                "overhead_s": self.overhead_s,
                "transfer_s": self.transfer_s,
                "motion_s": self.motion_s,
                "metering_s": self.metering_s,
                "homing_s": self.homing_s,
                "homing_max_s": self.homing_max_s,
                "first_shot_s": self.cost.first_shot_extra_s,
                "overlap_s": self.hidden_s,
                "test_shots": self.test_shots,
                "disk_bytes": self.disk_bytes,
                "source": self.cost.source,
            },
        }


def summarize(
    plan: Plan,
    *,
    assume_bracket: Sequence[Exposure] = (),
    meter: Callable[[Meter], Metered] | None = None,
    move_seconds: Callable[[Mapping[str, float], Mapping[str, float]], float] | None = None,
    bytes_per_frame: int | None = None,
    link_bytes_per_s: float | None = None,
    exposure_range: ExposureRange | None = None,
    cost: ShotCost | None = None,
    start: Mapping[str, float] | None = None,
    homing_s: float = 0.0,
    homing_max_s: float | None = None,
) -> PlanSummary:
    """Dry-run a plan without touching a device.

    Parameters
    ----------
    plan : generator
        The plan.
    assume_bracket : sequence of Exposure
        What a :class:`Meter` step that needs metering is assumed to return, when no
        ``meter`` is given.
    meter : callable, optional
        ``meter(step) -> Metered`` for steps that need metering (the dry run meters
        where the rig is and assumes the result at every such position).
    move_seconds : callable, optional
        ``move_seconds(from_target, to_target) -> seconds`` from the rig profile
        (device seconds, settle included).
    bytes_per_frame, link_bytes_per_s : optional
        Shot size and link bandwidth when no ``cost`` is given.
    exposure_range : ExposureRange, optional
        The camera's times: brackets are snapped (and refused) exactly as the run
        will, and the notes say what was snapped.
    cost : ShotCost, optional
        Measured per-shot costs.
    start : mapping, optional
        Where the rig is now (the first move is timed from there).
    homing_s, homing_max_s : float
        Wall seconds of the homing cycle the run will make first: expected, and worst.
    """
    if cost is None:
        cost = ShotCost(
            bytes_per_shot=30_000_000 if bytes_per_frame is None else int(bytes_per_frame),
            link_bytes_per_s=35e6 if link_bytes_per_s is None else float(link_bytes_per_s),
        )
    s = PlanSummary(
        cost=cost,
        homing_s=float(homing_s),
        homing_max_s=float(homing_s if homing_max_s is None else homing_max_s),
    )
    here: dict[str, float] = dict(start or {})
    reply: Any = None
    metered_cache: dict[Any, Metered] = {}
    noted: set[str] = set()
    last_shot_of: dict[str, float] = {}  # position -> download seconds of its last shot
    previous_position: str | None = None

    def note(text: str) -> None:
        if text not in noted:
            noted.add(text)
            s.notes.append(text)

    while True:
        try:
            step = plan.send(reply)
        except StopIteration:
            break
        reply = None
        if isinstance(step, Move):
            s.moves.append(step)
            if step.position not in s.positions:
                s.positions.append(step.position)
            move_wall = 0.0
            if move_seconds is not None:
                device_s = float(move_seconds(here, step.target))
                if device_s > 0:
                    move_wall = device_s * cost.clock_scale + cost.move_overhead_s
            s.motion_s += move_wall
            if previous_position is not None and previous_position in last_shot_of:
                # the last download of a position overlaps the move to the next one
                s.hidden_s += min(last_shot_of.pop(previous_position), move_wall)
            here = {**here, **step.target}
        elif isinstance(step, Meter):
            if step.position not in s.positions:
                s.positions.append(step.position)
            static = resolve_static(step, exposure_range)
            if static is not None:
                reply, notes = static
            else:
                s.metered = True
                key = (step.policy, step.f_number, step.iso)
                found = metered_cache.get(key)
                if found is None and meter is not None:
                    found = meter(step)
                    metered_cache[key] = found
                if found is not None:
                    reply, notes = list(found.exposures), list(found.notes)
                    s.test_shots += len(found.test_times)
                    s.metering_s += sum(
                        float(t) * cost.clock_scale + cost.test_shot_s for t in found.test_times
                    )
                else:
                    reply, notes = list(assume_bracket), []
            for n in notes:
                note(n)
        elif isinstance(step, Expose):
            exposure = step.exposure
            if exposure_range is not None:
                snapped = snap_time(exposure.exposure_time, exposure_range)
                if not snapped.exact:
                    note(snapped.note())
                exposure = Exposure(snapped.time, exposure.f_number, exposure.iso)
                step = Expose(step.position, step.index, exposure)
            s.shots.append(step)
            s.exposure_s += float(exposure.exposure_time)
            s.overhead_s += cost.overhead_s
            download = cost.shot_download_s()
            s.transfer_s += download
            s.disk_bytes += cost.bytes_per_shot
            last_shot_of[step.position] = download
            previous_position = step.position
    return s


def requested_times(step: Meter, base: Fraction | None = None) -> list[tuple[Fraction, str]] | None:
    """The times a Meter step asks for, with labels, when no metering is needed.

    Times come as given; EV steps are ``base * 2**ev`` around the policy's base (or
    ``base``, the metered exposure). None for ``Auto``, or ``EVs`` without any base.
    """
    policy = step.policy
    if isinstance(policy, Times):
        return [(Fraction(t), "") for t in policy.times]
    if isinstance(policy, EVs):
        b = policy.base if policy.base is not None else base
        if b is None:
            return None
        b = Fraction(b)
        out = []
        for ev in sorted(Fraction(e) for e in policy.steps):
            t = ev_time(b, ev)
            out.append((t, f"EV {format_ev(ev)} from {format_time(b)} ({format_time(t)})"))
        return out
    return None


def resolve_static(
    step: Meter, exposure_range: ExposureRange | None = None, *, base: Fraction | None = None
) -> tuple[list[Exposure], list[str]] | None:
    """The exposures of a Meter step that needs no metering, and notes on snapping.

    With ``exposure_range`` the times are snapped to the camera's settings (within
    1/3 stop, noted) or refused (:class:`~rig.errors.LimitError`): the same rule the
    run applies. None when the step must meter first.
    """
    wanted = requested_times(step, base)
    if wanted is None:
        return None
    if exposure_range is None:
        exposures = [Exposure(t, step.f_number, step.iso) for t, _ in wanted]
        return sorted(exposures, key=lambda e: e.exposure_time), []
    snapped = snap_bracket([t for t, _ in wanted], exposure_range, labels=[n for _, n in wanted])
    exposures = [Exposure(x.time, step.f_number, step.iso) for x in snapped]
    return exposures, [x.note() for x in snapped if not x.exact]

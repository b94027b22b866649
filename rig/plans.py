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
"""

from __future__ import annotations

import math
import re
from collections.abc import Generator, Mapping, Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

from rig.errors import ConfigError
from rig.exposure import format_time

_POSITION = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


@dataclass(frozen=True)
class Exposure:
    """One exposure: exact time in seconds; f-number and ISO (None = leave as set)."""

    exposure_time: Fraction
    f_number: float | None = None
    iso: int | None = None

    def describe(self) -> str:
        """``1/250 s f/8 ISO 100``."""
        parts = [f"{format_time(self.exposure_time)} s"]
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
    """EV offsets around a base time (the camera's current time when ``base`` is None)."""

    steps: tuple[float, ...]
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


@dataclass
class PlanSummary:
    """What a dry run found: shots, positions, estimated time and disk use."""

    positions: list[str] = field(default_factory=list)
    shots: list[Expose] = field(default_factory=list)
    moves: list[Move] = field(default_factory=list)
    exposure_s: float = 0.0
    motion_s: float = 0.0
    transfer_s: float = 0.0
    disk_bytes: int = 0
    metered: bool = False

    @property
    def total_s(self) -> float:
        """Estimated wall time without overlap (an upper bound)."""
        return self.exposure_s + self.motion_s + self.transfer_s


def summarize(
    plan: Plan,
    *,
    assume_bracket: Sequence[Exposure],
    move_seconds=None,
    bytes_per_frame: int = 30_000_000,
    link_bytes_per_s: float = 35e6,
    current_time: Fraction | None = None,
) -> PlanSummary:
    """Dry-run a plan without touching a device.

    Parameters
    ----------
    plan : generator
        The plan.
    assume_bracket : sequence of Exposure
        What a :class:`Meter` step is assumed to return for ``Auto`` (the worst case).
    move_seconds : callable, optional
        ``move_seconds(from_target, to_target) -> seconds`` from the rig profile.
    bytes_per_frame : int
        Expected size of one shot's files.
    link_bytes_per_s : float
        Camera link bandwidth.
    current_time : Fraction, optional
        The camera's exposure time now: the base of EV brackets without one.
    """
    s = PlanSummary()
    here: Mapping[str, float] = {}
    reply: Any = None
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
            if move_seconds is not None:
                s.motion_s += move_seconds(here, step.target)
            here = {**here, **step.target}
        elif isinstance(step, Meter):
            if step.position not in s.positions:
                s.positions.append(step.position)
            reply = resolve_static(step, current_time) or list(assume_bracket)
            s.metered = s.metered or isinstance(step.policy, Auto)
        elif isinstance(step, Expose):
            s.shots.append(step)
            s.exposure_s += float(step.exposure.exposure_time)
            s.transfer_s += bytes_per_frame / link_bytes_per_s
            s.disk_bytes += bytes_per_frame
    return s


def resolve_static(step: Meter, current_time: Fraction | None = None) -> list[Exposure] | None:
    """The exposures of a Meter step that needs no metering (Times, or EVs with a base)."""
    policy = step.policy
    if isinstance(policy, Times):
        return [Exposure(Fraction(t), step.f_number, step.iso) for t in policy.times]
    if isinstance(policy, EVs):
        base = policy.base if policy.base is not None else current_time
        if base is None:
            return None
        return [
            Exposure(Fraction(base) * Fraction(2.0**ev), step.f_number, step.iso)
            for ev in sorted(policy.steps)
        ]
    return None

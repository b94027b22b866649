"""Rig profiles: what the motion hardware is, in TOML (read with :mod:`tomllib`).

A profile maps the rig's logical axes (``azimuth`` in degrees; ``x``, ``y``, ``z`` in
millimetres) onto controller axes and machine coordinates and states their limits,
speeds and settle time::

    name = "turntable"
    controller = "grbl"          # the dialect (drivers.motion.controller.CONTROLLERS)
    settle_time = 0.3            # s after Idle at the target before a shot
    poll_interval = 0.2          # s between status queries (5 Hz on real hardware)

    [homing]
    enabled = false              # the rig has homing switches ($22=1)
    required = false             # home before the first move whenever the position is unknown
    pull_off = 1.0               # expected $27 (mm or deg; a mismatch warns)

    [axes.azimuth]
    controller_axis = "X"
    unit = "deg"
    steps_per_unit = 44.4444     # expected $100 (a mismatch warns at connect)
    min = -180.0                 # soft limits: a move outside is refused before sending
    max = 360.0
    max_rate = 3600.0            # deg/min ($110), used by the simulator and for timeouts
    acceleration = 180.0         # deg/s^2 ($120)
    speed = 1800.0               # feed for moves (deg/min); omit for rapids (G0)
    jog_speed = 600.0
    tolerance = 0.05             # deg
    origin = 0.0                 # machine coordinate of azimuth 0 once homed
    home = "min"                 # the switch is at the min end ($23 bit set) or "max"

Machine coordinates: a homed GRBL machine (default build) lives in ``[-$13x, 0]`` on
every axis, whichever way it homes, and homing leaves it ``$27`` off the switch, not at
0. ``origin`` says where logical 0 is in that frame: a gantry whose range is ``[0, 300]``
mm with its switches at the 0 end has ``origin = -300`` and ``home = "min"`` (``$23``
bit set, ``$130`` at least 300). A rig without switches has no machine frame to speak
of: its origin is declared on the rig (``rig motion set-origin``) and kept on the
controller until a reset.

Every problem is a :class:`rig.errors.ConfigError` naming the file and the key.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any

from drivers.motion.axes import AxisSpec
from rig.errors import ConfigError

AXIS_UNITS = {"azimuth": "deg", "x": "mm", "y": "mm", "z": "mm"}
CONTROLLER_AXES = "XYZABC"


@dataclasses.dataclass(frozen=True)
class AxisProfile:
    """One logical axis as the profile describes it (user units)."""

    name: str
    controller_axis: str
    unit: str
    minimum: float
    maximum: float
    steps_per_unit: float
    max_rate: float
    acceleration: float
    tolerance: float
    speed: float | None = None
    jog_speed: float = 300.0
    origin: float = 0.0
    home: str | None = None

    def spec(self) -> AxisSpec:
        """The driver-level description."""
        return AxisSpec(
            name=self.name,
            letter=self.controller_axis,
            unit=self.unit,
            minimum=self.minimum,
            maximum=self.maximum,
            tolerance=self.tolerance,
            steps_per_unit=self.steps_per_unit,
            speed=self.speed,
            jog_speed=self.jog_speed,
            origin=self.origin,
            home=self.home,
            max_rate=self.max_rate,
            acceleration=self.acceleration,
        )


@dataclasses.dataclass(frozen=True)
class RigProfile:
    """A whole rig profile."""

    name: str
    controller: str
    axes: dict[str, AxisProfile]
    settle_time: float = 0.2
    poll_interval: float = 0.2
    homing_enabled: bool = False
    homing_required: bool = False
    pull_off: float | None = None
    source: str = "<memory>"

    def axis_specs(self) -> list[AxisSpec]:
        """Driver-level axis descriptions, in profile order."""
        return [a.spec() for a in self.axes.values()]

    def to_dict(self) -> dict[str, Any]:
        """Plain form for session.json."""
        d = dataclasses.asdict(self)
        d["axes"] = {k: dataclasses.asdict(v) for k, v in self.axes.items()}
        return d


def _number(
    table: dict[str, Any], key: str, where: str, *, default: Any = ..., positive: bool = False
) -> float:
    if key not in table:
        if default is ...:
            raise ConfigError(f"{where}: missing required key {key!r}")
        return default
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{where}.{key}: expected a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"{where}.{key}: must be finite, got {value!r}")
    if positive and value <= 0:
        raise ConfigError(f"{where}.{key}: must be > 0, got {value:g}")
    return value


def _bool(table: dict[str, Any], key: str, where: str, default: bool) -> bool:
    value = table.get(key, default)
    if not isinstance(value, bool):
        raise ConfigError(f"{where}.{key}: expected true or false, got {value!r}")
    return value


_AXIS_KEYS = {
    "controller_axis", "unit", "steps_per_unit", "min", "max", "max_rate", "acceleration",
    "speed", "jog_speed", "tolerance", "origin", "home",
}  # fmt: skip
_TOP_KEYS = {"name", "controller", "settle_time", "poll_interval", "homing", "axes", "description"}


def parse_profile(data: dict[str, Any], source: str = "<memory>") -> RigProfile:
    """Build a profile from parsed TOML; ConfigError names ``source`` and the key."""
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise ConfigError(f"{source}: unknown key(s) {sorted(unknown)}")
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{source}: name must be a non-empty string")
    controller = data.get("controller", "grbl")
    if not isinstance(controller, str):
        raise ConfigError(f"{source}: controller must be a string such as 'grbl'")
    settle = _number(data, "settle_time", source, default=0.2)
    poll = _number(data, "poll_interval", source, default=0.2, positive=True)
    if settle < 0:
        raise ConfigError(f"{source}.settle_time: must be >= 0 s, got {settle:g}")
    homing = data.get("homing", {})
    if not isinstance(homing, dict):
        raise ConfigError(f"{source}.homing: expected a table")
    bad = set(homing) - {"enabled", "required", "pull_off"}
    if bad:
        raise ConfigError(f"{source}.homing: unknown key(s) {sorted(bad)}")
    h_enabled = _bool(homing, "enabled", f"{source}.homing", False)
    h_required = _bool(homing, "required", f"{source}.homing", False)
    if h_required and not h_enabled:
        raise ConfigError(f"{source}.homing: required = true needs enabled = true")
    pull_off = _number(homing, "pull_off", f"{source}.homing", default=None)
    if pull_off is not None and pull_off < 0:
        raise ConfigError(f"{source}.homing.pull_off: must be >= 0, got {pull_off:g}")
    axes_t = data.get("axes")
    if not isinstance(axes_t, dict) or not axes_t:
        raise ConfigError(f"{source}: needs at least one [axes.NAME] table (azimuth, x, y or z)")
    axes: dict[str, AxisProfile] = {}
    used: dict[str, str] = {}
    for axis_name, t in axes_t.items():
        where = f"{source}.axes.{axis_name}"
        if axis_name not in AXIS_UNITS:
            raise ConfigError(f"{where}: unknown logical axis; use one of {sorted(AXIS_UNITS)}")
        if not isinstance(t, dict):
            raise ConfigError(f"{where}: expected a table")
        bad = set(t) - _AXIS_KEYS
        if bad:
            raise ConfigError(f"{where}: unknown key(s) {sorted(bad)}")
        letter = t.get("controller_axis")
        if not isinstance(letter, str) or letter.upper() not in CONTROLLER_AXES or len(letter) != 1:
            raise ConfigError(f"{where}.controller_axis: expected one of X, Y, Z, A, B, C")
        letter = letter.upper()
        if letter in used:
            raise ConfigError(
                f"{where}.controller_axis: {letter} is already used by {used[letter]}"
            )
        used[letter] = axis_name
        unit = t.get("unit", AXIS_UNITS[axis_name])
        if unit != AXIS_UNITS[axis_name]:
            raise ConfigError(
                f"{where}.unit: {axis_name} is measured in {AXIS_UNITS[axis_name]}, not {unit!r}"
            )
        lo = _number(t, "min", where)
        hi = _number(t, "max", where)
        if lo >= hi:
            raise ConfigError(f"{where}: min ({lo:g}) must be below max ({hi:g})")
        steps = _number(t, "steps_per_unit", where, positive=True)
        tol = _number(t, "tolerance", where, default=max(0.01, 1.5 / steps), positive=True)
        if tol < 0.5 / steps:
            raise ConfigError(
                f"{where}.tolerance: {tol:g} {unit} is finer than half a step "
                f"({0.5 / steps:g} {unit} at {steps:g} steps/{unit}); GRBL cannot land that close"
            )
        speed_v = t.get("speed")
        speed = None if speed_v is None else _number(t, "speed", where, positive=True)
        home = t.get("home")
        if home is not None and home not in ("min", "max"):
            raise ConfigError(f'{where}.home: expected "min" or "max", got {home!r}')
        axes[axis_name] = AxisProfile(
            name=axis_name,
            controller_axis=letter,
            unit=unit,
            minimum=lo,
            maximum=hi,
            steps_per_unit=steps,
            max_rate=_number(t, "max_rate", where, positive=True),
            acceleration=_number(t, "acceleration", where, positive=True),
            tolerance=tol,
            speed=speed,
            jog_speed=_number(t, "jog_speed", where, default=300.0, positive=True),
            origin=_number(t, "origin", where, default=0.0),
            home=home if home is not None else ("min" if h_enabled else None),
        )
    return RigProfile(
        name=name,
        controller=controller,
        axes=axes,
        settle_time=settle,
        poll_interval=poll,
        homing_enabled=h_enabled,
        homing_required=h_required,
        pull_off=pull_off,
        source=source,
    )


def load_profile(path: str | Path) -> RigProfile:
    """Read a TOML rig profile; ConfigError (naming the file) when it is unusable."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"rig profile {p} does not exist") from None
    except OSError as exc:
        raise ConfigError(f"rig profile {p} cannot be read: {exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"rig profile {p} is not valid TOML: {exc}") from exc
    return parse_profile(data, str(p))

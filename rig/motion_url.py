"""Open the rig's motion controller from a URL: ``open_motion(url, profile)``.

``url`` is a device path (``/dev/ttyACM0``, ``/dev/serial/by-id/...``), any pyserial URL
(``socket://HOST:PORT``, ``rfc2217://``, ``loop://``...), or ``sim://grbl``: a simulated
GRBL controller in this process, built from the profile (its ``$100..``, ``$110..``,
``$120..``, ``$13x``, homing and pull-off settings follow the profile, and its switches
sit where the profile's ``origin`` and ``home`` put them). ``sim://grbl?scale=0.01`` runs
the simulated motion 100x faster; ``reset_on_open=0`` models a board that does not reset
when the port opens. This is the only rig module besides the CLI that imports
``simulators``, lazily, for ``sim://`` URLs only.

A simulated controller built by this call starts with its axes at the profile's logical
zero (a rig without switches) or mid-range (a rig that homes). For a rig without
switches ``open_motion`` then declares that position, as an operator's
``rig motion set-origin`` would: this process built the simulated table there, so the
position is known here, and only here. Real ports, and ``sim://grbl?name=...``
(a simulator someone else built), never get that.
"""

from __future__ import annotations

import urllib.parse
from typing import Any

from drivers.motion.axes import Motion
from drivers.motion.controller import make_controller
from drivers.motion.link import SerialLink, TrafficLog
from rig.errors import ConfigError
from rig.profile import RigProfile

_SETTING_INDEX = {"X": 0, "Y": 1, "Z": 2}


def simulator_settings(profile: RigProfile) -> tuple[dict[int, float], dict[str, str]]:
    """GRBL ``$`` settings and the axis map a simulated controller needs for ``profile``.

    A rig that homes gets homing ``$22=1``, hard limits ``$21=1`` and soft limits
    ``$20=1`` (GRBL's machine range ``[-$13x, 0]``), ``$23`` from each axis's ``home``
    side, ``$13x`` covering the profile's range in machine coordinates (``min + origin``
    down to ``-$13x``) and ``$27`` from ``pull_off``; a rig without switches has them all
    off.
    """
    settings: dict[int, float] = {22: 0, 20: 0, 23: 0}
    axis_map: dict[str, str] = {}
    direction = 0
    for axis in profile.axes.values():
        i = _SETTING_INDEX.get(axis.controller_axis)
        if i is None:
            raise ConfigError(
                f"{profile.source}: the simulated GRBL has axes X, Y, Z only, not "
                f"{axis.controller_axis} ({axis.name})"
            )
        settings[100 + i] = axis.steps_per_unit
        settings[110 + i] = axis.max_rate
        settings[120 + i] = axis.acceleration
        span = axis.maximum - axis.minimum
        if profile.homing_enabled:
            settings[130 + i] = max(span, -(axis.minimum + axis.origin))
            if axis.home == "min":
                direction |= 1 << i
        else:
            settings[130 + i] = span
        axis_map[axis.controller_axis] = axis.name
    if profile.homing_enabled:
        settings.update({22: 1, 20: 1, 21: 1, 23: direction})
        if profile.pull_off is not None:
            settings[27] = profile.pull_off
    settings[25] = min(a.max_rate for a in profile.axes.values()) / 2  # homing seek
    return settings, axis_map


def make_simulator(
    profile: RigProfile,
    *,
    world: Any = None,
    clock: Any = None,
    reset_on_open: bool = True,
    boot_delay: float = 1.0,
    seed: int = 0,
    buffered_input: bool = False,
    start: dict[str, float] | None = None,
) -> Any:
    """A :class:`simulators.grbl.GrblSim` configured from ``profile``.

    Its physical frame is that of the homed machine: the World reads logical 0 at the
    profile's ``origin``; the axes start at logical 0 (no switches) or mid-range (the
    rig homes), or at ``start`` (logical positions per axis name) when given.
    """
    from simulators.grbl import GrblSim, SimConfig

    settings, axis_map = simulator_settings(profile)
    letters = "".join(a.controller_axis for a in profile.axes.values())
    zero = {a.controller_axis: a.origin for a in profile.axes.values()}
    begin: dict[str, float] = {}
    for a in profile.axes.values():
        logical = (a.minimum + a.maximum) / 2 if profile.homing_enabled else 0.0
        if start is not None and a.name in start:
            logical = float(start[a.name])
        begin[a.controller_axis] = a.origin + logical
    config = SimConfig(
        settings=settings,
        axis_map=axis_map,
        reset_on_open=reset_on_open,
        boot_delay=boot_delay,
        seed=seed,
        homing_cycles=(letters,),  # a build configured for this rig's axes (config.h)
        switches=letters if profile.homing_enabled else "",
        start=begin,
        world_zero=zero,
        buffered_input=buffered_input,
    )
    return GrblSim(config, world=world, clock=clock)


def open_motion(
    url: str,
    profile: RigProfile,
    *,
    world: Any = None,
    clock: Any = None,
    traffic: TrafficLog | None = None,
    hexdump: bool = False,
    connect: bool = True,
    **options: Any,
) -> Motion:
    """Build (and by default connect) the rig's :class:`Motion` for ``url``.

    Parameters
    ----------
    url : str
        Path, pyserial URL or ``sim://grbl[?scale=S&reset_on_open=0|1&name=NAME]``.
    profile : RigProfile
        Axes, limits, speeds, settle time, homing.
    world, clock : optional
        For ``sim://grbl``: the shared World the simulator moves, and its clock (the
        driver then runs on the same clock, so a scaled clock speeds up both).
    traffic : TrafficLog, optional
        Records every byte each way.
    hexdump : bool
        Log traffic as hexdumps (logger ``drivers.motion.traffic``, DEBUG).
    connect : bool
        Connect before returning.
    options
        Passed to the controller (``poll_interval``, ``response_timeout``, ...).
    """
    simulator = None
    built_here = False
    port_url = url
    if url.lower().startswith("sim://"):
        port_url, simulator, clock, built_here = _open_sim(url, profile, world=world, clock=clock)
    options.setdefault("poll_interval", profile.poll_interval)
    if clock is not None:
        options.setdefault("clock", clock)
    link = SerialLink(port_url, traffic=traffic, hexdump=hexdump)
    controller = make_controller(profile.controller, link, **options)
    motion = Motion(
        controller,
        profile.axis_specs(),
        settle_time=profile.settle_time,
        require_homing=profile.homing_required,
        homing_available=profile.homing_enabled,
        pull_off=profile.pull_off,
    )
    motion.simulator = simulator
    # the simulated table was built at logical 0 by this call: its first connect says
    # so, as an operator's `rig motion set-origin` would
    motion.starts_at_zero = built_here
    if connect:
        motion.connect()
    return motion


def _open_sim(
    url: str, profile: RigProfile, *, world: Any, clock: Any
) -> tuple[str, Any, Any, bool]:
    import simulators.grbl as sim_grbl
    from simulators.clock import Clock

    parts = urllib.parse.urlsplit(url)
    if parts.netloc != "grbl":
        raise ConfigError(f"unknown simulated motion controller {url!r}; use sim://grbl")
    query = urllib.parse.parse_qs(parts.query)
    bad = set(query) - {"scale", "reset_on_open", "name", "buffered"}
    if bad:
        raise ConfigError(
            f"{url}: unknown option(s) {sorted(bad)} (scale, reset_on_open, buffered, name)"
        )
    sim_grbl.register_url_scheme()
    if "name" in query:
        try:
            link = sim_grbl.lookup(query["name"][0])
        except KeyError:
            raise ConfigError(f"{url}: no simulated GRBL of that name is running") from None
        return f"sim://grbl?name={query['name'][0]}", link.sim, link.sim.clock, False

    def flag(key: str, default: str) -> bool:
        return query.get(key, [default])[0] not in ("0", "false", "no")

    try:
        scale = float(query.get("scale", ["1"])[0])
    except ValueError as exc:
        raise ConfigError(f"{url}: bad option value ({exc})") from exc
    if clock is None:
        clock = world.clock if world is not None else Clock(scale)
    sim = make_simulator(
        profile,
        world=world,
        clock=clock,
        reset_on_open=flag("reset_on_open", "1"),
        buffered_input=flag("buffered", "0"),
    )
    return sim_grbl.register(sim), sim, clock, True

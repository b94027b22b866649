"""``rig motion info|home|unlock|set-origin|move|jog``: drive the rig's motion controller.

    rig motion info --motion /dev/ttyACM0 --profile examples/profiles/turntable.toml [--json]
    rig motion set-origin --motion /dev/ttyACM0 --profile turntable.toml [--at azimuth=0]
    rig motion move --motion socket://127.0.0.1:2323 --profile turntable.toml --to azimuth=90

``RIG_MOTION`` and ``RIG_PROFILE`` give the default ``--motion`` and ``--profile``.

Each command opens the port, does its job and closes it. The controller keeps its
position between commands (the port keeps DTR up, so an Arduino does not reset), and
the rig's origin is kept on the controller; after a reset (power loss, the first open
after plugging in) the position is unknown and moves are refused until the rig is homed
(``rig motion home``), its position declared (``rig motion set-origin [--at AXIS=V]``)
or the reported one accepted (``--accept-position``).
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Iterator
from typing import Annotated, Any

import typer

from rig.errors import ConfigError

MotionOpt = Annotated[
    str,
    typer.Option(
        "--motion",
        help="Port or URL: /dev/ttyACM0, socket://HOST:PORT, any pyserial URL, or sim://grbl.",
        envvar="RIG_MOTION",
    ),
]
ProfileOpt = Annotated[
    str, typer.Option("--profile", help="Rig profile (TOML).", envvar="RIG_PROFILE")
]
TrafficOpt = Annotated[bool, typer.Option("--traffic", help="Log every byte to stderr (hexdump).")]
AcceptOpt = Annotated[
    bool,
    typer.Option(
        "--accept-position",
        help="Trust the position the controller reports when it is unknown (after a reset); "
        "check the rig is really there first.",
    ),
]


def parse_axes(text: str) -> dict[str, float]:
    """``"azimuth=90"`` or ``"x=10,y=20"`` -> ``{"x": 10.0, "y": 20.0}``."""
    out: dict[str, float] = {}
    for item in text.split(","):
        part = item.strip()
        if not part:
            continue
        name, sep, value = part.partition("=")
        if not sep or not name.strip():
            raise ConfigError(
                f"expected AXIS=VALUE pairs like azimuth=90 or x=10,y=20, got {text!r}"
            )
        try:
            out[name.strip().lower()] = float(value)
        except ValueError:
            raise ConfigError(f"{name.strip()}={value!r}: not a number") from None
    if not out:
        raise ConfigError("no axis given: use e.g. azimuth=90 or x=10,y=20")
    return out


@contextlib.contextmanager
def _session(
    url: str, profile_path: str, traffic: bool, targets: dict[str, float] | None = None
) -> Iterator[Any]:
    import logging

    from rich.console import Console

    from rig.motion_url import open_motion
    from rig.profile import load_profile

    profile = load_profile(profile_path)
    if traffic:
        logging.basicConfig(format="%(message)s")
        logging.getLogger("drivers.motion.traffic").setLevel(logging.DEBUG)
    console = Console(stderr=True)
    motion = open_motion(url, profile, hexdump=traffic, connect=False)
    if targets is not None:
        motion.check(targets)  # out of limits: refused before the port is even opened
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        motion.connect()
    from rich.markup import escape

    for w in caught:
        # escape: driver messages quote GRBL lines like "[MSG:...]" and profile "[homing]"
        console.print(f"[yellow]warning:[/] {escape(str(w.message))}", highlight=False, emoji=False)
    try:
        yield motion
    except KeyboardInterrupt:
        # stop the axes before leaving: feed hold, then a soft reset
        with contextlib.suppress(Exception):
            motion.controller.hold()
            motion.controller.reset()
        raise
    finally:
        motion.close()


def _info_json(m: Any, st: Any) -> None:
    """``rig motion info --json``: the same facts as the text, as one JSON document."""
    import json
    import math

    def num(v: float) -> float | None:
        return None if v is None or not math.isfinite(v) else round(float(v), 6)

    i = m.info
    s_ = i.settings
    doc = {
        "port": str(m.port),
        "firmware": f"Grbl {i.version}",
        "options": i.options or None,
        "reset_on_open": bool(i.reset_on_open),
        "state": st.state,
        "substate": st.substate,
        "position_known": bool(m.position_known),
        "unknown_reason": None if m.position_known else str(m.unknown_reason),
        "position": {s.name: num(st.wpos.get(s.letter, math.nan)) for s in m.axes.values()},
        "machine_position": {s.name: num(st.mpos.get(s.letter, math.nan)) for s in m.axes.values()},
        "locked": m.controller.locked_reason or None,
        "limits": {
            "soft": bool(s_.get(20)),
            "hard": bool(s_.get(21)),
            "homing": bool(s_.get(22)),
            "homing_direction": int(s_.get(23, 0)),
            "pull_off": float(s_.get(27, 0)),
        },
        "axes": {
            spec.name: {
                "controller_axis": spec.letter,
                "unit": spec.unit,
                "min": spec.minimum,
                "max": spec.maximum,
                "tolerance": spec.tolerance,
                "origin": m.origin[spec.name] if m.position_known else None,
            }
            for spec in m.axes.values()
        },
        "problems": list(m.problems),
        "messages": [msg for msg in i.messages if msg.startswith("[MSG:")],
        "settings": {f"${k}": v for k, v in sorted(s_.items())},
    }
    if not m.position_known:
        doc["to_move"] = "rig motion home" if m.homing_available else "rig motion set-origin"
    typer.echo(json.dumps(doc, default=str))


def _fmt(pos: dict[str, float], motion: Any) -> str:
    return ", ".join(f"{k}={v:.3f} {motion.axes[k].unit}" for k, v in pos.items())


def _accept(m: Any, accept: bool) -> None:
    if accept and not m.position_known:
        pos = m.accept_position()
        typer.echo(f"position accepted: {_fmt(pos, m)}", err=True)


def register(app: typer.Typer, sim: typer.Typer) -> None:
    """Add the ``motion`` command group."""
    group = typer.Typer(
        help="Motion controller: info, home, unlock, set-origin, move, jog.\n\n"
        "Example: rig motion info --motion /dev/ttyACM0 --profile examples/profiles/turntable.toml",
        no_args_is_help=True,
    )
    app.add_typer(group, name="motion")

    @group.command("info")
    def info(
        motion: MotionOpt,
        profile: ProfileOpt,
        traffic: TrafficOpt = False,
        as_json: Annotated[
            bool, typer.Option("--json", help="Print one JSON document on stdout.")
        ] = False,
    ) -> None:
        """Connect and show firmware, settings, state and position.

        Example: rig motion info --motion /dev/ttyACM0 --profile examples/profiles/turntable.toml
        """
        with _session(motion, profile, traffic) as m:
            st = m.status()
            i = m.info
            if as_json:
                _info_json(m, st)
                return
            typer.echo(f"port:      {m.port}")
            typer.echo(f"firmware:  Grbl {i.version}  options {i.options or '-'}")
            typer.echo(f"reset on open: {'yes' if i.reset_on_open else 'no'}")
            typer.echo(
                f"state:     {st.state}" + (f":{st.substate}" if st.substate is not None else "")
            )
            pos = {s.name: st.wpos.get(s.letter, float("nan")) for s in m.axes.values()}
            if m.position_known:
                typer.echo(f"position:  {_fmt(pos, m)}")
                typer.echo("position known: yes")
            else:
                # never a wrong known position: say what the controller reports, and why
                # it cannot be trusted
                typer.echo(f"position:  unknown (the controller reports {_fmt(pos, m)})")
                typer.echo(f"position known: no ({m.unknown_reason})")
                advice = "rig motion home" if m.homing_available else "rig motion set-origin"
                typer.echo(f"to move:   {advice}, or --accept-position if the rig is there")
            mpos = {s.name: st.mpos.get(s.letter, float("nan")) for s in m.axes.values()}
            typer.echo(f"machine:   {_fmt(mpos, m)} (GRBL MPos)")
            if m.controller.locked_reason:
                typer.echo(f"locked:    {m.controller.locked_reason}")
            s_ = i.settings
            typer.echo(
                f"limits:    soft {'on' if s_.get(20) else 'off'} ($20), hard "
                f"{'on' if s_.get(21) else 'off'} ($21), homing {'on' if s_.get(22) else 'off'}"
                f" ($22, direction $23={int(s_.get(23, 0))}, pull-off $27={s_.get(27, 0):g})"
            )
            for spec in m.axes.values():
                if m.position_known:
                    origin = f"origin {m.origin[spec.name]:g} (machine coordinate of 0)"
                elif m.homing_available:
                    origin = f"origin {spec.origin:g} once homed"
                else:
                    origin = "origin not set"
                typer.echo(
                    f"axis {spec.name}: controller {spec.letter}, limits [{spec.minimum:g}, "
                    f"{spec.maximum:g}] {spec.unit}, {origin}, tolerance {spec.tolerance:g}"
                )
            for problem in m.problems:
                typer.echo(f"problem:   {problem}")
            for msg in i.messages:
                if msg.startswith("[MSG:"):
                    typer.echo(f"message:   {msg}")

    @group.command("home")
    def home(motion: MotionOpt, profile: ProfileOpt, traffic: TrafficOpt = False) -> None:
        """Run the homing cycle ($H).

        Example: rig motion home --motion /dev/ttyUSB0 --profile examples/profiles/gantry_xy.toml
        """
        with _session(motion, profile, traffic) as m:
            pos = m.home()
            typer.echo(f"homed: {_fmt(pos, m)}")

    @group.command("unlock")
    def unlock(
        motion: MotionOpt,
        profile: ProfileOpt,
        accept_position: Annotated[
            bool,
            typer.Option(
                "--accept-position",
                help="Also trust the current position (rigs without homing switches).",
            ),
        ] = False,
        traffic: TrafficOpt = False,
    ) -> None:
        """Clear an alarm lock ($X).

        Example: rig motion unlock --motion /dev/ttyACM0 --profile turntable.toml
        """
        with _session(motion, profile, traffic) as m:
            m.unlock(accept_position=accept_position)
            typer.echo("unlocked" + (" (position accepted)" if accept_position else ""))

    @group.command("set-origin")
    def set_origin(
        motion: MotionOpt,
        profile: ProfileOpt,
        at: Annotated[
            str | None,
            typer.Option(
                "--at",
                help="Where the rig is now, e.g. azimuth=90 (default: 0 on every axis).",
            ),
        ] = None,
        traffic: TrafficOpt = False,
    ) -> None:
        """Declare where the rig is now (it is at its zero, or at --at); moves work again.

        Example: rig motion set-origin --motion /dev/ttyACM0 --profile turntable.toml --at azimuth=0
        """
        values = parse_axes(at) if at else {}
        with _session(motion, profile, traffic) as m:
            pos = m.set_origin(values)
            typer.echo(f"origin set: the rig is at {_fmt(pos, m)}")

    @group.command("move")
    def move(
        motion: MotionOpt,
        profile: ProfileOpt,
        to: Annotated[str, typer.Option("--to", help="Target, e.g. azimuth=90 or x=10,y=20.")],
        feed: Annotated[
            float | None, typer.Option("--feed", help="Feed (units/min); default from profile.")
        ] = None,
        relative: Annotated[bool, typer.Option("--relative", help="--to is an offset.")] = False,
        home_first: Annotated[bool, typer.Option("--home", help="Home before moving.")] = False,
        accept_position: AcceptOpt = False,
        traffic: TrafficOpt = False,
    ) -> None:
        """Move to a target and wait until the rig has truly settled.

        Example: rig motion move --motion /dev/ttyACM0 --profile turntable.toml --to azimuth=90
        """
        targets = parse_axes(to)
        with _session(motion, profile, traffic, None if relative else targets) as m:
            if home_first:
                m.home()
            _accept(m, accept_position)
            r = m.move_by(targets, feed=feed) if relative else m.move_to(targets, feed=feed)
            s = r.settle
            typer.echo(
                f"settled at {_fmt(r.position, m)} ({s.settled_at - s.sent_at:.2f} s, "
                f"{s.polls} status polls)"
            )

    @group.command("jog")
    def jog(
        motion: MotionOpt,
        profile: ProfileOpt,
        by: Annotated[str, typer.Option("--by", help="Offset, e.g. azimuth=5 or x=-1.")],
        feed: Annotated[float | None, typer.Option("--feed", help="Jog feed (units/min).")] = None,
        accept_position: AcceptOpt = False,
        traffic: TrafficOpt = False,
    ) -> None:
        """Jog ($J=) by an offset, within the profile's limits.

        Example: rig motion jog --motion /dev/ttyACM0 --profile turntable.toml --by azimuth=5
        """
        deltas = parse_axes(by)
        with _session(motion, profile, traffic) as m:
            _accept(m, accept_position)
            r = m.jog(deltas, feed=feed)
            typer.echo(f"at {_fmt(r.position, m)}")

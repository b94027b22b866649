"""``rig motion info|home|unlock|move|jog``: drive the rig's motion controller."""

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
    ),
]
ProfileOpt = Annotated[str, typer.Option("--profile", help="Rig profile (TOML).")]
TrafficOpt = Annotated[bool, typer.Option("--traffic", help="Log every byte to stderr (hexdump).")]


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


def _fmt(pos: dict[str, float], motion: Any) -> str:
    return ", ".join(f"{k}={v:.3f} {motion.axes[k].unit}" for k, v in pos.items())


def register(app: typer.Typer, sim: typer.Typer) -> None:
    """Add the ``motion`` command group."""
    group = typer.Typer(
        help="Motion controller: info, home, unlock, move, jog.", no_args_is_help=True
    )
    app.add_typer(group, name="motion")

    @group.command("info")
    def info(motion: MotionOpt, profile: ProfileOpt, traffic: TrafficOpt = False) -> None:
        """Connect and show firmware, settings, state and position."""
        with _session(motion, profile, traffic) as m:
            st = m.status()
            i = m.info
            typer.echo(f"port:      {m.port}")
            typer.echo(f"firmware:  Grbl {i.version}  options {i.options or '-'}")
            typer.echo(f"reset on open: {'yes' if i.reset_on_open else 'no'}")
            typer.echo(
                f"state:     {st.state}" + (f":{st.substate}" if st.substate is not None else "")
            )
            pos = {s.name: st.wpos.get(s.letter, float("nan")) for s in m.axes.values()}
            typer.echo(f"position:  {_fmt(pos, m)}")
            lost = m.controller.position_lost
            typer.echo(
                f"position known: {'no (' + m.controller.lost_reason + ')' if lost else 'yes'}"
            )
            if m.controller.locked_reason:
                typer.echo(f"locked:    {m.controller.locked_reason}")
            for spec in m.axes.values():
                typer.echo(
                    f"axis {spec.name}: controller {spec.letter}, limits [{spec.minimum:g}, "
                    f"{spec.maximum:g}] {spec.unit}, tolerance {spec.tolerance:g}"
                )
            for msg in i.messages:
                if msg.startswith("[MSG:"):
                    typer.echo(f"message:   {msg}")

    @group.command("home")
    def home(motion: MotionOpt, profile: ProfileOpt, traffic: TrafficOpt = False) -> None:
        """Run the homing cycle ($H)."""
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
        """Clear an alarm lock ($X)."""
        with _session(motion, profile, traffic) as m:
            m.unlock(accept_position=accept_position)
            typer.echo("unlocked" + (" (position accepted)" if accept_position else ""))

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
        traffic: TrafficOpt = False,
    ) -> None:
        """Move to a target and wait until the rig has truly settled."""
        targets = parse_axes(to)
        with _session(motion, profile, traffic, None if relative else targets) as m:
            if home_first:
                m.home()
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
        traffic: TrafficOpt = False,
    ) -> None:
        """Jog ($J=) by an offset, within the profile's limits."""
        deltas = parse_axes(by)
        with _session(motion, profile, traffic) as m:
            r = m.jog(deltas, feed=feed)
            typer.echo(f"at {_fmt(r.position, m)}")

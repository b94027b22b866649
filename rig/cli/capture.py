"""``rig capture bracket|probe|lightfield`` and ``rig resume``: the field operator's job."""

from __future__ import annotations

import json
import signal
import sys
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import (
    BarColumn,
    DownloadColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Column
from rich.text import Text

from rig.errors import ConfigError, RigError

capture_app = typer.Typer(
    help="Shoot a bracket, a light probe or a light-field grid into a session directory.\n\n"
    "Example: rig capture probe SHOOT1 --camera usb: --motion /dev/ttyACM0 --profile "
    "examples/profiles/turntable.toml --dry-run",
    no_args_is_help=True,
)

_console = Console(stderr=True, emoji=False)


def register(app: typer.Typer, sim: typer.Typer) -> None:
    """Add ``rig capture ...`` and ``rig resume``."""
    app.add_typer(capture_app, name="capture")
    app.command("resume")(resume_command)


# ---------------------------------------------------------------------------- options


def policy_spec(bracket: str | None, times: str | None) -> dict[str, Any]:
    """Bracket policy JSON from ``--bracket auto|EVS`` or ``--times``."""
    from rig.exposure import parse_evs, parse_times

    if times and bracket and bracket != "auto":
        raise ConfigError("give either --bracket or --times, not both")
    if times:
        return {"times": [str(t) for t in parse_times(times)]}
    if bracket is None or bracket == "auto":
        return {"auto": {"target_snr": 10.0, "max_shots": 9}}
    return {"evs": parse_evs(bracket), "base": None}


def parse_size(text: str) -> tuple[int, int]:
    """``480x320`` -> ``(480, 320)``."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ConfigError(f"--sim-size {text!r}: write it like 480x320") from None
    if w < 16 or h < 16:
        raise ConfigError(f"--sim-size {text!r}: at least 16x16")
    return w, h


def parse_centre(text: str | None) -> list[float] | None:
    """``x=150,y=150`` -> ``[150.0, 150.0]``."""
    if not text:
        return None
    values: dict[str, float] = {}
    for part in text.split(","):
        key, _, value = part.partition("=")
        try:
            values[key.strip()] = float(value)
        except ValueError:
            raise ConfigError(f"--centre {text!r}: write it like x=150,y=150") from None
    if set(values) - {"x", "y"}:
        raise ConfigError(f"--centre {text!r}: only x and y")
    return [values.get("x", 0.0), values.get("y", 0.0)]


class _CountColumn(ProgressColumn):
    """``4/6`` for counted tasks, ``12.3/25.2 MB`` for the byte-counted download."""

    def __init__(self) -> None:
        # never folded: "412.3/825.2 kB" on two lines reads as two numbers
        super().__init__(table_column=Column(no_wrap=True, min_width=14))
        self._count = MofNCompleteColumn()
        self._bytes = DownloadColumn()

    def render(self, task: Any) -> Text:
        column = self._bytes if task.fields.get("bytes") else self._count
        return column.render(task)


class _Display:
    """Turns runner events into rich progress bars, or JSON lines with ``--json``."""

    def __init__(self, *, as_json: bool, total_positions: int, shots_hint: int) -> None:
        self.as_json = as_json
        self.progress: Progress | None = None
        self.total_positions = total_positions
        self.shots_hint = shots_hint
        self.saved = 0
        self.positions: set[str] = set()
        # the download bar counts the bytes really written: files done so far plus the
        # current one (its announced size may be unknown, None, or wrong)
        self._bytes_done = 0
        self._current: tuple[str, int, int] | None = None  # frame, done, announced

    def __enter__(self) -> _Display:
        if not self.as_json:
            self.progress = Progress(
                TextColumn(
                    "{task.description:<10}", table_column=Column(no_wrap=True, min_width=10)
                ),
                BarColumn(),
                _CountColumn(),
                TimeElapsedColumn(table_column=Column(no_wrap=True, min_width=7)),
                TimeRemainingColumn(table_column=Column(no_wrap=True, min_width=7)),
                # the note gives way first on a narrow terminal: cut, not folded
                TextColumn(
                    "{task.fields[note]}",
                    table_column=Column(no_wrap=True, overflow="ellipsis", ratio=1),
                ),
                console=_console,
                transient=False,
            )
            self.progress.__enter__()
            self.t_frames = self.progress.add_task("frames", total=self.shots_hint, note="")
            self.t_pos = self.progress.add_task("positions", total=self.total_positions, note="")
            self.t_dl = self.progress.add_task("download", total=1, note="", bytes=True)
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if self.progress is not None:
            if exc_type is None:  # done: the real count replaces the dry-run estimate
                self.progress.update(self.t_frames, total=max(self.saved, 1), completed=self.saved)
            self.progress.__exit__(None, None, None)

    def __call__(self, event: dict[str, Any]) -> None:
        if self.as_json:
            sys.stdout.write(json.dumps(event, default=str) + "\n")
            sys.stdout.flush()
            return
        p = self.progress
        if p is None:
            return
        kind = event["event"]
        if kind == "metered":
            p.console.print(
                f"[cyan]{event['position']}[/]: {', '.join(event['times'])}  ({event['reason']})",
                highlight=False,
            )
        elif kind == "move":
            p.update(self.t_pos, note=f"-> {event['position']} {event['target']}")
        elif kind == "settled":
            self.positions.add(event["position"])
            p.update(self.t_pos, completed=len(self.positions), note=event["position"])
        elif kind == "expose":
            p.update(
                self.t_frames, note=f"{event['position']}/{event['index']} {event['exposure']}"
            )
        elif kind == "download":
            frame, done = event["frame"], int(event["done"])
            if self._current is not None and self._current[0] != frame:
                self._bytes_done += self._current[1]  # the previous file is complete
            announced = int(event["total"] or 0)
            self._current = (frame, done, announced)
            p.update(
                self.t_dl,
                total=max(self._bytes_done + max(announced, done), 1),
                completed=self._bytes_done + done,
                note=frame,
            )
        elif kind == "saved":
            if self._current is not None:  # every file of the shot is on disk
                self._bytes_done += self._current[1]
                self._current = None
                p.update(self.t_dl, total=max(self._bytes_done, 1), completed=self._bytes_done)
            self.saved += 1
            self.positions.add(event["position"])
            p.update(self.t_pos, completed=len(self.positions))
            total = max(self.shots_hint, self.saved)
            p.update(self.t_frames, completed=self.saved, total=total)
        elif kind == "reshoot":
            p.console.print(
                f"[yellow]reshoot[/] {escape(event['frame'])}: {escape(event['why'])}",
                highlight=False,
                soft_wrap=True,
            )
        elif kind == "orphan":
            p.console.print(
                f"[yellow]orphan[/] {escape(event['path'])}: {escape(event['why'])}",
                highlight=False,
                soft_wrap=True,
            )


@contextmanager
def _ctrl_c(runner_ref: list[Any]) -> Iterator[None]:
    """First Ctrl-C: finish the current frame and stop resumable. Second: abort now."""
    previous = signal.getsignal(signal.SIGINT)
    presses = {"n": 0}

    def handler(signum: int, frame: Any) -> None:
        presses["n"] += 1
        if presses["n"] == 1 and runner_ref:
            _console.print(
                "\n[yellow]stopping after the current frame[/] (Ctrl-C again to abort now)"
            )
            runner_ref[0].request_stop()
            return
        signal.signal(signal.SIGINT, previous)
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def run_session(
    out: Path,
    spec: Mapping[str, Any] | None,
    *,
    camera_url: str | None,
    motion_url: str | None,
    profile: Path | None,
    dry_run: bool = False,
    as_json: bool = False,
    time_scale: float | None = None,
    sim_size: str | None = None,
    accept_position: bool = False,
    check_frame: bool = False,
) -> int:
    """Start (``spec`` given) or resume (``spec`` None) a session; print the summary."""
    from rig import devices
    from rig.journal import CaptureDir
    from rig.plans import Exposure, summarize
    from rig.runner import Interrupted, Runner
    from rig.session import build_plan

    d = CaptureDir(out)
    resuming = spec is None
    if not resuming and not dry_run:  # refuse a bad output before any device is touched
        if out.exists() and not out.is_dir():
            raise ConfigError(f"{out} is a file; give a directory for the new session")
        if d.exists():
            raise ConfigError(
                f"{out} already holds a session; run `rig resume {out}` to finish it, or "
                "choose another directory"
            )
        if out.exists() and any(out.iterdir()):
            raise ConfigError(
                f"{out} is not empty and holds no session; choose a new or empty directory"
            )
    profile_data = None
    if resuming:
        info = d.read_session()
        spec = info["plan"]
        recorded = info.get("devices", {})
        camera_url = camera_url or recorded.get("camera_url")
        motion_url = motion_url or recorded.get("motion_url")
        profile = profile or (Path(recorded["profile"]) if recorded.get("profile") else None)
        profile_data = recorded.get("profile_data")
        sim_size = sim_size or recorded.get("sim_size")
        if time_scale is None:
            time_scale = recorded.get("time_scale")
    if not camera_url:
        raise ConfigError("no camera: pass --camera URL (usb:, ptpip://HOST, sim:)")
    rig_profile: Any = profile
    if profile is None and profile_data:
        from rig.profile import parse_profile

        rig_profile = parse_profile(profile_data, "session.json profile")
    needs_motion = spec["name"] in ("probe", "lightfield")
    if needs_motion and not motion_url:
        raise ConfigError(f"a {spec['name']} needs --motion URL (and --profile FILE)")
    if needs_motion and rig_profile is None:
        raise ConfigError(f"a {spec['name']} needs --profile FILE for {motion_url}")

    size = parse_size(sim_size) if sim_size else (480, 320)
    with devices.connect(
        camera_url,
        motion_url,
        rig_profile,
        time_scale=time_scale,
        scene_hint=spec["name"],
        sim_size=size,
        truth_dir=None if dry_run else out / "truth",  # simulated cameras only
    ) as (camera, rig):
        if spec["name"] == "lightfield" and not spec.get("centre") and rig is not None:
            c = rig.centre()
            spec = {**spec, "centre": [c.get("x", 0.0), c.get("y", 0.0)]}
        allowed = sorted(camera.allowed_exposure_times())
        worst = [Exposure(t) for t in allowed[:: max(1, len(allowed) // 7)]][:7]
        summary = summarize(
            build_plan(spec),
            assume_bracket=worst,
            move_seconds=(rig.estimate_seconds if rig is not None else None),
            bytes_per_frame=devices.bytes_per_shot(camera),
            link_bytes_per_s=devices.link_bytes_per_s(camera),
            current_time=camera.current_exposure_time(),
        )
        if rig is not None:
            for move in summary.moves:  # an impossible plan fails before anything moves
                rig.check(move.target)
        if check_frame:  # the ball's framing, before anything moves or is written
            from rig.framecheck import check_camera, format_report

            report, _ = check_camera(camera.camera)
            for line in format_report(report):
                _console.print(escape(line), highlight=False)
            if not report.go:
                return 1
        if dry_run:
            if as_json:
                _dry_run_json(summary, spec)
            else:
                _print_dry_run(summary, spec)
            return 0
        runner_ref: list[Any] = []
        display = _Display(
            as_json=as_json,
            total_positions=max(1, len(summary.positions)),
            shots_hint=len(summary.shots),
        )
        devices_info = {
            "camera_url": camera_url,
            "motion_url": motion_url,
            "profile": str(profile.resolve()) if profile else None,
            "sim_size": sim_size,
            "time_scale": time_scale,
            "lens": getattr(camera, "lens", None),
        }
        try:
            with display, _ctrl_c(runner_ref):
                if not resuming:
                    from rig.session import _software

                    d.create(
                        {
                            "plan": dict(spec),
                            "devices": {
                                **devices_info,
                                "camera": camera.describe(),
                                "rig": rig.describe() if rig else None,
                            },
                            "software": _software(),
                        }
                    )
                ask = _ask_position if (sys.stdin.isatty() and not as_json) else None
                runner = Runner(
                    d,
                    camera,
                    rig,
                    on_event=display,
                    accept_position=accept_position,
                    confirm_position=ask,
                )
                runner_ref.append(runner)
                result = runner.run(build_plan(spec), estimate_bytes=summary.disk_bytes)
        except Interrupted:
            _console.print(f"[yellow]stopped[/]; resume with: rig resume {out}", soft_wrap=True)
            return 130
        except KeyboardInterrupt:  # the second Ctrl-C
            _console.print(
                f"aborted: everything journaled so far is kept; `rig resume {out}` continues",
                soft_wrap=True,
            )
            return 130
        except RigError as exc:
            _console.print(
                f"[bold red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True
            )
            if d.exists():
                _console.print(
                    "the session is consistent; after fixing it run: "
                    f"rig resume {escape(str(out))}",
                    soft_wrap=True,
                    highlight=False,
                )
            else:  # nothing was created: there is no session to resume
                _console.print(
                    f"no session was started in {escape(str(out))}; after fixing it run the "
                    "same command again",
                    soft_wrap=True,
                    highlight=False,
                )
            return 2
    _console.print(
        f"[green]done[/]: {result.shot} shot, {result.skipped} already there, "
        f"{result.wall_s:.1f} s -> {out}"
    )
    if as_json:
        sys.stdout.write(json.dumps({"event": "complete", "dir": str(out)}) + "\n")
    return 0


def _ask_position(question: str) -> bool:
    """Ask the operator (an interactive terminal only) whether the rig is where it says."""
    _console.print(f"[yellow]{escape(question)}[/]", highlight=False, soft_wrap=True)
    try:
        answer = input("  the rig is there [y/N]: ")
    except EOFError:
        return False
    return answer.strip().lower() in ("y", "yes")


def _dry_run_json(summary: Any, spec: Mapping[str, Any]) -> None:
    """``--dry-run --json``: the plan, its shots and the estimate as one JSON document."""
    from rig.exposure import format_time

    doc = {
        "plan": dict(spec),
        "positions": list(summary.positions),
        "metered": bool(summary.metered),
        "shots": [
            {
                "position": s.position,
                "exposure_time": str(s.exposure.exposure_time),
                "display": format_time(s.exposure.exposure_time),
            }
            for s in summary.shots
        ],
        "moves": [{"position": m.position, "target": dict(m.target)} for m in summary.moves],
        "estimate": {
            "seconds": summary.total_s,
            "exposure_s": summary.exposure_s,
            "motion_s": summary.motion_s,
            "transfer_s": summary.transfer_s,
            "disk_bytes": summary.disk_bytes,
        },
    }
    sys.stdout.write(json.dumps(doc, default=str) + "\n")
    sys.stdout.flush()


def _print_dry_run(summary: Any, spec: Mapping[str, Any]) -> None:
    from rig.exposure import format_time

    c = Console()
    c.print(f"[bold]plan[/]: {spec['name']}  positions: {len(summary.positions)}")
    if summary.metered:
        c.print(
            "brackets are metered at each position; the estimate assumes up to "
            f"{len(summary.shots) // max(1, len(summary.positions))} shots each"
        )
    by_pos: dict[str, list[str]] = {}
    for s in summary.shots:
        by_pos.setdefault(s.position, []).append(format_time(s.exposure.exposure_time))
    for pos, times in by_pos.items():
        c.print(f"  {pos}: {', '.join(times)}")
    c.print(
        f"shots: {len(summary.shots)}  time: ~{summary.total_s:.0f} s (exposure "
        f"{summary.exposure_s:.1f} s, motion {summary.motion_s:.1f} s, transfer "
        f"{summary.transfer_s:.1f} s)  disk: ~{summary.disk_bytes / 1e6:.0f} MB"
    )


# ---------------------------------------------------------------------------- commands

_CAMERA = typer.Option(
    ..., "--camera", help="Camera URL: usb:, usb:VID:PID, ptpip://HOST, sim:", envvar="RIG_CAMERA"
)
_MOTION = typer.Option(
    ..., "--motion", help="Motion URL: /dev/ttyACM0, socket://, sim://grbl", envvar="RIG_MOTION"
)
_PROFILE = typer.Option(..., "--profile", help="Rig profile (TOML).", envvar="RIG_PROFILE")
_BRACKET = typer.Option("auto", "--bracket", help="auto, or EV steps like -4,-2,0,2,4.")
_TIMES = typer.Option(None, "--times", help="Explicit times like 1/1000,1/60,1/4.")
_DRY = typer.Option(False, "--dry-run", help="Print shots, time and disk; move nothing.")
_JSON = typer.Option(
    False,
    "--json",
    help="JSON on stdout: progress events as JSON lines (the dry run: one document); "
    "human text on stderr.",
)
_SCALE = typer.Option(
    None,
    "--time-scale",
    help="Simulated devices only: wall seconds per simulated second (1 = real timings, "
    "0.1 = ten times faster, 0 = instant).",
)
_SIMSIZE = typer.Option(None, "--sim-size", help="Simulated camera only: frame size WxH.")


@capture_app.command("bracket")
def capture_bracket(
    out: Path = typer.Argument(..., help="New session directory."),
    camera: str = _CAMERA,
    bracket: str = _BRACKET,
    times: str | None = _TIMES,
    f_number: float | None = typer.Option(None, "--f-number"),
    iso: int | None = typer.Option(None, "--iso"),
    dry_run: bool = _DRY,
    as_json: bool = _JSON,
    time_scale: float | None = _SCALE,
    sim_size: str | None = _SIMSIZE,
) -> None:
    """One bracket where the camera is now.

    Example: rig capture bracket B1 --camera usb: --bracket -2,0,2 --dry-run
    """
    spec = {
        "name": "bracket",
        "policy": policy_spec(bracket, times),
        "f_number": f_number,
        "iso": iso,
    }
    raise typer.Exit(
        run_session(
            out,
            spec,
            camera_url=camera,
            motion_url=None,
            profile=None,
            dry_run=dry_run,
            as_json=as_json,
            time_scale=time_scale,
            sim_size=sim_size,
        )
    )


@capture_app.command("probe")
def capture_probe(
    out: Path = typer.Argument(..., help="New session directory."),
    camera: str = _CAMERA,
    motion: str = _MOTION,
    profile: Path = _PROFILE,
    azimuths: str = typer.Option("0,90", "--azimuths", help="Views in degrees."),
    bracket: str = _BRACKET,
    times: str | None = _TIMES,
    f_number: float | None = typer.Option(None, "--f-number"),
    iso: int | None = typer.Option(None, "--iso"),
    dry_run: bool = _DRY,
    as_json: bool = _JSON,
    time_scale: float | None = _SCALE,
    sim_size: str | None = _SIMSIZE,
    check_frame: bool = typer.Option(
        False, "--check-frame", help="First check the ball's framing and focus in live view."
    ),
) -> None:
    """A light probe: a bracket of the mirror ball at each azimuth (0 and 90 by default).

    Example: rig capture probe SHOOT1 --camera usb: --motion /dev/ttyACM0 --profile
    examples/profiles/turntable.toml --bracket auto
    """
    try:
        az = [float(a) for a in azimuths.split(",") if a.strip()]
    except ValueError:
        raise ConfigError(f"--azimuths {azimuths!r} is not a list of degrees") from None
    spec = {
        "name": "probe",
        "policy": policy_spec(bracket, times),
        "azimuths": az,
        "f_number": f_number,
        "iso": iso,
    }
    raise typer.Exit(
        run_session(
            out,
            spec,
            camera_url=camera,
            motion_url=motion,
            profile=profile,
            dry_run=dry_run,
            as_json=as_json,
            time_scale=time_scale,
            sim_size=sim_size,
            check_frame=check_frame,
        )
    )


@capture_app.command("lightfield")
def capture_lightfield(
    out: Path = typer.Argument(..., help="New session directory."),
    camera: str = _CAMERA,
    motion: str = _MOTION,
    profile: Path = _PROFILE,
    nx: int = typer.Option(5, "--nx", help="Grid columns."),
    ny: int = typer.Option(5, "--ny", help="Grid rows."),
    spacing: float = typer.Option(10.0, "--spacing", help="Grid spacing, mm."),
    centre: str | None = typer.Option(
        None, "--centre", help="Grid centre like x=150,y=150 (default: middle of travel)."
    ),
    bracket: str = _BRACKET,
    times: str | None = _TIMES,
    f_number: float | None = typer.Option(None, "--f-number"),
    iso: int | None = typer.Option(None, "--iso"),
    dry_run: bool = _DRY,
    as_json: bool = _JSON,
    time_scale: float | None = _SCALE,
    sim_size: str | None = _SIMSIZE,
) -> None:
    """A light-field grid (serpentine), one bracket or one exposure per position.

    Example: rig capture lightfield GRID1 --camera usb: --motion /dev/ttyUSB0 --profile
    examples/profiles/gantry_xy.toml --nx 3 --ny 3 --spacing 10 --times 1/60
    """
    spec = {
        "name": "lightfield",
        "policy": policy_spec(bracket, times),
        "nx": nx,
        "ny": ny,
        "spacing_mm": spacing,
        "centre": parse_centre(centre),
        "f_number": f_number,
        "iso": iso,
    }
    raise typer.Exit(
        run_session(
            out,
            spec,
            camera_url=camera,
            motion_url=motion,
            profile=profile,
            dry_run=dry_run,
            as_json=as_json,
            time_scale=time_scale,
            sim_size=sim_size,
        )
    )


def resume_command(
    out: Path = typer.Argument(..., help="Session directory to finish."),
    camera: str | None = typer.Option(
        None,
        "--camera",
        help="Camera URL instead of the one the session recorded.",
        envvar="RIG_CAMERA",
    ),
    motion: str | None = typer.Option(
        None,
        "--motion",
        help="Motion URL instead of the one the session recorded.",
        envvar="RIG_MOTION",
    ),
    profile: Path | None = typer.Option(
        None,
        "--profile",
        help="Rig profile instead of the one the session recorded.",
        envvar="RIG_PROFILE",
    ),
    as_json: bool = _JSON,
    time_scale: float | None = _SCALE,
    sim_size: str | None = _SIMSIZE,
    accept_position: bool = typer.Option(
        False,
        "--accept-position",
        help="When the rig's position is unknown (its controller reset), trust the position "
        "it reports: a rig without homing that you put there by hand.",
    ),
) -> None:
    """Re-verify what a session holds and shoot only what is missing.

    The devices are the ones the session recorded unless --camera, --motion or --profile
    (or RIG_CAMERA, RIG_MOTION, RIG_PROFILE) say otherwise.

    Example: rig resume SHOOT1
    """
    raise typer.Exit(
        run_session(
            out,
            None,
            camera_url=camera,
            motion_url=motion,
            profile=profile,
            as_json=as_json,
            time_scale=time_scale,
            sim_size=sim_size,
            accept_position=accept_position,
        )
    )

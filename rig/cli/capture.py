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


def policy_spec(bracket: str | None, times: str | None, base: str | None = None) -> dict[str, Any]:
    """Bracket policy JSON from ``--bracket auto|EVS [--base TIME]`` or ``--times``.

    Only the text is checked here (``abc``, ``1/0``, a time or step given twice); the
    camera's range is checked once the camera is connected, before anything moves.
    """
    from rig.exposure import parse_evs, parse_time, parse_times

    if times is not None and bracket and bracket != "auto":
        raise ConfigError("give either --bracket or --times, not both")
    if times is not None:
        if base is not None:
            raise ConfigError("--base centres EV steps (--bracket -2,0,2); --times are absolute")
        return {"times": [str(t) for t in parse_times(times)]}
    if bracket is None or bracket.strip().lower() == "auto":
        if base is not None:
            raise ConfigError(
                "--base centres EV steps: give them with --bracket, e.g. --bracket -2,0,2 "
                f"--base {base}"
            )
        return {"auto": {"target_snr": 10.0, "max_shots": 9}}
    evs = parse_evs(bracket)
    centre = str(parse_time(base)) if base is not None else None
    return {"evs": [str(e) for e in evs], "base": centre}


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
            for note in event.get("notes") or ():
                p.console.print(f"[yellow]note[/]: {escape(note)}", highlight=False)
        elif kind == "note":
            p.console.print(f"[yellow]note[/]: {escape(event['text'])}", highlight=False)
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
    image_format: str | None = None,
) -> int:
    """Start (``spec`` given) or resume (``spec`` None) a session; print the summary."""
    from rig import devices
    from rig.estimate import estimate
    from rig.journal import CaptureDir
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
        image_format = image_format or recorded.get("format")
        if time_scale is None:
            time_scale = recorded.get("time_scale")
    if not camera_url:
        raise ConfigError("no camera: pass --camera URL (usb:, ptpip://HOST, sim:)")
    rig_profile: Any = profile
    if profile is None and profile_data:
        from rig.profile import parse_profile

        rig_profile = parse_profile(profile_data, "session.json profile")
    name = spec["name"]
    scene_hint = name
    if name == "python":  # what the plan moves tells which rig (and simulated scene) it needs
        scene_hint = _plan_scene(spec, root=out if resuming else None)
    needs_motion = scene_hint in ("probe", "lightfield")
    what = f"a {name}" if name != "python" else f"the plan {spec['ref']} (it moves the rig)"
    if needs_motion and not motion_url:
        raise ConfigError(f"{what} needs --motion URL (and --profile FILE)")
    if needs_motion and rig_profile is None:
        raise ConfigError(f"{what} needs --profile FILE for {motion_url}")

    size = parse_size(sim_size) if sim_size else (480, 320)
    with devices.connect(
        camera_url,
        motion_url,
        rig_profile,
        time_scale=time_scale,
        scene_hint=scene_hint,
        sim_size=size,
        image_format=image_format or "auto",
        truth_dir=None if dry_run else out / "truth",  # simulated cameras only
    ) as (camera, rig):
        if spec["name"] == "lightfield" and not spec.get("centre") and rig is not None:
            c = rig.centre()
            spec = {**spec, "centre": [c.get("x", 0.0), c.get("y", 0.0)]}
        plan_spec = spec
        root = out if resuming else None  # a resumed Python plan runs the session's copy
        # exposures are snapped or refused here, exactly as the run will, before anything
        # moves; the dry run then measures the camera with test shots
        summary = estimate(lambda: build_plan(plan_spec, root=root), camera, rig, test_shot=False)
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
            summary = estimate(
                lambda: build_plan(plan_spec, root=root), camera, rig, test_shot=True
            )
            if as_json:
                _dry_run_json(summary, spec, image_format=camera.image_format)
            else:
                _print_dry_run(summary, spec, image_format=camera.image_format)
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
            "format": camera.image_format,
        }
        try:
            with display, _ctrl_c(runner_ref):
                if not resuming:
                    from rig.session import _software, keep_plan_copy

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
                    keep_plan_copy(out, spec)  # a Python plan: resume runs this copy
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
                result = runner.run(build_plan(spec, root=out), estimate_bytes=summary.disk_bytes)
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


def _plan_scene(spec: Mapping[str, Any], *, root: Path | None = None) -> str:
    """``probe``, ``lightfield`` or ``bracket``: what a Python plan's moves say it shoots."""
    from fractions import Fraction

    from rig.plans import Exposure, summarize
    from rig.session import build_plan

    axes: set[str] = set()
    plan = build_plan(spec, root=root)
    for move in summarize(plan, assume_bracket=[Exposure(Fraction(1, 60))]).moves:
        axes.update(move.target)
    if "azimuth" in axes:
        return "probe"
    return "lightfield" if axes else "bracket"


def _dry_run_json(summary: Any, spec: Mapping[str, Any], *, image_format: str | None) -> None:
    """``--dry-run --json``: the plan, its snapped shots and the estimate as one document."""
    doc = {"plan": dict(spec), "format": image_format, **summary.as_json()}
    sys.stdout.write(json.dumps(doc, default=str) + "\n")
    sys.stdout.flush()


def _print_dry_run(summary: Any, spec: Mapping[str, Any], *, image_format: str | None) -> None:
    from rig.exposure import format_time

    c = Console()
    name = spec["name"] if spec["name"] != "python" else f"python {spec['ref']}"
    c.print(
        f"[bold]plan[/]: {escape(name)}  positions: {len(summary.positions)}  format: "
        f"{image_format or 'as the camera is set'}",
        highlight=False,
    )
    if summary.metered:
        c.print(
            "brackets are metered at each position; the bracket metered here (where the rig "
            f"is now) is assumed at every one ({summary.test_shots} test shot(s) in all)",
            highlight=False,
        )
    by_pos: dict[str, list[str]] = {}
    for s in summary.shots:
        by_pos.setdefault(s.position, []).append(format_time(s.exposure.exposure_time))
    for pos, times in by_pos.items():
        c.print(f"  {pos}: {', '.join(times)}", highlight=False)
    for note in summary.notes:
        c.print(f"[yellow]note[/]: {escape(note)}", highlight=False)
    cost = summary.cost
    scale = f"; clock scale {cost.clock_scale:g}" if cost.clock_scale != 1 else ""
    parts = [
        f"exposure {summary.exposure_s * cost.clock_scale:.1f} s",
        f"camera {summary.overhead_s:.1f} s",
        f"transfer {summary.transfer_s:.1f} s",
    ]
    if summary.motion_s:
        parts.append(f"motion {summary.motion_s:.1f} s")
    if summary.homing_s:
        parts.append(f"homing {summary.homing_s:.1f} s, up to {summary.homing_max_s:.1f} s")
    if summary.metering_s:
        parts.append(f"metering {summary.metering_s:.1f} s")
    if cost.first_shot_extra_s and (summary.shots or summary.test_shots):
        parts.append(f"first shot +{cost.first_shot_extra_s:.1f} s")
    if summary.hidden_s >= 0.05:
        parts.append(f"overlap -{summary.hidden_s:.1f} s")
    c.print(
        f"shots: {len(summary.shots)}  time: ~{_duration(summary.total_s)} ({', '.join(parts)})"
        f"  disk: ~{_size(summary.disk_bytes)} ({_size(cost.bytes_per_shot)} per shot, from "
        f"{cost.source}{scale})",
        highlight=False,
    )


def _duration(seconds: float) -> str:
    if seconds < 100:
        return f"{seconds:.0f} s" if seconds >= 10 else f"{seconds:.1f} s"
    if seconds < 3600:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


def _size(n: float) -> str:
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{n:.0f} B"


# ---------------------------------------------------------------------------- commands

_CAMERA = typer.Option(
    ..., "--camera", help="Camera URL: usb:, usb:VID:PID, ptpip://HOST, sim:", envvar="RIG_CAMERA"
)
_MOTION = typer.Option(
    ..., "--motion", help="Motion URL: /dev/ttyACM0, socket://, sim://grbl", envvar="RIG_MOTION"
)
_PROFILE = typer.Option(..., "--profile", help="Rig profile (TOML).", envvar="RIG_PROFILE")
# a user plan may not move anything: motion and profile are optional there
_MOTION_ANY = typer.Option(
    None, "--motion", help="Motion URL: /dev/ttyACM0, socket://, sim://grbl", envvar="RIG_MOTION"
)
_PROFILE_ANY = typer.Option(None, "--profile", help="Rig profile (TOML).", envvar="RIG_PROFILE")
_BRACKET = typer.Option(
    "auto",
    "--bracket",
    help="auto (meter and choose the fewest shots), or EV steps like -4,-2,0,2,4 centred on "
    "the metered exposure (or on --base).",
)
_BASE = typer.Option(
    None, "--base", help="Centre of the EV steps, like 1/125 (default: metered at each position)."
)
_TIMES = typer.Option(
    None,
    "--times",
    help="Explicit times like 1/1000,1/60,1/4 (each within 1/3 stop of a camera setting).",
)
_FORMAT = typer.Option(
    "auto",
    "--format",
    help="Files per shot: raw+jpeg, raw or jpeg; auto = raw+jpeg where the body offers RAW.",
)
_DRY = typer.Option(
    False,
    "--dry-run",
    help="Print the snapped times, time and disk; move nothing. Takes test shots (deleted "
    "from the card) to time the camera, and meters here when the plan meters.",
)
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
    base: str | None = _BASE,
    times: str | None = _TIMES,
    image_format: str = _FORMAT,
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
        "policy": policy_spec(bracket, times, base),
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
            image_format=image_format,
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
    base: str | None = _BASE,
    times: str | None = _TIMES,
    image_format: str = _FORMAT,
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
        "policy": policy_spec(bracket, times, base),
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
            image_format=image_format,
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
    base: str | None = _BASE,
    times: str | None = _TIMES,
    image_format: str = _FORMAT,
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
        "policy": policy_spec(bracket, times, base),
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
            image_format=image_format,
        )
    )


@capture_app.command("plan")
def capture_plan(
    plan: str = typer.Argument(
        ..., metavar="FILE.py:FUNCTION", help="A Python plan: a file and its plan function."
    ),
    out: Path = typer.Argument(..., help="New session directory."),
    param: list[str] = typer.Option(
        [], "--param", "-p", help="A plan argument NAME=VALUE (repeatable), e.g. --param views=8."
    ),
    camera: str = _CAMERA,
    motion: str | None = _MOTION_ANY,
    profile: Path | None = _PROFILE_ANY,
    image_format: str = _FORMAT,
    dry_run: bool = _DRY,
    as_json: bool = _JSON,
    time_scale: float | None = _SCALE,
    sim_size: str | None = _SIMSIZE,
) -> None:
    r"""Run your own plan: a generator function in a Python file, from any directory.

    The file is copied into the session, so `rig resume` runs exactly the plan that
    started it. Example:

        rig capture plan examples/plans/turntable_ring.py:plan ring --param views=8 \
            --camera sim: --motion sim://grbl --profile examples/profiles/turntable.toml
    """
    from rig.session import python_plan_spec

    spec = python_plan_spec(plan, param)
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
            image_format=image_format,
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

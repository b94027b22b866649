"""The session runner: executes a plan, journals every step, resumes after a crash.

What it guarantees:

- A frame is journaled (``saved``) only after every file of its shot is on disk,
  fsynced, renamed and hashed. The journal is the truth for resume.
- Resume replays the plan against the journal: positions whose frames are all saved
  and verified are skipped without moving; metered brackets are replayed from the
  journal, never re-metered, so the plan is the same plan.
- Downloads overlap the next move: the last shot of a position streams to disk while
  the rig moves to the next position (the camera is idle then; a PTP session runs one
  transaction at a time, so a download never overlaps a capture). The next shot
  starts once the previous shot's files are on disk (fsynced, renamed); its
  ``saved`` record is fsynced meanwhile, and the frame counts only once it is.
- First Ctrl-C: the current shot is finished and saved, motion is held, the journal
  says ``interrupted``, and the run exits resumable. A second Ctrl-C stops at once;
  the journal is still consistent because records are only ever appended after the
  fact.
- Device faults (a pulled cable, an alarm) and a full disk stop the run with a clear
  message and leave it resumable.
- Every move is journaled twice: ``moving`` (fsynced before the move is sent) and
  ``moved`` once it settled. A rig whose position is unknown when a run's first move is
  due (a controller that reset: power loss, the reset-on-open) is never moved on from
  its controller's fresh 0: a rig that homes is homed per its profile; one that cannot
  makes the run ask the operator (``confirm_position``) or stop with PositionUnknown,
  before anything moves.
"""

from __future__ import annotations

import contextlib
import math
import queue
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any

from rig.errors import ConfigError, DeviceError, RigError, StorageError
from rig.exposure import (
    ExposureRange,
    Metering,
    NoiseModel,
    check_ev_span,
    format_time,
    nearest,
    plan_bracket,
    snap_time,
)
from rig.journal import CaptureDir, Journal, free_bytes, sha256_file
from rig.metering import meter_scene, metering_shot
from rig.plans import Auto, EVs, Expose, Exposure, Meter, Move, Plan, Settle, resolve_static
from rig.protocols import Camera, CapturedObject, Rig, SavedFile

Event = dict[str, Any]
EventSink = Callable[[Event], None]


class Interrupted(RigError, KeyboardInterrupt):
    """The operator stopped the run; it is resumable."""


class PositionUnknown(DeviceError):
    """The rig's position is unknown (its controller reset) and the rig cannot home."""


@dataclass
class RunResult:
    """What a run did."""

    shot: int = 0
    skipped: int = 0
    moved: int = 0
    metered: int = 0
    complete: bool = False
    wall_s: float = 0.0
    orphaned: list[Path] = field(default_factory=list)


@dataclass(frozen=True)
class _Record:
    """A journal record for the download worker to append in queue order."""

    kind: str
    data: dict[str, Any]


@dataclass
class _Done:
    files: list[dict[str, Any]]
    exposure: Exposure


class Runner:
    """Run a plan on a camera (and optionally a rig) into a capture directory.

    Parameters
    ----------
    directory : CaptureDir
        Where the session lives (made by :meth:`CaptureDir.create` first).
    camera : Camera
        The camera.
    rig : Rig, optional
        The motion side; plans with Move steps need one.
    on_event : callable, optional
        Receives progress events (dicts with ``event`` and fields) for the CLI.
    noise : NoiseModel, optional
        Sensor noise for the auto bracket planner.
    delete_from_card : bool
        Delete each object from the card after it is saved.
    accept_position : bool
        When the rig's position is unknown, trust the position its controller reports
        (the operator has put the rig there by hand).
    confirm_position : callable, optional
        ``confirm_position(question) -> bool``: asked instead of failing when the
        position is unknown; True accepts the reported position.
    """

    def __init__(
        self,
        directory: CaptureDir,
        camera: Camera,
        rig: Rig | None = None,
        *,
        on_event: EventSink | None = None,
        noise: NoiseModel | None = None,
        delete_from_card: bool = False,
        accept_position: bool = False,
        confirm_position: Callable[[str], bool] | None = None,
    ) -> None:
        self.dir = directory
        self.confirm_position = confirm_position
        self.camera = camera
        self.rig = rig
        self.emit = on_event or (lambda e: None)
        self.noise = noise or NoiseModel()
        self.delete_from_card = delete_from_card
        self.accept_position = accept_position
        self._locked: tuple[float | None, int | None] | None = None
        self.journal = Journal.open(directory.journal_file)
        self._journal_lock = threading.Lock()
        self._stop = threading.Event()
        self._downloads: queue.Queue[Any] = queue.Queue()
        self._download_error: BaseException | None = None
        # shots whose bytes are still coming over the camera link (not yet journaled is
        # fine: the next shot needs the link, not the journal)
        self._transfers = 0
        self._transfers_cv = threading.Condition()
        self._worker: threading.Thread | None = None
        self._range: ExposureRange | None = None
        self._noted: set[Fraction] = set()
        self.position: str | None = None
        self._pending: Move | None = None
        self._done: dict[tuple[str, int], _Done] = {}
        self._metered: dict[str, list[Exposure]] = {}
        self._moves = 0

    # ------------------------------------------------------------------ journal replay

    def _replay(self) -> list[Path]:
        """Verify what the journal vouches for; sweep the rest aside."""
        vouched: set[Path] = set()
        damaged: dict[Path, str] = {}  # journaled files that fail their check: why
        latest: dict[tuple[str, int], dict[str, Any]] = {}
        for rec in self.journal.of_kind("saved"):  # a reshot frame's last record wins
            latest[(rec["position"], int(rec["index"]))] = rec
        for key, rec in latest.items():
            files = rec["files"]
            problems = []
            for f in files:
                path = self.dir.root / f["file"]
                if not path.exists():
                    problems.append(f"{f['file']} is missing")
                elif path.stat().st_size != f["size"]:
                    why = f"is {path.stat().st_size:,} bytes, the journal says {f['size']:,}"
                    problems.append(f"{f['file']} {why}")
                    damaged[path.resolve()] = why
                elif sha256_file(path) != f["sha256"]:
                    why = "does not match the sha256 the journal recorded for it"
                    problems.append(f"{f['file']} {why}")
                    damaged[path.resolve()] = why
            if not problems:
                self._done[key] = _Done(files, Exposure.from_json(rec["exposure"]))
                if self._locked is None:
                    first = Exposure.from_json(rec["exposure"])
                    self._locked = (first.f_number, first.iso)
                vouched.update((self.dir.root / f["file"]).resolve() for f in files)
            else:
                bad = ", ".join(p.split(" ")[0] for p in problems)
                for f in files:
                    path = (self.dir.root / f["file"]).resolve()
                    if path.exists() and path not in damaged:  # fine, but its shot is not
                        damaged[path] = f"is fine but belongs to a shot that is not ({bad})"
                self.emit(
                    {
                        "event": "reshoot",
                        "position": key[0],
                        "index": key[1],
                        "frame": f"{key[0]}/{key[1]}",
                        "path": files[0]["file"] if files else "",
                        "why": "; ".join(problems) + ": shot again",
                    }
                )
                self._done.pop(key, None)
        for rec in self.journal.of_kind("metered"):
            self._metered[rec["position"]] = [Exposure.from_json(e) for e in rec["exposures"]]
        for rec in self.journal.of_kind("moved"):
            self.position = rec["position"]
        moved: dict[Path, Path] = {}
        removed, orphaned = self.dir.sweep(vouched, moved)
        for p in orphaned:
            source = moved.get(p)
            if source in damaged:
                rel = source.relative_to(self.dir.root.resolve())
                why = f"was {rel}, which {damaged[source]}: kept aside, shot again"
            else:
                why = "on disk but not in the journal: kept aside, shot again"
            self.emit({"event": "orphan", "path": str(p), "why": why})
        if removed:
            self.emit({"event": "cleaned", "count": len(removed)})
        return orphaned

    def _log(self, kind: str, **data: Any) -> dict[str, Any]:
        with self._journal_lock:
            return self.journal.append(kind, **data)

    def _log_behind_downloads(self, kind: str, **data: Any) -> None:
        """Journal a record after the downloads queued so far, off the critical path.

        The download worker appends it in queue order, so the journal keeps the order
        of events (a position's ``moved`` and ``metered`` records precede the ``saved``
        records of its frames, which are queued later) while its fsync overlaps the
        next step instead of delaying it. A crash before it lands loses nothing a
        resume needs: no frame after it is journaled either.
        """
        self._downloads.put(_Record(kind, data))

    # ------------------------------------------------------------------ control

    def request_stop(self) -> None:
        """Finish the current shot, start no further motion, stop (first Ctrl-C)."""
        # A move already under way is allowed to settle (its position stays known);
        # no further move or exposure starts.
        self._stop.set()

    # ------------------------------------------------------------------ devices

    def _exposure_range(self) -> ExposureRange:
        if self._range is None:
            self._range = camera_exposure_range(self.camera)
        return self._range

    def _session_settings(self, exposure: Exposure) -> Exposure:
        """The plan's exposure with the session's aperture and ISO where it leaves them.

        Every frame of a session is shot at the f-number and ISO of its first frame
        unless the plan says otherwise, so a resume on a camera that was reset (or
        touched) between runs cannot change them half-way through a bracket.
        """
        if self._locked is None:
            return exposure
        f_number, iso = self._locked
        return Exposure(
            exposure.exposure_time,
            exposure.f_number if exposure.f_number is not None else f_number,
            exposure.iso if exposure.iso is not None else iso,
        )

    def _check_rig_position(self, move: Move) -> None:
        """Before a run's first move: never move on from a position nobody knows.

        A rig that can home is homed per its profile before its first move (or refused
        by its driver). One that cannot (a turntable without a switch) whose controller
        reset since its position was last set would otherwise move "to 90" from its
        fresh 0, wherever the table really is, and label every later view wrong: the
        operator must say where it is first.
        """
        rig = self.rig
        if rig is None or getattr(rig, "position_known", True):
            return
        if getattr(rig, "can_home", True):
            return
        try:
            reported = rig.position()
        except RigError:
            reported = {}
        said = ", ".join(f"{k}={float(v):.3f}" for k, v in reported.items()) or "nothing"
        why = getattr(rig, "unknown_reason", "") or "its controller reset"
        last = [r for r in self.journal.records if r["kind"] in ("moving", "moved")]
        if last:
            rec = last[-1]
            verb = "was moving to" if rec["kind"] == "moving" else "was at"
            history = f"the last run {verb} {rec['position']} {rec.get('target', {})}; "
        else:
            history = ""
        question = (
            f"{rig.label}: the rig's position is unknown ({why}); {history}the controller now "
            f"reports {said}. Is the rig there?"
        )
        if self.accept_position or (
            self.confirm_position is not None and self.confirm_position(question)
        ):
            accepted = rig.accept_position()
            self._log("position", source="accepted", position=accepted, before=move.position)
            return
        root = self.dir.root
        raise PositionUnknown(
            f"{question} Nothing was moved. Put the rig at a known place and run `rig motion "
            "set-origin` (at its zero, or --at AXIS=VALUE) with the same --motion and "
            f"--profile, then `rig resume {root}`; or, if it is where the controller reports, "
            f"`rig resume {root} --accept-position`"
        )

    def _ensure_at(self, position: str) -> None:
        move = self._pending
        if move is None or move.position != position:
            return
        self._pending = None
        # After a restart the rig may have been moved or power-cycled: the first move
        # of a run always goes out; later ones are skipped when already there.
        if self._trust_position and self.position == position:
            return
        if self._stop.is_set():
            raise Interrupted("stopped by the operator")
        if not self._trust_position and self.rig is not None:
            self._check_rig_position(move)  # first move of a run
        if self.rig is None:
            raise ConfigError(
                f"the plan moves to {position} ({dict(move.target)}) but no motion controller "
                "was given; pass --motion URL --profile FILE"
            )
        self.emit({"event": "move", "position": position, "target": dict(move.target)})
        # the intent, fsynced before any byte goes out: a crash or power loss mid-move
        # leaves "moving" without "moved", and the resume knows the rig may be anywhere
        self._log("moving", position=position, target=dict(move.target))
        reached = self.rig.move_to(move.target)
        self.position = position
        self._trust_position = True
        self._moves += 1
        self._log_behind_downloads(
            "moved", position=position, target=dict(move.target), reached=reached
        )
        self.emit({"event": "settled", "position": position, "reached": reached})

    # ------------------------------------------------------------------ downloads

    def _download_worker(self) -> None:
        while True:
            job = self._downloads.get()
            if job is None:
                return
            if isinstance(job, _Record):
                try:
                    self._log(job.kind, **job.data)
                except BaseException as exc:  # handed to the main thread
                    self._download_error = self._download_error or exc
                finally:
                    self._downloads.task_done()
                continue
            released = False

            def release() -> None:
                nonlocal released
                if not released:
                    released = True
                    self._transfer_done()

            try:
                if self._download_error is None:
                    self._save(*job, on_transferred=release)
            except BaseException as exc:  # handed to the main thread
                self._download_error = exc
            finally:
                release()  # after the error is set, so the main thread sees it
                self._downloads.task_done()

    def _wait_transfers(self) -> None:
        """Wait until no download uses the camera link (its journaling may go on)."""
        with self._transfers_cv:
            self._transfers_cv.wait_for(lambda: self._transfers == 0)
        if self._download_error is not None:
            self._wait_downloads()  # let the failed job finish, then raise its error

    def _transfer_done(self) -> None:
        with self._transfers_cv:
            self._transfers -= 1
            self._transfers_cv.notify_all()

    def _wait_downloads(self) -> None:
        self._downloads.join()
        if self._download_error is not None:
            exc, self._download_error = self._download_error, None
            raise exc

    def _save(
        self,
        step: Expose,
        applied: Exposure,
        objects: list[CapturedObject],
        *,
        on_transferred: Callable[[], None] = lambda: None,
    ) -> None:
        files: list[dict[str, Any]] = []
        saved: list[SavedFile] = []
        for obj in objects:
            ext = Path(obj.filename).suffix.lower() or ".bin"
            dest = self.dir.frame_path(step.position, step.index, ext)
            if any(f["file"] == str(dest.relative_to(self.dir.root)) for f in files):
                dest = dest.with_name(f"{dest.stem}_{len(files)}{ext}")
            dest.parent.mkdir(parents=True, exist_ok=True)
            label = f"{step.position}/{step.index}{ext}"

            def progress(done: int, total: int, label: str = label) -> None:
                self.emit({"event": "download", "frame": label, "done": done, "total": total})

            s = self.camera.download(obj, dest, progress)
            saved.append(s)
            files.append(
                {
                    "file": str(s.path.relative_to(self.dir.root)),
                    "sha256": s.sha256,
                    "size": s.size,
                    "camera_name": s.camera_name,
                }
            )
        if not self.delete_from_card:  # deleting still needs the camera: release after it
            on_transferred()  # every byte is on disk: the next shot may start
        self._log(
            "saved",
            position=step.position,
            index=step.index,
            exposure=applied.as_json(),
            requested=step.exposure.as_json(),
            files=files,
        )
        self._done[(step.position, step.index)] = _Done(files, applied)
        self.emit(
            {
                "event": "saved",
                "position": step.position,
                "index": step.index,
                "files": [f["file"] for f in files],
                "exposure": applied.describe(),
            }
        )
        if self.delete_from_card:
            for obj in objects:
                with contextlib.suppress(RigError):
                    self.camera.delete(obj)

    # ------------------------------------------------------------------ metering

    def _meter(self, step: Meter) -> list[Exposure]:
        """The bracket of a position: given, around a base, or metered; journaled.

        Given times and EV brackets are snapped to the camera's settings within 1/3
        stop (with a note) or refused with the camera's range, never clamped; two
        times that would be shot alike are refused. An EV bracket without a base is
        centred on the metered exposure of this position.
        """
        if step.position in self._metered:
            return self._metered[step.position]
        rng = self._exposure_range()
        static = resolve_static(step, rng)
        reason = "given by the plan"
        found: dict[str, Any] = {}
        if static is None:
            if not isinstance(step.policy, Auto | EVs):
                raise ConfigError(f"cannot resolve the bracket policy {step.policy!r}")
            if isinstance(step.policy, EVs):
                check_ev_span(step.policy.steps, rng)  # before anything moves or meters
            self._ensure_at(step.position)
            with _metering(self.camera):
                metering, shots = meter_scene(self._test_shot(step), list(rng.allowed))
            found = {
                "metering": {
                    "highlight": metering.highlight,
                    "shadow": metering.shadow,
                    "stops": metering.stops,
                    "average": metering.average,
                    "clipped_highlights": metering.clipped_highlights,
                    "test_shots": [str(s.exposure_time) for s in shots],
                }
            }
            if isinstance(step.policy, Auto):
                choice = plan_bracket(
                    metering,
                    rng.allowed,
                    noise=self.noise,
                    target_snr=step.policy.target_snr,
                    max_shots=step.policy.max_shots,
                )
                static = ([Exposure(t, step.f_number, step.iso) for t in choice.times], [])
                reason = f"{choice.reason}; metered with {len(shots)} test shot(s)"
                found["metering"]["covered_shadow"] = choice.covered_shadow
                found["metering"]["fixed_2ev_count"] = choice.fixed_2ev_count
            else:
                base, base_notes = metered_base(metering, rng)
                static = resolve_static(step, rng, base=base)
                assert static is not None
                static = (static[0], [*base_notes, *static[1]])
                reason = (
                    f"EV steps around the metered exposure {format_time(base)} (scene "
                    f"average at middle grey); metered with {len(shots)} test shot(s)"
                )
                found["base"] = str(base)
        exposures, notes = static
        self._log_behind_downloads(
            "metered",
            position=step.position,
            exposures=[e.as_json() for e in exposures],
            reason=reason,
            notes=notes,
            **found,
        )
        self.emit(
            {
                "event": "metered",
                "position": step.position,
                "times": [format_time(e.exposure_time) for e in exposures],
                "reason": reason,
                "notes": notes,
            }
        )
        self._metered[step.position] = exposures
        return exposures

    def _snap_exposure(self, exposure: Exposure) -> Exposure:
        """A plan's exposure on a time the camera makes (1/3 stop at most, noted)."""
        snapped = snap_time(exposure.exposure_time, self._exposure_range())
        if not snapped.exact and snapped.requested not in self._noted:
            self._noted.add(snapped.requested)
            self.emit({"event": "note", "text": snapped.note()})
        if snapped.time == exposure.exposure_time:
            return exposure
        return Exposure(snapped.time, exposure.f_number, exposure.iso)

    def _test_shot(self, step: Meter) -> Callable[[Fraction], Any]:
        def shoot(t: Fraction):
            return metering_shot(self.camera, Exposure(t, step.f_number, step.iso))

        return shoot

    # ------------------------------------------------------------------ the loop

    def run(self, plan: Plan, *, estimate_bytes: int | None = None) -> RunResult:
        """Execute ``plan``; return what happened. Raises on faults (resumable)."""
        t0 = time.monotonic()
        result = RunResult()
        resumed = bool(self.journal.records)
        self._trust_position = False
        self._moves = 0
        result.orphaned = self._replay()
        if estimate_bytes is not None:
            # the estimate is for the whole plan: frames already saved and verified are
            # on this disk, so a resume needs only the rest
            saved = sum(int(f["size"]) for d in self._done.values() for f in d.files)
            needed = max(0, int(estimate_bytes) - saved)
            free = free_bytes(self.dir.root)
            if needed * 1.1 > free:
                rest = " still" if saved else ""
                raise StorageError(
                    28,
                    f"the plan{rest} needs about {needed / 1e6:.0f} MB but {self.dir.root} "
                    f"has {free / 1e6:.0f} MB free; free space or choose another disk",
                )
        self._log("started", resumed=resumed, done=len(self._done))
        self._worker = threading.Thread(target=self._download_worker, daemon=True)
        self._worker.start()
        reply: Any = None
        try:
            while True:
                try:
                    step = plan.send(reply)
                except StopIteration:
                    break
                reply = None
                if isinstance(step, Move):
                    self._pending = step
                elif isinstance(step, Settle):
                    pass  # Move returns settled: the driver's settled rule
                elif isinstance(step, Meter):
                    was = step.position in self._metered
                    reply = self._meter(step)
                    result.metered += 0 if was else 1
                elif isinstance(step, Expose):
                    if (step.position, step.index) in self._done:
                        result.skipped += 1
                        continue
                    if self._stop.is_set():
                        raise Interrupted("stopped by the operator")
                    self._ensure_at(step.position)
                    self._wait_transfers()
                    wanted = self._snap_exposure(self._session_settings(step.exposure))
                    applied = self.camera.apply(wanted)
                    if self._locked is None:
                        self._locked = (applied.f_number, applied.iso)
                    self.emit(
                        {
                            "event": "expose",
                            "position": step.position,
                            "index": step.index,
                            "exposure": applied.describe(),
                        }
                    )
                    objects = self.camera.trigger()
                    with self._transfers_cv:
                        self._transfers += 1
                    self._downloads.put((step, applied, objects))
                    result.shot += 1
                else:
                    raise ConfigError(f"a plan yielded {step!r}, which is not a step")
            self._wait_downloads()
            result.complete = True
            self._log("complete", frames=len(self._done))
        except Interrupted:
            self._drain_quietly()
            self._log("interrupted", frames=len(self._done))
            raise
        except KeyboardInterrupt:
            # second Ctrl-C: stop the axes now (feed hold keeps the position known)
            if self.rig is not None:
                with contextlib.suppress(Exception):
                    self.rig.hold()
            with contextlib.suppress(RigError):
                self._log("aborted", frames=len(self._done))
            raise
        except RigError as exc:
            self._drain_quietly()
            with contextlib.suppress(RigError):
                self._log(
                    "fault", error=type(exc).__name__, message=str(exc), frames=len(self._done)
                )
            raise
        finally:
            self._downloads.put(None)
            result.moved = self._moves
            result.wall_s = time.monotonic() - t0
        return result

    def _drain_quietly(self) -> None:
        with contextlib.suppress(Exception):
            self._wait_downloads()


def _metering(camera: Camera) -> contextlib.AbstractContextManager[Any]:
    """The camera's set-up for test shots (JPEG on a RAW-only body), if it has one."""
    hook = getattr(camera, "metering", None)
    return hook() if callable(hook) else contextlib.nullcontext()


def camera_exposure_range(camera: Camera) -> ExposureRange:
    """The camera's exposure times, with its bulb range where its driver times bulb."""
    bulb = getattr(camera, "bulb_max", None)
    return ExposureRange(
        tuple(camera.allowed_exposure_times()),
        bulb_max=Fraction(bulb) if bulb is not None else None,
    )


def metered_base(metering: Metering, rng: ExposureRange) -> tuple[Fraction, list[str]]:
    """The camera time nearest the metered exposure, with a note when it is far off."""
    wanted = metering.metered_time()
    base = nearest(Fraction(wanted), rng.allowed)
    notes = []
    if abs(math.log2(float(base) / wanted)) > 1 / 3:
        where = "shorter" if wanted < float(base) else "longer"
        notes.append(
            f"the metered exposure ({format_time(Fraction(wanted))}) is {where} than the "
            f"camera can make; the bracket is centred on {format_time(base)}"
        )
    return base, notes


def frames_of(directory: CaptureDir) -> dict[tuple[str, int], dict[str, Any]]:
    """The saved frames a journal vouches for (last record per position and index)."""
    journal = Journal.open(directory.journal_file)
    out: dict[tuple[str, int], dict[str, Any]] = {}
    for rec in journal.of_kind("saved"):
        out[(rec["position"], int(rec["index"]))] = rec
    return out


def poses_of(directory: CaptureDir) -> Mapping[str, dict[str, float]]:
    """The target of each position's last move."""
    journal = Journal.open(directory.journal_file)
    return {rec["position"]: rec["target"] for rec in journal.of_kind("moved")}

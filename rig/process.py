"""Processing as a task graph: many sessions and big grids on Dask, same bits, no half files.

:func:`process` turns capture sessions (or folders of bracketed photos) into one graph
of tasks with explicit dependencies and runs it inline, on a local cluster of worker
processes (the default: parallel processing with no setup) or on an external Dask
scheduler (``tcp://HOST:8786``: a laptop's, a cluster's from dask-jobqueue, a
Kubernetes one). Tasks are the split points of the serial stages in :mod:`rig.stages`,
and they call the same functions, so every executor writes the same bytes as
:func:`rig.stages.run_stages`:

================  =============================  =======================================
task              depends on                     writes (under ``derived/``)
================  =============================  =======================================
merge/<pos>       the position's frames          merged/<pos>.exr, merged/<pos>.json
probe-view/<pos>  merge/<pos>                    (the ball's outline, kept in the record)
probe-fill        every probe-view               probe/latlong, cube, angular, irradiance
lightfield-depths every merge                    (the stack's alphas and method)
lightfield/<k>    lightfield-depths              lightfield/stack/<k>.exr, DEPTH_CHUNK each
lightfield-finish every lightfield/<k>           lightfield/refocus_*, all_in_focus, depth
preview/<image>   the task that made the image   previews/*.png
report            everything                     stages.json, report.html
================  =============================  =======================================

Crash safety. A task writes into its own staging directory
(``derived/.staging/<task>.<pid>.<random>/``) and renames each finished file into place,
so no output is ever seen half-written under its final name; a worker killed mid-task
leaves only its staging directory, which the run (or the next one) sweeps, and Dask
runs the task again elsewhere. When a task finishes, the client appends a record to
``derived/process.jsonl`` (append-only, fsynced, like the capture journal): the hash of
its inputs (frame hashes from the capture journal, the hashes of upstream outputs, the
task's parameters and the hdrig version) and the sha256, size and modification time of
each output. A rerun skips every task whose input hash matches its record and whose
outputs are still there unchanged (same size and modification time), so an interrupted
``rig process`` continues where it stopped.

Memory. Each task carries an estimate of its peak memory (from the frame size); the
scheduler is told it as the ``MEMORY`` resource, so a worker never runs more tasks at
once than its budget holds, and a task that cannot fit any worker is refused before
anything runs. A worker process that still outgrows its limit is restarted by Dask's
nanny and the task runs again elsewhere; when it has killed more workers than
``distributed.scheduler.allowed-failures`` allows (3 by default), it is reported with its
stage and position.

Data placement. Tasks exchange file names and small records, never images: every
worker reads a session from the same path, so a session processed by workers on other
machines must sit on storage they all mount at that path (NFS, a cluster file system).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import socket
import time
import uuid
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from rig.errors import ConfigError, DataError, RigError, StorageError

#: the stages, in order
STAGES = ("merge", "probe", "lightfield", "previews", "viewer", "report")
#: what each stage needs first
_NEEDS = {
    "merge": (),
    "probe": ("merge",),
    "lightfield": ("merge",),
    "previews": ("merge",),
    "viewer": ("probe",),
    "report": ("merge", "probe", "lightfield", "previews", "viewer"),
}
#: file of the task records, in ``derived/``
RECORDS = "process.jsonl"
#: per-task staging directories, in ``derived/``
STAGING = ".staging"
LOCK = "process.lock"
#: how long to wait for a scheduler to answer
CONNECT_TIMEOUT_S = 5.0
#: how long a failed run waits for its tasks still running on workers
DRAIN_TIMEOUT_S = 60.0
#: Dask event topic of a worker's first compile of a numerical kernel
COMPILE_TOPIC = "hdrig-compile"
#: memory a worker process holds before any task (interpreter, numpy, numba, OpenCV)
WORKER_BASE_BYTES = 400 << 20
#: the probe's lat-long size (as :func:`rig.stages.stage_probe`)
PROBE_SIZE = (1024, 512)
#: depths of a light-field focal stack (as :func:`rig.stages.stage_lightfield`)
LIGHTFIELD_DEPTHS = 16


class SchedulerUnreachable(RigError, ConnectionError):
    """The Dask scheduler did not answer."""


class TaskFailed(RigError, RuntimeError):
    """A processing task failed; the message names its stage, position and session.

    ``stage`` and ``derived`` say which stage of which session (when known), so the
    caller can still write that session's stage table and report.
    """

    stage: str | None = None
    derived: str | None = None


class WorkerOutOfMemory(TaskFailed, MemoryError):
    """A task made its worker outgrow its memory limit, on every try."""


class SessionBusy(RigError, BlockingIOError):
    """Another ``rig process`` is working on the same session."""


# --------------------------------------------------------------------------- the graph


@dataclass(frozen=True)
class Task:
    """One node of the graph: what to run, on what, after what.

    ``name`` is unique within its ``derived`` directory (``merge/r00c01``) and is what
    the records remember; ``key`` adds a token of the directory, unique across the
    sessions of one run, and is the Dask key.
    """

    name: str
    stage: str
    label: str
    kind: str
    root: str
    derived: str
    params: dict[str, Any] = field(default_factory=dict)
    deps: tuple[str, ...] = ()
    inputs: dict[str, str] = field(default_factory=dict)
    memory: int = 0

    @property
    def key(self) -> str:
        """The Dask key: ``name@token``."""
        token = hashlib.sha1(self.derived.encode()).hexdigest()[:8]
        return f"{self.name}@{token}"

    def describe(self) -> str:
        """``merge of position r00c01 in /data/grid``."""
        what = {
            "merge": "merge of position",
            "probe": "probe",
            "lightfield": "light field",
            "previews": "preview of",
            "viewer": "viewer",
            "report": "report",
        }[self.stage]
        label = "" if self.label == self.stage else f" {self.label}"
        return f"{what}{label} in {self.root}"


@dataclass
class TaskResult:
    """What a task did (JSON-ready; the record of ``derived/process.jsonl``)."""

    name: str
    stage: str
    label: str
    input_hash: str
    seconds: float = 0.0
    outputs: dict[str, dict[str, Any]] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)
    value: Any = None
    skipped: bool = False
    worker: str = ""

    def as_record(self) -> dict[str, Any]:
        """The journal record."""
        d = asdict(self)
        d.pop("skipped")
        return {"kind": "task", **d}

    @classmethod
    def from_record(cls, rec: Mapping[str, Any]) -> TaskResult:
        """Inverse of :meth:`as_record`."""
        fields = {k: rec[k] for k in cls.__dataclass_fields__ if k in rec}
        return cls(**fields)


def _stages_wanted(
    requested: Sequence[str] | None, plan: str, *, lenient: bool = False
) -> list[str]:
    applies = {"merge", "previews", "report"}
    if plan in ("probe", "lightfield"):
        applies.add(plan)
    if plan == "probe":
        applies.add("viewer")
    if requested is None:
        return [s for s in STAGES if s in applies]
    unknown = [s for s in requested if s not in STAGES]
    if unknown:
        raise ConfigError(f"unknown stage {unknown[0]!r}; the stages are {', '.join(STAGES)}")
    for s in requested:
        if s not in applies and not lenient:
            raise ConfigError(f"stage {s!r} does not apply to a {plan!r} session")
    want: set[str] = set()
    todo = list(requested)
    while todo:
        s = todo.pop()
        if s in applies and s not in want:
            want.add(s)
            todo.extend(_NEEDS[s])
    return [s for s in STAGES if s in want]


def _frame_pixels(paths: Iterable[Path]) -> int:
    """Pixels of one frame, from a file header (a raw decoded only when nothing else)."""
    from pipeline.io.raw import is_raw

    paths = list(paths)
    for p in sorted(paths, key=is_raw):
        try:
            if is_raw(p):
                import rawpy

                with rawpy.imread(str(p)) as raw:
                    return int(raw.sizes.raw_height * raw.sizes.raw_width)
            import OpenImageIO

            inp = OpenImageIO.ImageInput.open(str(p))
            if inp is None:
                continue
            spec = inp.spec()
            inp.close()
            return int(spec.width * spec.height)
        except Exception:  # an unreadable frame fails in its task, with its name
            continue
    return max((p.stat().st_size for p in paths if p.exists()), default=0) // 2


#: peak bytes per pixel of a merge: about twice the traced peak in bench/process.py's
#: memory table (the kernels', OpenImageIO's and LibRaw's buffers are not traced)
MERGE_BYTES_PER_PIXEL_FRAME = 40
MERGE_BYTES_PER_PIXEL = 120
#: what any task allocates whatever its size (tables, decoders, temporaries)
TASK_BASE_BYTES = 64 << 20


def merge_memory(pixels: int, frames: int) -> int:
    """Peak bytes of one bracket's merge (raw or LDR) of ``frames`` frames."""
    return pixels * (MERGE_BYTES_PER_PIXEL_FRAME * frames + MERGE_BYTES_PER_PIXEL)


def session_graph(
    root: str | os.PathLike[str],
    *,
    stages: Sequence[str] | None = None,
    context: Mapping[str, Any] | None = None,
    lenient: bool = False,
) -> list[Task]:
    """The tasks that process one session, in an order that respects their dependencies.

    Parameters
    ----------
    root : path
        The session directory.
    stages : sequence of str, optional
        Stages to run (and what they need first); default every stage that applies to
        the session's plan.
    context : mapping, optional
        ``{"lens": {...}}`` to override the lens facts recorded in ``session.json``.
    lenient : bool
        Leave out requested stages that do not apply to this session's plan (several
        sessions of different plans in one run) instead of refusing them.
    """
    from rig.session import Session
    from rig.stages import RAW_EXTS, depth_chunks

    path = Path(root)
    if not path.exists():
        raise ConfigError(f"{path}: no such session directory")
    session = Session(path)
    plan = str(session.plan.get("name", ""))
    wanted = _stages_wanted(stages, plan, lenient=lenient)
    brackets = session.brackets()
    if not brackets:
        raise ConfigError(f"{path} holds no saved frames yet; run `rig resume {path}` first")
    root_s = str(session.root.resolve())
    derived = str(session.dir.derived.resolve())
    from rig.stages import probe_lens
    from rig.truth import find_truth

    context = context or {}
    lens = probe_lens(session, context.get("lens"))
    response = context.get("response") or "auto"
    response_inputs = {}
    if response not in ("auto", "linear", "srgb"):  # a curve file: its bytes are an input
        from rig.journal import sha256_file

        response_inputs = {f"response:{response}": sha256_file(Path(response))}
    truth = find_truth(session)
    truth_dir = str(truth.folder.resolve()) if truth is not None and truth.has_environment else None
    first = next(iter(brackets.values()))
    pixels = _frame_pixels(p for f in first for p in f.files)
    raw = all(f.file(*RAW_EXTS) is not None for f in first)
    rgb = pixels * 12  # one float32 RGB image
    tasks: list[Task] = []

    def add(name: str, stage: str, label: str, kind: str, *, memory: int, **kw: Any) -> Task:
        t = Task(name, stage, label, kind, root_s, derived, memory=TASK_BASE_BYTES + memory, **kw)
        tasks.append(t)
        return t

    merges = []
    for pos, frames in brackets.items():
        inputs = {
            str(p.relative_to(session.root)): h
            for f in frames
            for p, h in zip(f.files, f.sha256, strict=True)
        }
        # raw frames are read whole (mosaic plus demosaiced copies)
        mem = merge_memory(pixels, len(frames)) * (2 if raw else 1)
        merges.append(
            add(
                f"merge/{pos}",
                "merge",
                pos,
                "merge",
                params={"position": pos, "response": response},
                inputs={**inputs, **response_inputs},
                memory=mem,
            )
        )
    made: dict[str, str] = {f"merged/{pos}.exr": f"merge/{pos}" for pos in brackets}
    if "probe" in wanted:
        views = [
            add(
                f"probe-view/{pos}",
                "probe",
                pos,
                "probe_view",
                params={"position": pos, "lens": lens},
                deps=(f"merge/{pos}",),
                memory=8 * rgb,
            )
            for pos in brackets
        ]
        w, h = PROBE_SIZE
        add(
            "probe-fill",
            "probe",
            "fill",
            "probe_fill",
            params={"positions": list(brackets), "lens": lens, "size": [w, h], "truth": truth_dir},
            deps=tuple(v.name for v in views),
            memory=len(views) * 4 * rgb + 64 * w * h,
        )
        # the angular map's preview is made from the displayed lat-long (write_preview)
        for name in ("latlong", "irradiance"):
            made[f"probe/{name}.exr"] = "probe-fill"
    if "lightfield" in wanted:
        grid = len(brackets) * rgb
        depths = add(
            "lightfield-depths",
            "lightfield",
            "depth range",
            "lightfield_depths",
            params={"depths": LIGHTFIELD_DEPTHS},
            deps=tuple(m.name for m in merges),
            memory=3 * grid,
        )
        chunks = [
            add(
                f"lightfield/{c.start:02d}-{c.stop - 1:02d}",
                "lightfield",
                f"depths {c.start}-{c.stop - 1}",
                "lightfield_chunk",
                params={"start": c.start, "stop": c.stop},
                deps=(depths.name,),
                memory=4 * grid + 3 * len(c) * rgb,
            )
            for c in depth_chunks(LIGHTFIELD_DEPTHS)
        ]
        add(
            "lightfield-finish",
            "lightfield",
            "depth from focus",
            "lightfield_finish",
            deps=(depths.name, *(c.name for c in chunks)),
            memory=2 * grid + 6 * LIGHTFIELD_DEPTHS * rgb,
        )
        for name in ("refocus_near", "refocus_far", "all_in_focus"):
            made[f"lightfield/{name}.exr"] = "lightfield-finish"
    if "previews" in wanted:
        for src, producer in made.items():
            add(
                f"preview/{src[:-4]}",
                "previews",
                src[:-4],
                "preview",
                params={"source": src},
                deps=(producer,),
                memory=8 * rgb + (64 * PROBE_SIZE[0] * PROBE_SIZE[1] if "probe" in src else 0),
            )
    if "viewer" in wanted:
        add(
            "viewer",
            "viewer",
            "viewer",
            "viewer",
            deps=("probe-fill",),
            memory=16 * PROBE_SIZE[0] * PROBE_SIZE[1] * 4,
        )
    if "report" in wanted:
        add(
            "report",
            "report",
            "report",
            "report",
            deps=tuple(t.name for t in tasks),
            memory=256 << 20,
        )
    return tasks


def bracket_graph(
    folders: Sequence[str | os.PathLike[str]], *, output: str | os.PathLike[str] | None = None
) -> list[Task]:
    """One merge task per folder of bracketed photos.

    Each folder is one bracket: its raw files, else its JPEG, PNG or TIFF files, with
    exposure times from the one list file (``*.txt``: ``NAME TIME`` lines) in the
    folder, else from each file's EXIF. ``FOLDER/derived/merged.exr`` is written, or
    ``OUTPUT/<folder name>.exr`` with ``output``.
    """
    from rig.stages import LDR_EXTS, RAW_EXTS

    tasks = []
    seen: dict[str, Path] = {}
    if not folders:
        raise ConfigError("no bracket folders given")
    for folder in folders:
        d = Path(folder)
        if not d.is_dir():
            raise ConfigError(f"{d}: no such folder of bracketed photos")
        files = sorted(p for p in d.iterdir() if p.suffix.lower() in RAW_EXTS + LDR_EXTS)
        raws = [p for p in files if p.suffix.lower() in RAW_EXTS]
        files = raws or files  # RAW+JPEG pairs: the raws (merged in the mosaic domain)
        if len(files) < 1:
            raise ConfigError(f"{d} holds no photos ({', '.join(RAW_EXTS + LDR_EXTS)})")
        lists = sorted(p for p in d.iterdir() if p.suffix.lower() == ".txt")
        if len(lists) > 1:
            raise ConfigError(
                f"{d} holds {len(lists)} list files ({', '.join(p.name for p in lists)}): "
                "keep the one with the exposure times"
            )
        name = d.resolve().name
        if output is None:
            derived, out_name = d.resolve() / "derived", "merged"
        else:
            derived, out_name = Path(output).resolve(), name
        if (derived / out_name).as_posix() in seen:
            raise ConfigError(
                f"{d} and {seen[(derived / out_name).as_posix()]} would both write "
                f"{derived / out_name}.exr: give folders with different names"
            )
        seen[(derived / out_name).as_posix()] = d
        pixels = _frame_pixels(files[:1])
        tasks.append(
            Task(
                f"merge/{out_name}",
                "merge",
                str(d),
                "bracket",
                str(d.resolve()),
                str(derived),
                params={
                    "files": [p.name for p in files],
                    "list": lists[0].name if lists else None,
                    "output": out_name,
                },
                memory=TASK_BASE_BYTES + merge_memory(pixels, len(files)),
            )
        )
    return tasks


# --------------------------------------------------------------------------- running a task


def _hash_inputs(task: Task, upstream: Sequence[TaskResult], files: Mapping[str, str]) -> str:
    from rig import __version__

    doc = {
        "kind": task.kind,
        "params": task.params,
        "hdrig": __version__,
        "inputs": dict(sorted(files.items())),
        "upstream": {
            # JSON sidecars describe a run (they hold its timings): the images are the data
            u.name: {k: o["sha256"] for k, o in sorted(u.outputs.items()) if k[-5:] != ".json"}
            for u in sorted(upstream, key=lambda u: u.name)
        },
        "values": {u.name: u.value for u in sorted(upstream, key=lambda u: u.name)},
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def _unchanged(derived: Path, outputs: Mapping[str, Mapping[str, Any]]) -> bool:
    for rel, o in outputs.items():
        try:
            st = (derived / rel).stat()
        except OSError:
            return False
        if st.st_size != o["size"] or st.st_mtime_ns != o["mtime_ns"]:
            return False
    return True


def _move_into_place(staging: Path, derived: Path) -> dict[str, dict[str, Any]]:
    """Rename every file of ``staging`` to the same place under ``derived``."""
    from rig.journal import fsync_dir, sha256_file

    outputs: dict[str, dict[str, Any]] = {}
    files = sorted(p for p in staging.rglob("*") if p.is_file())
    for src in files:
        with open(src, "rb+") as fh:  # durable before it gets its name
            os.fsync(fh.fileno())
        rel = src.relative_to(staging).as_posix()
        outputs[rel] = {"sha256": sha256_file(src)}
    dirs = set()
    for src in files:
        rel = src.relative_to(staging).as_posix()
        dst = derived / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        os.replace(src, dst)
        dirs.add(dst.parent)
        st = dst.stat()
        outputs[rel].update(size=st.st_size, mtime_ns=st.st_mtime_ns)
    for d in dirs:
        fsync_dir(d)
    return outputs


def execute(task: Task, previous: Mapping[str, Any] | None, *upstream: TaskResult) -> TaskResult:
    """Run one task (on a worker or inline): skip it if its record still holds.

    ``previous`` is the task's last record, ``upstream`` the results of its
    dependencies, in ``task.deps`` order.
    """
    derived = Path(task.derived)
    if not Path(task.root).is_dir():
        raise DataError(
            f"{task.root} is not visible on {socket.gethostname()}: every worker must see "
            "the sessions at the same path (shared storage)"
        )
    t0 = time.monotonic()
    files = dict(task.inputs)
    if task.kind == "bracket":
        files = _bracket_files(task)
    digest = _hash_inputs(task, upstream, files)
    if (
        previous is not None
        and previous.get("input_hash") == digest
        and _unchanged(derived, previous.get("outputs", {}))
    ):
        done = TaskResult.from_record(previous)
        done.skipped = True
        return done
    staging = (
        derived / STAGING / f"{task.name.replace('/', '~')}.{os.getpid()}.{uuid.uuid4().hex[:8]}"
    )
    try:
        staging.mkdir(parents=True)
        with _compile_notices(task):
            info, value = _KINDS[task.kind](task, staging, list(upstream))
        outputs = _move_into_place(staging, derived)
    except OSError as exc:
        if isinstance(exc, RigError):
            raise
        raise _write_error(exc, Path(exc.filename or staging)) from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return TaskResult(
        task.name,
        task.stage,
        task.label,
        digest,
        time.monotonic() - t0,
        outputs,
        info,
        value,
        worker=f"{socket.gethostname()}:{os.getpid()}",
    )


@contextlib.contextmanager
def _compile_notices(task: Task) -> Iterable[None]:
    """On a Dask worker: tell the client when a ``pipeline`` kernel starts compiling.

    The first run on a machine compiles the numerical kernels (about a minute); the
    client shows it on the stage's line (:data:`COMPILE_TOPIC` events). Inline, the
    client's own compile watch sees it directly.
    """
    try:
        from distributed import get_worker

        worker = get_worker()
        from numba.core import event
    except (ImportError, ValueError):  # not on a worker
        yield
        return

    class Listener(event.Listener):
        def on_start(self, ev: Any) -> None:
            disp = (ev.data or {}).get("dispatcher")
            module = getattr(getattr(disp, "py_func", None), "__module__", "") or ""
            if module.startswith("pipeline."):
                with contextlib.suppress(Exception):
                    worker.log_event(COMPILE_TOPIC, {"stage": task.stage, "label": task.label})

        def on_end(self, ev: Any) -> None:
            pass

    listener = Listener()
    event.register("numba:compile", listener)
    try:
        yield
    finally:
        event.unregister("numba:compile", listener)


def _write_error(exc: OSError, path: Path) -> StorageError:
    import errno

    if exc.errno == errno.ENOSPC:
        return StorageError(
            errno.ENOSPC,
            f"disk full while writing {path}; nothing half-written is left and finished "
            "tasks are recorded: free some space, then run the same `rig process` again",
        )
    return StorageError(exc.errno or 0, f"cannot write {path}: {exc.strerror or exc}")


def _session(task: Task) -> Any:
    from rig.session import Session

    return Session(task.root)


def _run_merge(task: Task, staging: Path, upstream: list[TaskResult]) -> tuple[dict, Any]:
    from rig.stages import merge_position, verify_frames

    session = _session(task)
    pos = task.params["position"]
    frames = session.brackets()[pos]
    verify_frames(session, frames)
    from rig.response import session_response

    response = session_response(task.params.get("response"))
    return merge_position(pos, frames, staging / "merged", response=response), None


def _bracket_files(task: Task) -> dict[str, str]:
    from rig.journal import sha256_file

    root = Path(task.root)
    names = list(task.params["files"]) + ([task.params["list"]] if task.params["list"] else [])
    try:
        return {n: sha256_file(root / n) for n in names}
    except OSError as exc:
        raise DataError(f"{root}: cannot read {exc.filename} ({exc.strerror})") from None


def _run_bracket(task: Task, staging: Path, upstream: list[TaskResult]) -> tuple[dict, Any]:
    from fractions import Fraction

    from pipeline.io import ImageMeta, read_image, read_raw, resolve_times, write_image
    from pipeline.io.raw import is_raw
    from rig.plans import Exposure
    from rig.session import Frame
    from rig.stages import _json_default, merge_bracket

    root = Path(task.root)
    paths = [root / n for n in task.params["files"]]
    listed = task.params["list"]
    if listed:
        times = resolve_times(paths, root / listed, [None] * len(paths))
    else:
        exif = [
            read_raw(p).exposure_time if is_raw(p) else read_image(p)[1].exposure_time
            for p in paths
        ]
        times = resolve_times(paths, None, exif)
    frames = [
        Frame(task.label, i, Exposure(Fraction(t)), (p,), ("",), {})
        for i, (p, t) in enumerate(zip(paths, times, strict=True))
    ]
    frames.sort(key=lambda f: f.exposure.exposure_time)
    result = merge_bracket(frames)
    out = task.params["output"]
    chroma = result.info.get("chromaticities")
    write_image(
        staging / f"{out}.exr",
        result.radiance,
        confidence=result.confidence,
        meta=ImageMeta(chromaticities=chroma) if chroma else None,
    )
    info = {
        "folder": str(root),
        "frames": [p.name for p in paths],
        "times": [float(t) for t in times],
        "method": result.info.get("method", ""),
    }
    (staging / f"{out}.json").write_text(
        json.dumps({**info, "merge": result.info}, indent=2, default=_json_default) + "\n"
    )
    return info, None


def _run_probe_view(task: Task, staging: Path, upstream: list[TaskResult]) -> tuple[dict, Any]:
    from pipeline.probe import NoSphereFound, find_sphere
    from rig.stages import ball_advice, probe_view, session_ball_advice

    session = _session(task)
    view = probe_view(session, task.params["position"], task.params["lens"])
    try:
        fit = find_sphere(view.image)
    except NoSphereFound as exc:
        message = ball_advice(str(exc), session_ball_advice(session))
        raise NoSphereFound(
            f"view {task.label} (azimuth {view.azimuth_deg:g}): {message}"
        ) from None
    return {"radius_px": fit.radius}, fit.as_dict()


def _run_probe_fill(task: Task, staging: Path, upstream: list[TaskResult]) -> tuple[dict, Any]:
    from pipeline.probe import SphereFit
    from rig.stages import probe_view, unwrap_session_probe, write_probe

    session = _session(task)
    lens = task.params["lens"]
    size = tuple(task.params["size"])
    fits = {u.label: SphereFit(**u.value) for u in upstream}
    views = [probe_view(session, p, lens, fit=fits[p]) for p in task.params["positions"]]
    result = unwrap_session_probe(session, views, lens, size=size)
    truth_env = None
    if task.params.get("truth"):
        from rig.truth import SimTruth

        truth_env = SimTruth(task.params["truth"])
    _, error, sh9 = write_probe(staging / "probe", result, size=size, truth_env=truth_env)
    return {"views": len(views), "sh9": sh9, "error": error}, None


def _run_viewer(task: Task, staging: Path, upstream: list[TaskResult]) -> tuple[dict, Any]:
    from rig.viewer.page import build_viewer, default_state

    _, env = build_viewer(task.root, staging / "viewer.html")
    return {"face_size": env.face_size, "ev": default_state(env).ev, "notes": env.notes}, None


def _run_lightfield_depths(
    task: Task, staging: Path, upstream: list[TaskResult]
) -> tuple[dict, Any]:
    from rig.stages import lightfield_depths, session_lightfield

    lf = session_lightfield(_session(task))
    alphas, choice = lightfield_depths(lf, task.params["depths"])
    return {}, {"alphas": alphas, "method": choice["method"], "choice": choice}


def _run_lightfield_chunk(
    task: Task, staging: Path, upstream: list[TaskResult]
) -> tuple[dict, Any]:
    from rig.stages import session_lightfield, write_focal_chunk

    plan = upstream[0].value
    lf = session_lightfield(_session(task))
    chunk = range(task.params["start"], task.params["stop"])
    write_focal_chunk(staging / "lightfield", lf, plan["alphas"], plan["method"], chunk)
    return {}, None


def _run_lightfield_finish(
    task: Task, staging: Path, upstream: list[TaskResult]
) -> tuple[dict, Any]:
    from rig.stages import read_focal_stack, session_lightfield, write_lightfield

    plan = upstream[0].value
    lf = session_lightfield(_session(task))
    stack = read_focal_stack(Path(task.derived) / "lightfield", lf, plan["alphas"], plan["choice"])
    _, info = write_lightfield(staging / "lightfield", lf, stack)
    return info, None


def _run_preview(task: Task, staging: Path, upstream: list[TaskResult]) -> tuple[dict, Any]:
    from rig.stages import write_preview

    src = Path(task.derived) / task.params["source"]
    write_preview(src, staging / "previews", lfdir=staging / "lightfield")
    return {}, None


def _run_report(task: Task, staging: Path, upstream: list[TaskResult]) -> tuple[dict, Any]:
    from rig.report import build_report

    session = _session(task)
    write_stage_summary(session.dir.derived, upstream)
    build_report(session.root, staging / "report.html")
    return {}, None


_KINDS: dict[str, Callable[[Task, Path, list[TaskResult]], tuple[dict, Any]]] = {
    "merge": _run_merge,
    "bracket": _run_bracket,
    "probe_view": _run_probe_view,
    "probe_fill": _run_probe_fill,
    "lightfield_depths": _run_lightfield_depths,
    "lightfield_chunk": _run_lightfield_chunk,
    "lightfield_finish": _run_lightfield_finish,
    "preview": _run_preview,
    "viewer": _run_viewer,
    "report": _run_report,
}


def stage_results(results: Iterable[TaskResult], derived: Path) -> list[Any]:
    """Per-stage :class:`rig.stages.StageResult` of a session's task results."""
    from rig.stages import StageResult

    by_stage: dict[str, list[TaskResult]] = {}
    for r in results:
        by_stage.setdefault(r.stage, []).append(r)
    out = []
    for stage in STAGES:
        rs = by_stage.get(stage)
        if not rs:
            continue
        info: dict[str, Any] = {}
        if stage == "merge":
            info = {r.label: r.info for r in rs}
        else:
            for r in rs:
                info.update(r.info)
        reused = sum(r.skipped for r in rs)
        note = f"{len(rs)} task{'s' if len(rs) != 1 else ''}"
        if reused:
            note += f", {reused} reused from an earlier run"
        if stage == "lightfield" and "method" in info:
            note = f"{info['method']}, {len(info['alphas'])} depths; {note}"
        error = str(info.pop("error", "") or "") if stage == "probe" else ""
        outputs = [derived / rel for r in rs for rel in r.outputs]
        out.append(
            StageResult(
                stage, sum(r.seconds for r in rs), outputs, error=error, note=note, info=info
            )
        )
    return out


def write_stage_summary(
    derived: Path, results: Iterable[TaskResult], *, failed: tuple[str, str] | None = None
) -> None:
    """``derived/stages.json`` from task results (what the report's stage table reads).

    ``failed`` is ``(stage, message)`` of a stage that failed: it is listed, marked failed,
    after what finished (the report shows it).
    """
    from rig.journal import write_json_atomic
    from rig.stages import StageResult

    stages = stage_results(results, derived)
    if failed is not None:
        stage, message = failed
        stages = [s for s in stages if s.name != stage]
        stages.append(StageResult(stage, 0.0, error=f"failed: {message}",
                                  info={"failed": True}))  # fmt: skip
        order = {name: i for i, name in enumerate(STAGES)}
        stages.sort(key=lambda s: order.get(s.name, len(order)))
    rows = [s.as_json(derived.parent) for s in stages]
    write_json_atomic(derived / "stages.json", rows)


# --------------------------------------------------------------------------- running the graph


@dataclass
class ProcessResult:
    """One run of :func:`process`."""

    results: dict[str, TaskResult]
    seconds: float
    workers: int
    dashboard: str | None = None

    @property
    def ran(self) -> int:
        """Tasks that ran (not reused)."""
        return sum(not r.skipped for r in self.results.values())

    @property
    def skipped(self) -> int:
        """Tasks whose records still held."""
        return sum(r.skipped for r in self.results.values())


EventSink = Callable[[dict[str, Any]], None]


class _Records:
    """The ``derived/process.jsonl`` of each derived directory, and its lock."""

    def __init__(self, dirs: Iterable[str]) -> None:
        from rig.journal import Journal

        self.journals: dict[str, Any] = {}
        self.previous: dict[tuple[str, str], dict[str, Any]] = {}
        self._locks: list[Any] = []
        try:
            for d in dict.fromkeys(dirs):
                path = Path(d)
                path.mkdir(parents=True, exist_ok=True)
                self._lock(path)
                shutil.rmtree(path / STAGING, ignore_errors=True)
                j = Journal.open(path / RECORDS)
                self.journals[d] = j
                for rec in j.of_kind("task"):
                    self.previous[(d, rec["name"])] = rec
        except BaseException:
            self.close()
            raise

    def _lock(self, path: Path) -> None:
        import fcntl

        fh = open(path / LOCK, "a+")  # noqa: SIM115 - held until close()
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.close()
            raise SessionBusy(
                f"another `rig process` is working on {path.parent}; wait for it to finish"
            ) from None
        self._locks.append(fh)

    def record(self, task: Task, result: TaskResult) -> None:
        if not result.skipped:
            rec = result.as_record()
            self.journals[task.derived].append(rec.pop("kind"), **rec)

    def close(self) -> None:
        for d in self.journals:
            shutil.rmtree(Path(d) / STAGING, ignore_errors=True)
        for fh in self._locks:
            fh.close()
        self._locks.clear()


def _check_graph(tasks: Sequence[Task]) -> None:
    seen: set[str] = set()
    for t in tasks:
        for d in t.deps:
            if (t.derived, d) not in seen:
                raise ConfigError(f"task {t.name} needs {d}, which comes later or not at all")
        seen.add((t.derived, t.name))


def _run_inline(
    tasks: Sequence[Task],
    records: _Records,
    done: Callable[[Task, TaskResult], None],
    failures: list[RigError] | None = None,
) -> None:
    """Run ``tasks`` in order in this process.

    With ``failures`` (keep going), a failed task's error is appended there and the
    tasks that need its output are left out; the others still run.
    """
    results: dict[tuple[str, str], TaskResult] = {}
    failed: set[tuple[str, str]] = set()
    for t in tasks:
        if any((t.derived, d) in failed for d in t.deps):
            failed.add((t.derived, t.name))
            continue
        upstream = [results[(t.derived, d)] for d in t.deps]
        try:
            r = execute(t, records.previous.get((t.derived, t.name)), *upstream)
        except Exception as exc:
            err = _task_error(exc, t)
            if failures is None:
                raise err from exc
            failures.append(err)
            failed.add((t.derived, t.name))
            continue
        results[(t.derived, t.name)] = r
        done(t, r)


def _task_error(exc: BaseException, t: Task) -> RigError:
    """A task's failure as a :class:`RigError` naming its stage, position and session."""
    if isinstance(exc, RigError):
        return _in_context(exc, t)
    # as a worker's failure is reported (_run_dask)
    return _of_task(TaskFailed(f"{t.describe()}: {type(exc).__name__}: {exc}"), t)


async def _identity(address: str, timeout: float) -> dict[str, Any]:
    """The server's ``identity`` reply, every step bounded by ``timeout``.

    ``distributed.Client`` can wait forever on a peer that accepts the connection and
    never speaks; asking for the identity first turns that into a timeout.
    """
    import asyncio

    from distributed.comm import connect

    comm = await asyncio.wait_for(connect(address, timeout=timeout), timeout)
    try:
        await asyncio.wait_for(comm.write({"op": "identity", "reply": True}), timeout)
        return await asyncio.wait_for(comm.read(), timeout)
    finally:
        comm.abort()


def _in_context(exc: RigError, task: Task) -> RigError:
    """``exc`` with the task's stage, position and session before its message."""
    try:
        out = type(exc)(f"{task.describe()}: {exc}")
    except TypeError:  # a leaf with its own constructor
        out = TaskFailed(f"{task.describe()}: {exc}")
    return _of_task(out, task)


def _of_task(exc: RigError, task: Task) -> RigError:
    """Mark ``exc`` with the stage and session of ``task`` (see :class:`TaskFailed`)."""
    exc.stage = task.stage  # type: ignore[attr-defined]
    exc.derived = task.derived  # type: ignore[attr-defined]
    return exc


def _connect(address: str) -> Any:
    import asyncio

    from distributed import Client

    if not address.startswith(("tcp://", "tls://", "ws://", "wss://", "ucx://")):
        raise ConfigError(f"--scheduler {address!r}: give an address like tcp://HOST:8786")
    t0 = time.monotonic()
    try:
        ident = asyncio.run(_identity(address, CONNECT_TIMEOUT_S))
    except (OSError, TimeoutError, ValueError) as exc:
        why = str(exc).splitlines()[0] if str(exc) else "no reply"
        raise SchedulerUnreachable(
            f"the Dask scheduler at {address} did not answer within "
            f"{time.monotonic() - t0:.0f} s ({why}); check that `dask scheduler` runs "
            "there and that the port is reachable from here"
        ) from None
    kind = ident.get("type") if isinstance(ident, dict) else None
    if kind != "Scheduler":
        raise SchedulerUnreachable(
            f"{address} is a Dask {kind or 'server'}, not a scheduler: give the "
            "scheduler's address (the one `dask scheduler` prints)"
        )
    try:
        return Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise SchedulerUnreachable(f"the Dask scheduler at {address}: {exc}") from None


def _worker_budget(client: Any) -> tuple[int, int | None]:
    """Worker count and the largest ``MEMORY`` resource (None when no worker has one)."""
    info = client.scheduler_info()
    workers = info.get("workers", {})
    mem = [w.get("resources", {}).get("MEMORY") for w in workers.values()]
    mem = [int(m) for m in mem if m]
    return len(workers), (max(mem) if mem else None)


def _out_of_memory(client: Any) -> bool:
    """Whether a nanny restarted its worker for outgrowing its memory limit."""
    with contextlib.suppress(Exception):
        if client.get_events("worker-restart-memory"):
            return True
    try:
        logs = client.get_worker_logs(nanny=True)
    except Exception:
        return False
    return any("memory budget" in msg for lines in logs.values() for _, msg in lines)


def _run_dask(
    client: Any,
    tasks: Sequence[Task],
    records: _Records,
    done: Callable[[Task, TaskResult], None],
    *,
    budget: int | None,
    memory_limit: int | None,
    external: bool,
    failures: list[RigError] | None = None,
    emit: EventSink | None = None,
) -> None:
    from distributed import as_completed

    if emit is not None:
        compiling: set[str] = set()

        def on_compile(event: Any) -> None:
            _, msg = event
            if isinstance(msg, dict) and msg.get("stage") not in compiling:
                compiling.add(msg["stage"])
                emit({"event": "compile", **msg})

        with contextlib.suppress(Exception):
            client.subscribe_topic(COMPILE_TOPIC, on_compile)

    futures: dict[tuple[str, str], Any] = {}
    by_key: dict[str, Task] = {}
    for t in tasks:
        kwargs: dict[str, Any] = {"key": t.key, "pure": False}
        if budget is not None:
            kwargs["resources"] = {"MEMORY": min(t.memory, budget)}
        fut = client.submit(
            execute,
            t,
            records.previous.get((t.derived, t.name)),
            *[futures[(t.derived, d)] for d in t.deps],
            **kwargs,
        )
        futures[(t.derived, t.name)] = fut
        by_key[t.key] = t
    pending = as_completed(list(futures.values()), loop=client.loop, with_results=False)
    erred: dict[tuple[str, str], RigError] = {}
    try:
        for fut in pending:
            t = by_key[fut.key]
            try:
                r = fut.result()
            except Exception as exc:  # each kind is named by _dask_error
                err = _dask_error(client, exc, t, memory_limit)
                if failures is None:
                    raise err from exc
                erred[(t.derived, t.name)] = err
                continue
            done(t, r)
    except BaseException:
        client.cancel(list(futures.values()), force=True)
        if external:  # a local cluster's workers stop with it
            _drain({t.derived for t in tasks})
        raise
    if failures is not None:
        # a task that needs a failed one fails with its error: name only the first cause
        deps = {(t.derived, t.name): t.deps for t in tasks}
        failures.extend(
            err for (d, n), err in erred.items() if not any((d, x) in erred for x in deps[(d, n)])
        )


def _dask_error(client: Any, exc: Exception, t: Task, memory_limit: int | None) -> RigError:
    """What a future's exception means for the user, naming the task."""
    from distributed.client import FutureCancelledError

    try:
        from distributed import KilledWorker
    except ImportError:  # older distributed
        from distributed.scheduler import KilledWorker  # type: ignore[no-redef]

    if isinstance(exc, KilledWorker):
        limit = f" (limit {_format_bytes(memory_limit)} per worker)" if memory_limit else ""
        if _out_of_memory(client):
            return _of_task(WorkerOutOfMemory(
                f"{t.describe()}: the worker ran out of memory{limit} on every try; "
                "give each worker more with --memory-per-worker, or use fewer "
                "workers; nothing was written for it"
            ), t)  # fmt: skip
        return _of_task(TaskFailed(
            f"{t.describe()}: the workers running it died on every try (killed or "
            "crashed); nothing was written for it"
        ), t)  # fmt: skip
    if isinstance(exc, FutureCancelledError):
        return _of_task(TaskFailed(f"{t.describe()}: cancelled by the scheduler"), t)
    return _task_error(exc, t)


def _drain(dirs: Iterable[str], timeout: float = DRAIN_TIMEOUT_S) -> None:
    """Wait for tasks already running on workers to end (Dask cannot stop a running task).

    A cancelled task still running finishes its outputs (whole files, renamed into
    place, unrecorded: the next run redoes or reuses them) and removes its staging
    directory; waiting for that keeps the run from returning while files still move.
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not any(any((Path(d) / STAGING).glob("*")) for d in dirs):
            return
        time.sleep(0.1)


def _format_bytes(n: int) -> str:
    from dask.utils import format_bytes

    return format_bytes(n)


def parse_memory(text: str | None) -> int | None:
    """``'2GiB'``, ``'500MB'`` or bytes, as bytes (None for None)."""
    if text is None:
        return None
    from dask.utils import parse_bytes

    try:
        n = int(parse_bytes(text))
    except (ValueError, TypeError):
        raise ConfigError(f"--memory-per-worker {text!r}: write it like 2GiB or 500MB") from None
    if n <= WORKER_BASE_BYTES:
        raise ConfigError(
            f"--memory-per-worker {text}: a worker needs more than "
            f"{_format_bytes(WORKER_BASE_BYTES)} before it runs any task"
        )
    return n


@contextlib.contextmanager
def _local_cluster(workers: int, memory: int | None) -> Iterable[Any]:
    import logging

    from distributed import Client, LocalCluster

    cores = os.cpu_count() or 1
    kwargs: dict[str, Any] = {
        "n_workers": workers,
        "threads_per_worker": 1,
        "processes": True,
        "dashboard_address": ":0",  # a free port (8787 may be another cluster's)
        "scheduler_port": 0,
        "host": "127.0.0.1",
        # compiled kernels split their rows over threads: one core's share each
        "env": {"NUMBA_NUM_THREADS": str(max(1, cores // workers))},
        # failures reach the user as one message from the client, not as worker logs
        "silence_logs": logging.CRITICAL,
    }
    if memory is not None:
        kwargs["memory_limit"] = memory
        kwargs["resources"] = {"MEMORY": memory - WORKER_BASE_BYTES}
    cluster = LocalCluster(**kwargs)
    try:
        client = Client(cluster, set_as_default=False)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def _have_bokeh() -> bool:
    import importlib.util

    return importlib.util.find_spec("bokeh") is not None


def process(
    paths: Sequence[str | os.PathLike[str]],
    *,
    brackets: bool = False,
    output: str | os.PathLike[str] | None = None,
    stages: Sequence[str] | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    memory_per_worker: str | None = None,
    context: Mapping[str, Any] | None = None,
    on_event: EventSink | None = None,
    keep_going: bool = False,
) -> ProcessResult:
    """Process sessions (or bracket folders) as one task graph.

    Parameters
    ----------
    paths : sequence of path
        Session directories, or with ``brackets`` folders of bracketed photos.
    brackets : bool
        Treat ``paths`` as bracket folders (see :func:`bracket_graph`).
    output : path, optional
        Bracket folders only: write ``OUTPUT/<folder>.exr`` instead of
        ``FOLDER/derived/merged.exr``.
    stages : sequence of str, optional
        Session stages to run (with what they need); default all that apply.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://HOST:8786``).
    workers : int, optional
        Worker processes of the local cluster (default: one per core); 0 runs every
        task inline in this process.
    memory_per_worker : str, optional
        Memory limit of each local worker (``2GiB``); tasks are scheduled within it.
    context : mapping, optional
        ``{"lens": {...}}`` overriding the sessions' recorded lens facts.
    on_event : callable, optional
        Receives progress events (``start``, ``task``, ``compile``, ``done``) as dicts.
    keep_going : bool
        When a task fails, still run every task that does not need its output, then
        write the report of each session (showing the failure) and raise the first
        failure. Without it the run stops at the first failure.

    Raises
    ------
    ConfigError
        A missing session or folder, an unknown stage, contradictory options.
    SchedulerUnreachable
        The scheduler did not answer within :data:`CONNECT_TIMEOUT_S`.
    TaskFailed, WorkerOutOfMemory
        A task failed; the message names its stage, position and session.
    SessionBusy
        Another ``rig process`` holds a session.
    """
    t0 = time.monotonic()
    emit = on_event or (lambda e: None)
    if scheduler is not None and workers is not None:
        raise ConfigError("give --scheduler or --workers, not both")
    if scheduler is not None and memory_per_worker is not None:
        raise ConfigError(
            "--memory-per-worker sets the local cluster's workers; start external ones "
            "with `dask worker --memory-limit 4GiB --resources MEMORY=3.5e9`"
        )
    if workers is not None and workers < 0:
        raise ConfigError(f"--workers {workers}: give 0 (inline) or more")
    if brackets and stages is not None:
        raise ConfigError("--stages applies to sessions; a bracket folder is merged only")
    memory = parse_memory(memory_per_worker)
    paths = [_local_path(p) for p in dict.fromkeys(str(p) for p in paths)]
    if not paths:
        raise ConfigError("no sessions given")
    if brackets:
        tasks = bracket_graph(paths, output=output)
    else:
        if output is not None:
            raise ConfigError("--output applies to --brackets; a session writes its derived/")
        lenient = len(paths) > 1
        tasks = [
            t
            for p in paths
            for t in session_graph(p, stages=stages, context=context, lenient=lenient)
        ]
        missing = set(stages or ()) - {t.stage for t in tasks}
        if missing:
            raise ConfigError(f"stage {sorted(missing)[0]!r} applies to none of the sessions given")
    _check_graph(tasks)
    records = _Records(t.derived for t in tasks)
    results: dict[str, TaskResult] = {}
    failures: list[RigError] | None = [] if keep_going else None

    def done(t: Task, r: TaskResult) -> None:
        records.record(t, r)
        results[t.key] = r
        frames = r.info.get("frames") if t.kind == "merge" else None
        emit(
            {
                "event": "task",
                "name": t.name,
                "stage": t.stage,
                "label": t.label,
                "session": t.root,
                "status": "skipped" if r.skipped else "done",
                "seconds": round(r.seconds, 4),
                "worker": r.worker,
                **({"frames": frames} if frames else {}),
            }
        )

    def start(n_workers: int, address: str | None, dashboard: str | None) -> None:
        by_stage: dict[str, int] = {}
        for t in tasks:
            by_stage[t.stage] = by_stage.get(t.stage, 0) + 1
        emit(
            {
                "event": "start",
                "sessions": paths,
                "tasks": len(tasks),
                "stages": by_stage,
                "workers": n_workers,
                "scheduler": address,
                "dashboard": dashboard,
            }
        )

    n_workers, dashboard = 0, None
    try:
        if workers == 0:
            start(0, None, None)
            _run_inline(tasks, records, done, failures)
        else:
            with contextlib.ExitStack() as stack:
                if scheduler is not None:
                    client = stack.enter_context(_connect(scheduler))
                    n_workers, budget = _worker_budget(client)
                    if n_workers == 0:
                        raise SchedulerUnreachable(
                            f"the Dask scheduler at {scheduler} has no workers; start some "
                            f"with `dask worker {scheduler}`"
                        )
                else:
                    n_workers = workers or os.cpu_count() or 1
                    budget = None if memory is None else memory - WORKER_BASE_BYTES
                    _check_memory(tasks, budget)  # before any worker starts
                    client = stack.enter_context(_local_cluster(n_workers, memory))
                _check_memory(tasks, budget)
                dashboard = _dashboard(client)
                start(n_workers, scheduler or client.scheduler.address, dashboard)
                _run_dask(client, tasks, records, done, budget=budget, memory_limit=memory,
                          external=scheduler is not None, failures=failures, emit=emit)  # fmt: skip
        if failures:
            emit(
                {
                    "event": "failed",
                    "stages": {
                        getattr(e, "stage", None) or "process": str(e) for e in reversed(failures)
                    },
                }
            )
            for seconds in _report_failures(tasks, results, failures, brackets=brackets):
                emit({"event": "task", "name": "report", "stage": "report", "label": "report",
                      "status": "done", "seconds": round(seconds, 4)})  # fmt: skip
            raise failures[0]
        by_dir: dict[str, list[TaskResult]] = {}
        for t in tasks:
            by_dir.setdefault(t.derived, []).append(results[t.key])
        if not brackets:
            for d, rs in by_dir.items():
                write_stage_summary(Path(d), rs)
    except RigError as exc:
        # each session's stage table says what finished and what failed (the report
        # shows it); then the failure goes up, named with its stage and position
        if not brackets and not failures:
            for d in dict.fromkeys(t.derived for t in tasks):
                finished = [results[t.key] for t in tasks if t.derived == d and t.key in results]
                stage = getattr(exc, "stage", None)
                failed = (stage, str(exc)) if stage and getattr(exc, "derived", None) == d else None
                write_stage_summary(Path(d), finished, failed=failed)
        raise
    finally:
        records.close()
    out = ProcessResult(results, time.monotonic() - t0, n_workers, dashboard)
    emit(
        {
            "event": "done",
            "tasks": len(tasks),
            "ran": out.ran,
            "skipped": out.skipped,
            "seconds": round(out.seconds, 3),
        }
    )
    return out


def _report_failures(
    tasks: Sequence[Task],
    results: Mapping[str, TaskResult],
    failures: Sequence[RigError],
    *,
    brackets: bool,
) -> list[float]:
    """After a keep-going run with failures: each session's stage table and report.

    The report task needs every other task, so it did not run; it is run here on what
    finished, with the failed stages listed (marked failed) in ``stages.json``.
    """
    if brackets:
        return []
    from rig.journal import write_json_atomic
    from rig.report import build_report
    from rig.stages import StageResult

    took = []
    for d in dict.fromkeys(t.derived for t in tasks):
        finished = [results[t.key] for t in tasks if t.derived == d and t.key in results]
        failed = [
            (getattr(e, "stage", None) or "process", str(e))
            for e in failures
            if getattr(e, "derived", d) == d
        ]
        write_stage_summary(Path(d), finished, failed=failed[0] if failed else None)
        report = next((t for t in tasks if t.derived == d and t.kind == "report"), None)
        if report is None or report.key in results:
            continue
        t0 = time.monotonic()
        path = build_report(report.root)
        rows = json.loads((Path(d) / "stages.json").read_text())
        took.append(time.monotonic() - t0)
        rows.append(StageResult("report", took[-1], [path]).as_json(Path(d).parent))
        write_json_atomic(Path(d) / "stages.json", rows)
    return took


def _local_path(p: str) -> str:
    if "://" not in p:
        return p
    scheme, _, rest = p.partition("://")
    if scheme == "file":
        return rest
    raise ConfigError(
        f"{p}: only local paths (or file:// URLs) are supported; mount the storage "
        "where every worker sees it at the same path"
    )


def _check_memory(tasks: Sequence[Task], budget: int | None) -> None:
    if budget is None:
        return
    for t in tasks:
        if t.memory > budget:
            raise WorkerOutOfMemory(
                f"{t.describe()} needs about {_format_bytes(t.memory)}, more than a worker "
                f"can give it ({_format_bytes(budget)} after the worker's own "
                f"{_format_bytes(WORKER_BASE_BYTES)}); raise --memory-per-worker; "
                "nothing was run"
            )


def _dashboard(client: Any) -> str | None:
    if not _have_bokeh():
        return None
    with contextlib.suppress(Exception):
        return str(client.dashboard_link)
    return None


__all__ = [
    "STAGES",
    "ProcessResult",
    "SchedulerUnreachable",
    "SessionBusy",
    "Task",
    "TaskFailed",
    "TaskResult",
    "WorkerOutOfMemory",
    "bracket_graph",
    "execute",
    "process",
    "session_graph",
]

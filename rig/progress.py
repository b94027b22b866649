"""Progress of the processing stages: one line per stage, so processing never looks hung.

:class:`StageProgress` takes the hooks of :func:`rig.stages.run_stages` (``on_start``
before a stage, ``on_step`` inside one, ``on_stage`` after it) and shows, on stderr:

* on a terminal, one live line per stage: a spinner, the stage, what it is doing now
  (``merge  az090 (2 of 2): 3 frames``) and the time it has taken so far; a finished
  stage keeps its line with its time and its note or error;
* elsewhere (a log, CI), one plain line when a stage starts and one when it ends;
* with ``as_json``, JSON lines on stdout instead (``{"event": "stage", ...}``).

The first compile of the numerical kernels (a minute on two cores, once per install;
:mod:`pipeline._jit` prints its own notice) also shows on the running stage's line, so
a long first merge says why it is long.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from typing import Any

from rich.console import Console
from rich.markup import escape

#: what the running stage's line says while a numerical kernel compiles
COMPILING = "compiling numerical kernels (first run on this machine: about a minute)"


class _CompileWatch:
    """Calls ``on_compile`` when a ``pipeline`` kernel starts compiling (numba event API)."""

    def __init__(self, on_compile: Any) -> None:
        self.on_compile = on_compile
        self.registered = False
        self._listener: Any = None

    def __enter__(self) -> _CompileWatch:
        try:
            from numba.core import event
        except ImportError:  # numba is a dependency; never fatal to progress
            return self
        watch = self

        class Listener(event.Listener):
            def on_start(self, ev: Any) -> None:
                disp = (ev.data or {}).get("dispatcher")
                module = getattr(getattr(disp, "py_func", None), "__module__", "") or ""
                if module.startswith("pipeline."):
                    watch.on_compile()

            def on_end(self, ev: Any) -> None:
                pass

        self._listener = Listener()
        event.register("numba:compile", self._listener)
        self.registered = True
        return self

    def __exit__(self, *exc: object) -> None:
        if self.registered:
            from numba.core import event

            event.unregister("numba:compile", self._listener)
            self.registered = False


class StageProgress:
    """Show each processing stage as it runs (see the module docstring).

    Parameters
    ----------
    console : rich Console, optional
        Where the lines go (default: stderr).
    as_json : bool
        JSON lines on stdout instead of text.
    """

    def __init__(self, console: Console | None = None, *, as_json: bool = False) -> None:
        self.console = console or Console(stderr=True, emoji=False, highlight=False)
        self.as_json = as_json
        self.live = self.console.is_terminal and not as_json
        self._progress: Any = None
        self._tasks: dict[str, Any] = {}
        self._t0: dict[str, float] = {}
        self._what: dict[str, str] = {}
        self._current: str | None = None
        self._compiling = False
        self._lock = threading.Lock()
        self._watch = _CompileWatch(self._on_compile)

    # ------------------------------------------------------------------ context
    def __enter__(self) -> StageProgress:
        if self.live:
            from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn
            from rich.table import Column

            self._progress = Progress(
                SpinnerColumn(finished_text=" "),
                TextColumn("{task.fields[stage]:<10}", table_column=Column(no_wrap=True)),
                TimeElapsedColumn(),
                TextColumn(
                    "{task.description}",
                    table_column=Column(no_wrap=True, overflow="ellipsis", ratio=1),
                ),
                console=self.console,
                transient=False,
            )
            self._progress.__enter__()
        self._watch.__enter__()
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self._watch.__exit__()
        if self._progress is not None:
            if self._current is not None:  # a stage was running when it stopped
                self._finish(self._current, "[red]stopped[/]")
            self._progress.__exit__(None, None, None)
            self._progress = None

    # ------------------------------------------------------------------ hooks
    def on_start(self, stage: str, what: str) -> None:
        """A stage begins; ``what`` says what it does."""
        with self._lock:
            self._current = stage
            self._t0[stage] = time.monotonic()
            self._what[stage] = what
        if self.as_json:
            self._json({"event": "stage", "stage": stage, "status": "start", "what": what})
        elif self._progress is not None:
            self._tasks[stage] = self._progress.add_task(
                escape(what), total=None, stage=escape(stage)
            )
        else:
            self.console.print(f"{stage}: {escape(what)} ...", soft_wrap=True)

    def on_step(self, stage: str, what: str) -> None:
        """The running stage moves on to ``what`` (a position, a view)."""
        with self._lock:
            self._what[stage] = what
        if self.as_json:
            self._json({"event": "stage", "stage": stage, "status": "step", "what": what})
        elif self._progress is not None and stage in self._tasks:
            self._progress.update(self._tasks[stage], description=self._text(stage))
        else:
            self.console.print(f"{stage}: {escape(what)}", soft_wrap=True)

    def on_stage(self, result: Any) -> None:
        """A stage finished (a :class:`rig.stages.StageResult`, failed or not)."""
        failed = bool(result.info.get("failed")) if isinstance(result.info, dict) else False
        text = (result.error or result.note or "").removeprefix("failed: ")
        with self._lock:
            if self._current == result.name:
                self._current = None
        if self.as_json:
            self._json(
                {
                    "event": "stage",
                    "stage": result.name,
                    "status": "failed" if failed else "done",
                    "seconds": round(float(result.seconds), 3),
                    "error": result.error,
                    "note": result.note,
                }
            )
            return
        mark = "[red]failed[/]" if failed else "[green]done[/]"
        summary = f"{result.seconds:.1f} s" + (f"  {escape(text)}" if text else "")
        if self._progress is not None and result.name in self._tasks:
            self._finish(result.name, f"{mark} {summary}")
        else:
            word = "failed" if failed else "done"
            self.console.print(f"{result.name}: {word} in {summary}", soft_wrap=True)

    # ------------------------------------------------------------------ internals
    def _text(self, stage: str) -> str:
        what = escape(self._what.get(stage, ""))
        if self._compiling and stage == self._current:
            return f"{what} - {COMPILING}"
        return what

    def _finish(self, stage: str, text: str) -> None:
        task = self._tasks.get(stage)
        if task is None or self._progress is None:
            return
        self._progress.update(task, description=text, total=1, completed=1)
        self._progress.stop_task(task)

    def on_compile(self, stage: str | None = None) -> None:
        """A numerical kernel started compiling (in ``stage``, default the running one)."""
        if stage is not None:
            with self._lock:
                self._current = stage
        self._on_compile()

    def _on_compile(self) -> None:
        with self._lock:
            if self._compiling:
                return
            self._compiling = True
            stage = self._current
        if stage is None:
            return
        if self.as_json:
            self._json({"event": "stage", "stage": stage, "status": "step", "what": COMPILING})
        elif self._progress is not None and stage in self._tasks:
            self._progress.update(self._tasks[stage], description=self._text(stage))
            self._progress.refresh()  # at once: the compile is what holds the line
        else:
            self.console.print(f"{stage}: {COMPILING}", soft_wrap=True)

    def _json(self, event: dict[str, Any]) -> None:
        sys.stdout.write(json.dumps(event) + "\n")
        sys.stdout.flush()


#: what each stage of the task graph does, for its first line
_WHAT = {
    "merge": "merging {n} bracket{s}",
    "probe": "unwrapping the mirror-ball views into lat-long, cube, angular and irradiance maps",
    "lightfield": "refocusing the light field ({n} tasks)",
    "previews": "tone-mapping previews",
    "viewer": "writing the WebGL viewer of the probe",
    "report": "writing the report",
}


class GraphProgress:
    """The events of :func:`rig.process.process` shown as :class:`StageProgress` lines.

    A stage starts when the one before it has finished (or when its first task ends,
    whichever is first: on a cluster stages overlap), moves on with each finished
    task (``merge: az090 (2 of 2): 3 frames``) and ends with its last task.
    """

    def __init__(self, progress: StageProgress) -> None:
        self.progress = progress
        self.order: list[str] = []
        self.total: dict[str, int] = {}
        self.count: dict[str, int] = {}
        self.seconds: dict[str, float] = {}
        self.reused: dict[str, int] = {}
        self.started: set[str] = set()

    def __call__(self, event: dict[str, Any]) -> None:
        """Take one event of :func:`rig.process.process`."""
        kind = event.get("event")
        if kind == "start":
            self.order = list(event["stages"])
            self.total = dict(event["stages"])
            self._start_next()
        elif kind == "task":
            self._task(event)
        elif kind == "compile":
            self._begin(event["stage"])
            self.progress.on_compile(event["stage"])
        elif kind == "failed":
            self._failed(event["stages"])

    def _failed(self, failed: dict[str, str]) -> None:
        """Close every stage left open: failed ones with their error, others cut short."""
        from rig.stages import StageResult

        for stage in self.order:
            k, n = self.count.get(stage, 0), self.total[stage]
            if k >= n or stage == "report":
                continue
            secs = self.seconds.get(stage, 0.0)
            if stage in failed:
                self._begin(stage)
                self.progress.on_stage(StageResult(stage, secs, error=f"failed: {failed[stage]}",
                                                   info={"failed": True}))  # fmt: skip
            elif stage in self.started:
                note = f"{k} of {n} done; the rest need a stage that failed"
                self.progress.on_stage(StageResult(stage, secs, note=note))
            self.count[stage] = n

    def _begin(self, stage: str) -> None:
        if stage in self.started:
            return
        self.started.add(stage)
        n = self.total.get(stage, 0)
        self.progress.on_start(stage, _WHAT.get(stage, stage).format(n=n, s="s" if n != 1 else ""))

    def _start_next(self) -> None:
        for stage in self.order:
            if stage not in self.started and self.count.get(stage, 0) < self.total[stage]:
                self._begin(stage)
                return
            if self.count.get(stage, 0) < self.total[stage]:
                return  # one still running

    def _task(self, event: dict[str, Any]) -> None:
        from rig.stages import StageResult

        stage = event["stage"]
        self._begin(stage)
        k = self.count[stage] = self.count.get(stage, 0) + 1
        self.seconds[stage] = self.seconds.get(stage, 0.0) + float(event.get("seconds", 0.0))
        self.reused[stage] = self.reused.get(stage, 0) + (event.get("status") == "skipped")
        n = self.total.get(stage, k)
        detail = f": {event['frames']} frames" if event.get("frames") else ""
        reused = " (reused)" if event.get("status") == "skipped" else ""
        if n > 1 or detail:
            self.progress.on_step(stage, f"{event['label']} ({k} of {n}){detail}{reused}")
        if k >= n:
            r = self.reused[stage]
            note = f"{r} of {n} reused from an earlier run" if r else ""
            self.progress.on_stage(StageResult(stage, self.seconds[stage], note=note))
            self._start_next()


__all__ = ["COMPILING", "GraphProgress", "StageProgress"]

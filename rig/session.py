"""Sessions for rig scripting: start, resume and read a capture directory.

A session is described by a *plan spec* (plain JSON in ``session.json``) so that
``rig resume`` rebuilds exactly the same plan::

    {"name": "probe", "policy": {"auto": {"target_snr": 10}}, "azimuths": [0, 90]}
    {"name": "lightfield", "policy": {"times": ["1/60"]}, "nx": 5, "ny": 4, "spacing_mm": 10}
    {"name": "python", "ref": "examples/plans/turntable_ring.py:plan", "kwargs": {...}}

Example::

    from rig.devices import open_camera, open_rig
    from rig.session import start, Session

    camera = open_camera("sim:")
    rig = open_rig("sim://grbl", "examples/profiles/turntable.toml")
    start("probe1", {"name": "probe", "policy": {"auto": {}}}, camera, rig)
    for pos, frames in Session("probe1").brackets().items():
        print(pos, [f.exposure.describe() for f in frames])
"""

from __future__ import annotations

import importlib.util
import platform
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

from rig import __version__
from rig.errors import ConfigError
from rig.journal import CaptureDir, Journal
from rig.plans import Auto, EVs, Exposure, Plan, Times, bracket, lightfield, probe
from rig.protocols import Camera, Rig
from rig.runner import EventSink, Runner, RunResult


def policy_from_json(d: Mapping[str, Any]) -> Auto | EVs | Times:
    """Bracket policy from its JSON form."""
    if "auto" in d:
        return Auto(**d["auto"])
    if "evs" in d:
        base = d.get("base")
        return EVs(tuple(float(x) for x in d["evs"]), Fraction(base) if base else None)
    if "times" in d:
        return Times(tuple(Fraction(t) for t in d["times"]))
    raise ConfigError(f"unknown bracket policy {dict(d)!r}")


def policy_to_json(p: Auto | EVs | Times) -> dict[str, Any]:
    """JSON form of a bracket policy."""
    if isinstance(p, Auto):
        return {"auto": {"target_snr": p.target_snr, "max_shots": p.max_shots}}
    if isinstance(p, EVs):
        return {"evs": list(p.steps), "base": str(p.base) if p.base is not None else None}
    return {"times": [str(Fraction(t)) for t in p.times]}


def _load_user_plan(ref: str) -> Callable[..., Plan]:
    path_text, _, func = ref.rpartition(":")
    if not path_text or not func:
        raise ConfigError(f"plan reference {ref!r} must look like path/to/file.py:function")
    path = Path(path_text)
    if not path.exists():
        raise ConfigError(f"plan file {path} does not exist")
    spec = importlib.util.spec_from_file_location(f"rig_user_plan_{path.stem}", path)
    if spec is None or spec.loader is None:
        raise ConfigError(f"cannot load plan file {path}")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    fn = getattr(module, func, None)
    if not callable(fn):
        raise ConfigError(f"{path} has no plan function {func!r}")
    return fn


def build_plan(spec: Mapping[str, Any]) -> Plan:
    """The plan generator a spec describes."""
    name = spec.get("name")
    opts = {"f_number": spec.get("f_number"), "iso": spec.get("iso")}
    if name == "python":
        return _load_user_plan(spec["ref"])(**spec.get("kwargs", {}))
    policy = policy_from_json(spec.get("policy", {"auto": {}}))
    if name == "bracket":
        return bracket(policy, **opts)
    if name == "probe":
        return probe(policy, azimuths=tuple(spec.get("azimuths", (0.0, 90.0))), **opts)
    if name == "lightfield":
        centre = spec.get("centre") or (0.0, 0.0)
        return lightfield(
            int(spec["nx"]),
            int(spec["ny"]),
            float(spec["spacing_mm"]),
            policy,
            centre=(float(centre[0]), float(centre[1])),
            **opts,
        )
    raise ConfigError(f"unknown plan {name!r}: expected bracket, probe, lightfield or python")


def exposure_time_json(t: Fraction | float) -> dict[str, Any]:
    """An exposure time for JSON: seconds (a number), the exact fraction and the display."""
    from rig.exposure import format_time

    f = Fraction(t).limit_denominator(1_000_000)
    return {"seconds": float(f), "exact": str(f), "display": format_time(f)}


def jsonable(value: Any) -> Any:
    """``value`` as JSON data: no repr strings, no NaN.

    Dataclasses become objects of their fields, fractions the :func:`exposure_time_json`
    form (the only fractions hdrig keeps are exposure times), numpy scalars and arrays
    numbers and lists, paths strings, tuples and sets lists; non-finite floats become
    null (JSON has no NaN). Anything else that is not JSON already is a bug of the
    caller and raises TypeError rather than being written as its repr.
    """
    import dataclasses
    import math

    if value is None or isinstance(value, (bool, str, int)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Fraction):
        return exposure_time_json(value)
    if isinstance(value, Path):
        return str(value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, set, frozenset)):
        return [jsonable(v) for v in value]
    module = type(value).__module__
    if module == "numpy" or module.startswith("numpy."):
        return jsonable(value.tolist())
    raise TypeError(f"{type(value).__name__} has no JSON form: {value!r:.80}")


def _software() -> dict[str, str]:
    versions = {
        "hdrig": __version__,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
    }
    for mod in ("numpy", "usb", "serial"):
        m = sys.modules.get(mod)
        if m is not None:
            versions[mod] = str(getattr(m, "__version__", "?"))
    return versions


def start(
    out: str | Path,
    spec: Mapping[str, Any],
    camera: Camera,
    rig: Rig | None = None,
    *,
    devices: Mapping[str, Any] | None = None,
    on_event: EventSink | None = None,
    estimate_bytes: int | None = None,
    runner_options: Mapping[str, Any] | None = None,
) -> RunResult:
    """Create a session directory and run its plan.

    Parameters
    ----------
    out : path
        New session directory (refused if it already holds a session).
    spec : mapping
        Plan spec (see the module docstring).
    camera, rig : Camera, Rig
        The devices.
    devices : mapping, optional
        URLs and profile to record so ``rig resume`` can reconnect.
    on_event : callable, optional
        Progress events.
    estimate_bytes : int, optional
        Disk the plan needs; the run is refused before anything moves if it does not fit.
    runner_options : mapping, optional
        Extra :class:`~rig.runner.Runner` keyword arguments.
    """
    d = CaptureDir(Path(out))
    build_plan(spec)  # a bad spec fails before the directory is made
    session = jsonable({
        "plan": dict(spec),
        "devices": {
            **(dict(devices) if devices else {}),
            "camera": camera.describe(),
            "rig": rig.describe() if rig is not None else None,
        },
        "software": _software(),
    })  # fmt: skip
    d.create(session)
    return resume(
        d.root,
        camera,
        rig,
        on_event=on_event,
        estimate_bytes=estimate_bytes,
        runner_options=runner_options,
    )


def resume(
    out: str | Path,
    camera: Camera,
    rig: Rig | None = None,
    *,
    on_event: EventSink | None = None,
    estimate_bytes: int | None = None,
    runner_options: Mapping[str, Any] | None = None,
) -> RunResult:
    """Run (or finish) the plan of an existing session directory."""
    d = CaptureDir(Path(out))
    data = d.read_session()
    runner = Runner(d, camera, rig, on_event=on_event, **dict(runner_options or {}))
    return runner.run(build_plan(data["plan"]), estimate_bytes=estimate_bytes)


@dataclass(frozen=True)
class Frame:
    """One saved shot of a session."""

    position: str
    index: int
    exposure: Exposure
    files: tuple[Path, ...]
    sha256: tuple[str, ...]
    target: Mapping[str, float]

    def file(self, *exts: str) -> Path | None:
        """The first file with one of the extensions (``.dng``, ``.jpg``), or None."""
        for p in self.files:
            if p.suffix.lower() in exts:
                return p
        return None


class Session:
    """Read a capture directory: plan, frames, exposures and poses (from the journal)."""

    def __init__(self, path: str | Path) -> None:
        self.dir = CaptureDir(Path(path))
        self.info = self.dir.read_session()
        self.journal = Journal.open(self.dir.journal_file)

    @property
    def root(self) -> Path:
        """The session directory."""
        return self.dir.root

    @property
    def plan(self) -> dict[str, Any]:
        """The plan spec."""
        return self.info["plan"]

    @property
    def complete(self) -> bool:
        """Whether the last run finished the plan."""
        kinds = [r["kind"] for r in self.journal.records if r["kind"] != "fault"]
        return bool(kinds) and kinds[-1] == "complete"

    def targets(self) -> dict[str, dict[str, float]]:
        """The move target of every position (empty for ``here``)."""
        return {r["position"]: r["target"] for r in self.journal.of_kind("moved")}

    def frames(self) -> list[Frame]:
        """Every saved frame, in plan order (last record wins)."""
        targets = self.targets()
        latest: dict[tuple[str, int], dict[str, Any]] = {}
        for rec in self.journal.of_kind("saved"):
            latest[(rec["position"], int(rec["index"]))] = rec
        return [
            Frame(
                position=rec["position"],
                index=int(rec["index"]),
                exposure=Exposure.from_json(rec["exposure"]),
                files=tuple(self.root / f["file"] for f in rec["files"]),
                sha256=tuple(f["sha256"] for f in rec["files"]),
                target=targets.get(rec["position"], {}),
            )
            for rec in latest.values()
        ]

    def brackets(self) -> dict[str, list[Frame]]:
        """Frames grouped by position, each bracket sorted by exposure time."""
        out: dict[str, list[Frame]] = {}
        for f in self.frames():
            out.setdefault(f.position, []).append(f)
        for frames in out.values():
            frames.sort(key=lambda f: f.exposure.exposure_time)
        return out

    def events(self, kind: str | None = None) -> list[dict[str, Any]]:
        """Journal records (of one kind)."""
        return [r for r in self.journal.records if kind is None or r["kind"] == kind]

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

import hashlib
import importlib.util
import inspect
import json
import math
import os
import platform
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

from rig import __version__
from rig.errors import ConfigError, RigError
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
        steps = tuple(Fraction(str(x)) for x in d["evs"])  # "-2", "1/3", or -2.0 (older)
        return EVs(steps, Fraction(base) if base else None)
    if "times" in d:
        return Times(tuple(Fraction(t) for t in d["times"]))
    raise ConfigError(f"unknown bracket policy {dict(d)!r}")


def policy_to_json(p: Auto | EVs | Times) -> dict[str, Any]:
    """JSON form of a bracket policy."""
    if isinstance(p, Auto):
        return {"auto": {"target_snr": p.target_snr, "max_shots": p.max_shots}}
    if isinstance(p, EVs):
        return {
            "evs": [str(Fraction(x)) for x in p.steps],
            "base": str(p.base) if p.base is not None else None,
        }
    return {"times": [str(Fraction(t)) for t in p.times]}


def _split_ref(ref: str) -> tuple[Path, str]:
    path_text, _, func = str(ref).rpartition(":")
    if not path_text or not func or not func.isidentifier():
        raise ConfigError(
            f"plan reference {ref!r} must look like path/to/file.py:function (the file, a "
            "colon, and the name of its plan function)"
        )
    return Path(path_text).expanduser(), func


def _load_user_plan(ref: str) -> Callable[..., Plan]:
    path, func = _split_ref(ref)
    if not path.exists():
        raise ConfigError(f"plan file {path} does not exist")
    if not path.is_file():
        raise ConfigError(f"plan file {path} is not a file")
    spec = importlib.util.spec_from_file_location(f"rig_user_plan_{path.stem}", path)
    if spec is None or spec.loader is None:
        raise ConfigError(f"cannot load plan file {path} (is it a .py file?)")
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except RigError:
        raise
    except SyntaxError as exc:
        raise ConfigError(f"plan file {path} line {exc.lineno}: {exc.msg}") from exc
    except Exception as exc:  # the user's module failed on import: say where, briefly
        raise ConfigError(f"plan file {path} failed to load: {type(exc).__name__}: {exc}") from exc
    fn = getattr(module, func, None)
    if not callable(fn):
        names = [
            n
            for n, v in vars(module).items()
            if inspect.isfunction(v) and v.__module__ == module.__name__ and not n.startswith("_")
        ]
        raise ConfigError(
            f"{path} has no plan function {func!r} (its functions: {', '.join(names) or 'none'})"
        )
    return fn


def _call_plan(ref: str, kwargs: Mapping[str, Any]) -> Plan:
    fn = _load_user_plan(ref)
    try:
        inspect.signature(fn).bind(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"plan {ref}: {exc}") from None
    except ValueError:  # no signature to check (a builtin): let the call say
        pass
    plan = fn(**kwargs)
    if not inspect.isgenerator(plan):
        raise ConfigError(
            f"plan {ref} returned {type(plan).__name__}, not a generator of steps; its "
            "function must `yield` Move, Settle, Meter and Expose steps"
        )
    return plan


def _coerce(text: str, kind: str, where: str) -> Any:
    """One ``--param`` value as ``kind`` (bool, int, float, str or json)."""
    if kind == "bool":
        value = text.strip().lower()
        if value in ("1", "true", "yes", "on"):
            return True
        if value in ("0", "false", "no", "off"):
            return False
        raise ConfigError(f"{where}: write true or false")
    if kind == "int":
        try:
            return int(text)
        except ValueError:
            raise ConfigError(f"{where}: a whole number is expected") from None
    if kind == "float":
        try:
            value = float(text)
        except ValueError:
            raise ConfigError(f"{where}: a number is expected") from None
        if not math.isfinite(value):
            raise ConfigError(f"{where}: a finite number is expected")
        return value
    if kind == "str":
        return text
    try:  # unknown type: a JSON literal (number, true, [1, 2]) or the text itself
        return json.loads(text)
    except ValueError:
        return text


def _kind_of(default: Any, annotation: Any) -> tuple[str, str | None]:
    """(kind, element kind for sequences) from a parameter's default and annotation."""
    note = annotation if isinstance(annotation, str) else getattr(annotation, "__name__", "")
    note = str(note or "")
    if isinstance(default, bool) or note == "bool":
        return "bool", None
    if isinstance(default, (list, tuple)) or any(
        w in note for w in ("Sequence", "list", "tuple", "Iterable")
    ):
        elems = {type(v) for v in default} if isinstance(default, (list, tuple)) else set()
        inner = note[note.find("[") + 1 : note.rfind("]")] if "[" in note else ""
        for kind, types in (("float", {float}), ("int", {int}), ("str", {str})):
            if (elems and elems <= types) or inner.split("|")[0].strip() == kind:
                return "list", kind
        if elems and elems <= {int, float}:
            return "list", "float"
        return "list", None
    for kind, typ in (("int", int), ("float", float), ("str", str)):
        if (type(default) is typ) or note.split("|")[0].strip() == kind:
            return kind, None
    return "json", None


def parse_params(fn: Callable[..., Any], params: Sequence[str], *, ref: str = "") -> dict[str, Any]:
    """``--param NAME=VALUE`` strings as keyword arguments of the plan function.

    Each value is read as the parameter's type (its default's, else its annotation's):
    ``views=8`` an int, ``target_snr=12.5`` a float, ``single=true`` a bool,
    ``azimuths=0,120,240`` a list of floats, ``times=1/500,1/60`` a list of strings;
    without either, a JSON literal or the text. Unknown names are refused with the
    plan's parameters.
    """
    sig = inspect.signature(fn)
    takes_any = any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values())
    names = [
        n for n, p in sig.parameters.items() if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
    ]
    out: dict[str, Any] = {}
    for item in params:
        name, eq, text = item.partition("=")
        name = name.strip()
        where = f"--param {item}"
        if not eq or not name:
            raise ConfigError(f"--param {item!r}: write NAME=VALUE, e.g. --param views=8")
        if name in out:
            raise ConfigError(f"--param {name} is given twice")
        param = sig.parameters.get(name)
        if param is None or param.kind not in (param.POSITIONAL_OR_KEYWORD, param.KEYWORD_ONLY):
            if not takes_any:
                raise ConfigError(
                    f"plan {ref or fn.__name__} has no parameter {name!r}; it takes: "
                    f"{', '.join(names) or 'nothing'}"
                )
            out[name] = _coerce(text, "json", where)
            continue
        default = None if param.default is param.empty else param.default
        kind, elem = _kind_of(default, param.annotation)
        if kind == "list":
            parts = [t.strip() for t in text.split(",")] if text.strip() else []
            out[name] = [_coerce(t, elem or "json", where) for t in parts]
        else:
            out[name] = _coerce(text, kind, where)
    return out


def python_plan_spec(
    ref: str, params: Sequence[str] = (), *, cwd: str | Path | None = None
) -> dict[str, Any]:
    """The session spec of a plan file (``FILE.py:function``) with ``--param`` arguments.

    The path is made absolute (relative to ``cwd``, default the working directory),
    the plan is built once so that a bad argument fails now, and the spec names the
    copy of the file the session keeps (``plan/FILE.py``): ``rig resume`` runs that
    copy, so the resumed plan is the plan that started, wherever it is run from.
    """
    path, func = _split_ref(ref)
    if not path.is_absolute():
        path = Path(cwd) / path if cwd is not None else Path.cwd() / path
    path = path.resolve()
    full = f"{path}:{func}"
    kwargs = parse_params(_load_user_plan(full), params, ref=full)
    spec = {
        "name": "python",
        "ref": full,
        "kwargs": kwargs,
        "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
        "copy": f"plan/{path.name}",
    }
    build_plan(spec)
    return spec


def keep_plan_copy(root: str | Path, spec: Mapping[str, Any]) -> Path | None:
    """Copy a Python plan's file into the session (``plan/FILE.py``), fsynced.

    Refused when the file changed since the spec was made (its sha256 differs).
    """
    copy = spec.get("copy")
    if spec.get("name") != "python" or not copy:
        return None
    path, _ = _split_ref(spec["ref"])
    data = path.read_bytes()
    digest = spec.get("sha256")
    if digest and hashlib.sha256(data).hexdigest() != digest:
        raise ConfigError(f"plan file {path} changed while the session was being started")
    dest = Path(root) / copy
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(f".{dest.name}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, dest)
    return dest


def build_plan(spec: Mapping[str, Any], *, root: str | Path | None = None) -> Plan:
    """The plan generator a spec describes.

    ``root`` is the session directory: a Python plan then runs from the copy the
    session keeps (``plan/FILE.py``) when there is one.
    """
    name = spec.get("name")
    opts = {"f_number": spec.get("f_number"), "iso": spec.get("iso")}
    if name == "python":
        ref = spec["ref"]
        copy = spec.get("copy")
        if root is not None and copy and (Path(root) / copy).is_file():
            ref = f"{Path(root) / copy}:{_split_ref(ref)[1]}"
        return _call_plan(ref, spec.get("kwargs", {}))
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
    keep_plan_copy(d.root, spec)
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
    return runner.run(build_plan(data["plan"], root=d.root), estimate_bytes=estimate_bytes)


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

"""Write the viewer page: one HTML file with the environment, the shaders and the script.

The page needs no network: the cube maps travel inside it as base64 half floats, the
GLSL and JavaScript as text (package data under ``rig/viewer/assets``). It is written to
a temporary name and renamed, so a failed run never leaves half a page.
"""

from __future__ import annotations

import base64
import html
import json
import os
import time
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rig import __version__
from rig.errors import StorageError
from rig.viewer.environment import Environment, load
from rig.viewer.state import ViewState, default_state

if TYPE_CHECKING:
    from rig.stages import StageResult

#: fragment shaders, each a file ``assets/shaders/<name>.frag``
SHADERS = ("scene", "down", "blur", "combine", "final", "floor")
#: vertex shaders, ``assets/shaders/<name>.vert``
VERTEX_SHADERS = ("fullscreen", "rect")


def _asset(*parts: str) -> str:
    return resources.files("rig.viewer").joinpath("assets", *parts).read_text(encoding="utf-8")


def _b64(half: np.ndarray) -> str:
    data = np.ascontiguousarray(half, dtype="<f2").tobytes()
    return base64.b64encode(data).decode("ascii")


def _script_json(data: object) -> str:
    # inside <script>, "</script" or "<!--" would change how the page parses: JSON may
    # write every "<" as \u003c, and so it does
    return json.dumps(data, separators=(",", ":")).replace("<", "\\u003c")


def env_max_lod(env: Environment) -> int:
    """Coarsest mip level the shaders read: the one :class:`pipeline.panorama.SourceMap` has."""
    from pipeline.panorama import SourceMap

    return len(SourceMap(env.faces, "cube").levels) - 1


def scene_data(env: Environment, state: ViewState) -> dict:
    """What the page's script reads: defaults, texture sizes and scales, SH9, notes."""
    return {
        "version": __version__,
        "source": env.source,
        "defaults": state.as_json(),
        "env": {"size": env.face_size, "scale": env.scale, "max_lod": env_max_lod(env)},
        "irradiance": {"size": int(env.irradiance.shape[1]), "scale": env.irradiance_scale},
        "sh9": [float(v) for v in np.asarray(env.sh9, np.float64)[:, :3].reshape(-1)],
        "log_average": env.log_average,
        "notes": list(env.notes),
    }


def render_page(env: Environment, state: ViewState | None = None) -> str:
    """The page's HTML text for ``env`` opening on ``state`` (default :func:`default_state`)."""
    state = state or default_state(env)
    name = Path(env.source).name
    files = [("common", "common.glsl")] + [(v, f"{v}.vert") for v in VERTEX_SHADERS]
    files += [(f, f"{f}.frag") for f in SHADERS]
    shaders = [
        f'<script type="x-shader/x-glsl" id="glsl-{key}">{_asset("shaders", file)}</script>'
        for key, file in files
    ]
    parts = {
        "TITLE": html.escape(f"hdrig viewer: {name}"),
        "CSS": _asset("viewer.css"),
        "SOURCE": html.escape(f"{env.source}: cube faces {env.face_size}², hdrig {__version__}"),
        "SCENE": _script_json(scene_data(env, state)),
        "ENV": _b64(env.faces_half),
        "IRR": _b64(env.irradiance_half),
        "SHADERS": "\n".join(shaders),
        "JS": _asset("viewer.js"),
    }
    page = _asset("viewer.html")
    for key, value in parts.items():
        page = page.replace(f"<!--HDRIG:{key}-->", value)
    return page


def write_viewer(env: Environment, out: str | Path, state: ViewState | None = None) -> Path:
    """Write the page for ``env`` to ``out`` (atomically; into a directory: ``viewer.html``)."""
    out = Path(out)
    if out.is_dir():
        out = out / "viewer.html"
    text = render_page(env, state)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.part")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(out)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise StorageError(f"cannot write the viewer to {out}: {exc.strerror or exc}") from None
    return out


def default_output(source: str | Path) -> Path:
    """Where ``rig view`` writes by default: ``SESSION/derived/viewer.html``, or beside a file."""
    src = Path(source)
    if src.is_dir():
        return src / "derived" / "viewer.html"
    return src.with_name(f"{src.stem}_viewer.html")


def build_viewer(
    source: str | Path, out: str | Path | None = None, *, max_face: int | None = None
) -> tuple[Path, Environment]:
    """Read ``source`` (a session or a probe image), write its viewer; return path and map."""
    from rig.viewer.environment import MAX_FACE

    env = load(source, max_face=max_face or MAX_FACE)
    path = write_viewer(env, out if out is not None else default_output(source))
    return path, env


def stage_viewer(session: str | Path) -> StageResult:
    """The viewer as a processing stage of a probe session (``derived/viewer.html``)."""
    from rig.stages import StageResult

    t0 = time.monotonic()
    path, env = build_viewer(session)
    look = default_state(env)
    note = f"cube faces {env.face_size}x{env.face_size}, opens at {look.ev:+.2f} EV"
    if env.notes:
        note += "; " + "; ".join(env.notes)
    return StageResult(
        "viewer",
        time.monotonic() - t0,
        [path],
        note=note,
        info={"face_size": env.face_size, "ev": look.ev, "notes": list(env.notes)},
    )

"""``rig report SESSION``: one self-contained HTML page that says whether a capture worked.

Everything is inline (images as PNG data URIs, CSS in the page, no script), so the file
opens in any browser on a field laptop with no network. Sections:

1. the plan against what happened: positions, frames, exposures, timings from the
   journal, metering reasons, faults, reshoots and orphans;
2. each bracket: its frames, with a histogram of each (matplotlib);
3. response curves recovered from the JPEG frames (raw is linear and needs none);
4. merged previews; the probe's lat-long and cube cross; a diffuse sphere lit by the
   SH9 irradiance (Ramamoorthi & Hanrahan 2001); a link to the real-time viewer page
   (``rig view``) when there is one; light-field previews when present;
5. per-stage time and estimated error (``derived/stages.json``).
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import io
import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from rig.exposure import format_time
from rig.session import Session

_CSS = """
body{font:14px/1.45 system-ui,sans-serif;margin:2em auto;max-width:1200px;color:#222}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2em}
table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #ddd;padding:.25em .6em;
text-align:left;vertical-align:top}th{background:#f4f4f4}.ok{color:#176b1f}.bad{color:#a11}
figure{display:inline-block;margin:.4em;text-align:center}figcaption{font-size:.85em;color:#555}
img{max-width:100%;border:1px solid #ccc}.wide img{max-width:1150px}code{font-size:.9em}
.facts th{width:7em}.note{color:#555;font-size:.9em}.frame{display:inline-block}
.failure{border:2px solid #a11;background:#fdf0f0;padding:.2em 1em;margin:1em 0}
pre{background:#f8f8f8;padding:.5em;overflow:auto;font-size:.85em}
"""


def _png_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def _encode_png(rgb8: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", np.ascontiguousarray(rgb8[..., ::-1]))
    if not ok:
        raise ValueError("PNG encoding failed")
    return buf.tobytes()


def _thumb(path: Path, width: int) -> bytes | None:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        return None
    h, w = img.shape[:2]
    if w > width:
        img = cv2.resize(img, (width, max(1, round(h * width / w))), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".png", img)
    return buf.tobytes() if ok else None


def _figure_png(fig: Any) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return buf.getvalue()


def _histogram_png(path: Path) -> bytes | None:
    """Per-channel histogram of a frame, log counts, with its clipped fractions marked.

    Axes: code value 0..255 (x) and pixels per code, logarithmic (y). Dashed lines at
    codes 0 and 255 carry the share of pixels clipped there in the worst channel.
    """
    import cv2
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        return None
    fig, ax = plt.subplots(figsize=(3.4, 1.9))
    n = img.shape[0] * img.shape[1]
    low = high = 0.0
    for c, (colour, name) in enumerate((("b", "B"), ("g", "G"), ("r", "R"))):
        hist = np.bincount(img[..., c].ravel(), minlength=256)
        ax.plot(np.arange(256), np.maximum(hist, 0.8), color=colour, lw=0.8, label=name)
        low = max(low, hist[0] / n)
        high = max(high, hist[255] / n)
    ax.set_yscale("log")
    ax.set_xlim(-4, 259)
    ax.set_ylim(bottom=0.8)
    for code, share, align in ((0, low, "left"), (255, high, "right")):
        ax.axvline(code, color="#a11" if share > 0.001 else "#999", ls="--", lw=0.8)
        ax.text(
            code, 1.02, f"{share:.1%} clipped" if share >= 0.0005 else "none clipped",
            transform=ax.get_xaxis_transform(), ha=align, va="bottom", fontsize=6,
            color="#a11" if share > 0.001 else "#555",
        )  # fmt: skip
    ax.set_xlabel("code value", fontsize=7)
    ax.set_ylabel("pixels (log)", fontsize=7)
    ax.tick_params(labelsize=6)
    return _figure_png(fig)


def _srgb_inverse(codes: np.ndarray) -> np.ndarray:
    """The sRGB EOTF (IEC 61966-2-1): code value 0..255 -> linear value 0..1."""
    v = np.asarray(codes, np.float64) / 255.0
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def _reference_code(curve: Any, known: np.ndarray) -> int | None:
    """A code every channel observed, in the middle of what green observed."""
    every = known.all(axis=1)
    if not every.any():
        return None
    codes = np.flatnonzero(every)
    green = np.flatnonzero(known[:, min(1, known.shape[1] - 1)])
    target = float(np.median(green)) if green.size else float(np.median(codes))
    return int(codes[np.argmin(np.abs(codes - target))])


def aligned_response(curve: Any) -> tuple[np.ndarray, np.ndarray, int | None, float]:
    """A response's channels in log2 exposure, all through 0 at one observed code.

    Each channel of a recovered inverse response is known only up to its own scale
    (Debevec & Malik 1997, eq. 2 fixes ``g(Z_mid) = 0`` per channel). Where the middle
    code was never observed, that anchor is extrapolation and the channels' offsets
    mean nothing; aligning them at a code every channel observed compares what the data
    measured (for a white-balanced body a neutral patch gives equal codes).

    Returns
    -------
    log2 : ndarray (K, C)
        ``log2`` exposure per code and channel, 0 at the reference code.
    known : ndarray of bool (K, C)
        Codes the data constrained.
    reference : int or None
        The reference code (None when no code was observed in every channel).
    spread : float
        How far apart, in stops, the channels sat at the reference code before the
        alignment (the offsets the anchor at the middle code had given them).
    """
    known = (
        np.asarray(curve.constrained, bool)
        if curve.constrained is not None
        else np.ones_like(curve.exposure, bool)
    )
    g = np.log2(np.maximum(np.asarray(curve.exposure, np.float64), 1e-300))
    ref = _reference_code(curve, known)
    if ref is None:
        return g, known, None, 0.0
    offsets = g[ref]
    return g - offsets, known, ref, float(offsets.max() - offsets.min())


def _response_png(session: Session, truth: Any = None) -> tuple[bytes | None, list[str]]:
    """Recover a response from each JPEG bracket and plot it, one line style per view.

    Each channel of Debevec & Malik's solution is known up to its own scale; the
    solvers fix it at the middle code (128), which a dark bracket may never reach, and
    the pipeline then re-anchors the channels at a code every channel observed
    (:func:`pipeline.response.anchor_channels`). The plot draws every channel through
    0 at one code that all channels observed, where their relation is measured. With a
    simulator's truth for an sRGB body, the standard sRGB curve (IEC 61966-2-1) is
    drawn dashed, through the same point.
    """
    import cv2
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    from pipeline.response import recover_response

    fig, ax = plt.subplots(figsize=(5.6, 3.6))
    notes = []
    drawn = 0
    styles = ["-", "--", ":", "-."]
    srgb_ref: list[int] = []
    for position, frames in session.brackets().items():
        jpgs = [f.file(".jpg", ".jpeg") for f in frames]
        times = [float(f.exposure.exposure_time) for f in frames]
        if len(frames) < 2 or any(p is None for p in jpgs) or len(set(times)) < 2:
            notes.append(f"{position}: one exposure, no response to recover")
            continue
        stack = [cv2.imread(str(p), cv2.IMREAD_COLOR)[..., ::-1] for p in jpgs]
        try:
            curve = recover_response(stack, times)
        except Exception as exc:  # shown in the report, never fatal to it
            notes.append(f"{position}: {exc}")
            continue
        logs, known, ref, spread = aligned_response(curve)
        style = styles[drawn % len(styles)]
        for c, (colour, name) in enumerate((("r", "R"), ("g", "G"), ("b", "B"))):
            k = min(c, curve.exposure.shape[1] - 1)
            ok = known[:, k]
            ax.plot(curve.codes[ok], logs[ok, k], color=colour, lw=1.1, ls=style,
                    label=f"{position} {name}")  # fmt: skip
        span = int(known.any(axis=1).sum())
        note = f"{position}: {curve.method}, {span} of {len(curve.codes)} codes observed"
        if ref is not None:
            mid = len(curve.codes) // 2
            at = f"; channels drawn through 0 at code {int(curve.codes[ref])}"
            anchor = curve.info.get("anchor")
            if isinstance(anchor, (int, float)):  # the pipeline's scale is set by the data
                at += f" (the merge anchors the channels at code {anchor:g}, seen in each"
                at += f"; {spread:.2f} stops apart there)" if spread > 0.05 else ")"
            elif spread > 0.25 and not known[mid].all():
                at += (
                    f": anchored at the middle code {int(curve.codes[mid])}, which the bracket "
                    f"never reached, they sat {spread:.1f} stops apart (an extrapolation, "
                    "not a colour)"
                )
            elif spread > 0.25:
                at += f" (they differ by {spread:.1f} stops at the middle code)"
            note += at
            srgb_ref.append(int(curve.codes[ref]))
        notes.append(note)
        drawn += 1
    if not drawn:
        plt.close(fig)
        return None, notes
    if truth is not None and srgb_ref and _truth_response(session, truth) == "srgb":
        codes = np.arange(1, 256)
        ref = srgb_ref[0]
        g = np.log2(_srgb_inverse(codes)) - np.log2(_srgb_inverse(np.array([ref])))[0]
        ax.plot(codes, g, color="k", lw=0.9, ls=(0, (4, 3)), label="sRGB (truth)")
        notes.append("dashed black: the simulated body's true curve, sRGB (IEC 61966-2-1)")
    ax.set_xlabel("code value (codes each bracket observed)")
    ax.set_ylabel("log2 exposure, relative to the reference code")
    ax.set_xlim(0, 255)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="lower right")
    return _figure_png(fig), notes


def _truth_response(session: Session, truth: Any) -> str | None:
    """The JPEG response the simulator used for this session's frames, if it says."""
    for f in session.frames():
        for digest in f.sha256:
            rec = truth.frame(digest)
            if rec and isinstance(rec.get("truth"), dict):
                return (rec["truth"].get("jpeg") or {}).get("response")
    return None


def _lit_sphere_png(sh9: Iterable[Iterable[float]], size: int = 160) -> bytes:
    """A diffuse white sphere lit by SH9 irradiance, seen from +Z, tone-mapped."""
    from pipeline.panorama.ramamoorthi2001 import irradiance
    from pipeline.tonemap import to_srgb8, tonemap

    coeffs = np.asarray(list(sh9), np.float64)
    y, x = np.mgrid[1 : -1 : size * 1j, -1 : 1 : size * 1j]
    r2 = x * x + y * y
    inside = r2 < 1
    normals = np.stack([x, y, np.sqrt(np.clip(1 - r2, 0, 1))], axis=-1)
    e = np.asarray(irradiance(coeffs, normals[inside]), np.float64)
    img = np.zeros((size, size, 3), np.float32)
    img[inside] = np.maximum(e.reshape(-1, img.shape[-1]) / np.pi, 0)
    # one linear exposure for the whole sphere: its brightest side at display white
    white = float(np.percentile(img[inside].max(axis=-1), 99.5)) or 1.0
    out = to_srgb8(tonemap(img, method="linear", white=white))
    out[~inside] = 255
    return _encode_png(out)


def _journal_detail(r: dict[str, Any]) -> str:
    """One journal record in words (plain text; the caller escapes it once)."""
    kind = r["kind"]
    if kind == "moving":
        return f"{r['position']}: moving to {_axes(r.get('target'))}"
    if kind == "moved":
        return f"{r['position']}: reached {_axes(r.get('reached'))}"
    if kind == "metered":
        times = ", ".join(_time_text(e["exposure_time"]) for e in r["exposures"])
        return f"{r['position']}: {times} s ({r.get('reason', '')})"
    if kind == "saved":
        files = ", ".join(
            f"{f['file']} ({f['size'] / 1e6:.2f} MB, sha256 {f['sha256'][:10]})" for f in r["files"]
        )
        return (
            f"{r['position']}/{r['index']} {_time_text(r['exposure']['exposure_time'])} s: {files}"
        )
    if kind == "started":
        if r.get("resumed"):
            return f"run resumed: {r.get('done', 0)} frames already there"
        return "run started"
    if kind == "complete":
        return f"complete: {r.get('frames', 0)} frames"
    if kind in ("interrupted", "aborted"):
        return f"{kind} (Ctrl-C) with {r.get('frames', 0)} frames saved"
    if kind == "fault":
        return f"{r.get('error', 'fault')}: {r.get('message', '')}"
    if kind == "position":
        return f"position {r.get('source', '')}: {_axes(r.get('position'))}"
    rest = {k: v for k, v in r.items() if k not in ("kind", "seq", "t")}
    return ", ".join(f"{k} {v}" for k, v in rest.items())


def _axes(values: Any) -> str:
    if not isinstance(values, dict) or not values:
        return "-"
    return ", ".join(f"{k} {float(v):g}" for k, v in values.items())


def _time_text(exact: Any) -> str:
    """``1/125``; with the camera's exact value after it when the two differ."""
    from fractions import Fraction

    t = Fraction(str(exact))
    shown = format_time(t)
    try:
        same = Fraction(shown) == t
    except (ValueError, ZeroDivisionError):
        same = False
    return shown if same else f"{shown} (exactly {t})"


def _journal_tables(session: Session) -> str:
    recs = session.journal.records
    rows = []
    t_prev = None
    for r in recs:
        t = _dt.datetime.fromisoformat(r["t"])
        dt = "" if t_prev is None else f"{(t - t_prev).total_seconds():.2f}"
        t_prev = t
        kind = r["kind"]
        detail = html.escape(_journal_detail(r))
        if kind in ("fault", "interrupted", "aborted"):
            detail = f"<span class=bad>{detail}</span>"
        rows.append(
            f"<tr><td>{r['seq']}</td><td>{r['t'][11:23]}</td><td>{dt}</td>"
            f"<td>{html.escape(kind)}</td><td>{detail}</td></tr>"
        )
    return (
        "<table class=journal><tr><th>#</th><th>time (UTC)</th><th>+s</th><th>record</th>"
        "<th>detail</th></tr>" + "".join(rows) + "</table>"
    )


def _plan_vs_actual(session: Session) -> str:
    from rig.plans import Expose, Meter, Move
    from rig.session import build_plan

    metered = {r["position"]: r["exposures"] for r in session.journal.of_kind("metered")}
    plan = build_plan(session.plan, root=session.root)  # a Python plan: the session copy
    planned: dict[str, int] = {}
    reply: Any = None
    while True:
        try:
            step = plan.send(reply)
        except StopIteration:
            break
        reply = None
        if isinstance(step, Meter):
            from rig.plans import Exposure

            reply = [Exposure.from_json(e) for e in metered.get(step.position, [])]
            planned.setdefault(step.position, 0)
        elif isinstance(step, Expose):
            planned[step.position] = planned.get(step.position, 0) + 1
        elif isinstance(step, Move):
            planned.setdefault(step.position, 0)
    saved = session.brackets()
    faults = len(session.events("fault"))
    orphans = (
        sum(1 for _ in (session.root / "orphans").rglob("*"))
        if (session.root / "orphans").exists()
        else 0
    )
    meters = set(metered)
    rows = []
    for pos, n in planned.items():
        got = len(saved.get(pos, []))
        cls = "ok" if got == n and n else "bad"
        times = ", ".join(_time_text(f.exposure.exposure_time) for f in saved.get(pos, []))
        shown_n = n if (pos in metered or not _is_metered(session)) else "metering pending"
        how = "metered" if pos in meters else "as planned"
        rows.append(
            f"<tr><td>{html.escape(pos)}</td><td>{shown_n} ({how})</td>"
            f"<td class={cls}>{got}</td><td>{html.escape(times)}</td></tr>"
        )
    status = "complete" if session.complete else "not complete (run rig resume)"
    runs = len(session.events("started"))
    return (
        f"<p>status: <b class={'ok' if session.complete else 'bad'}>{status}</b>; "
        f"runs: {runs}; faults: {faults}; orphaned files: {orphans}</p>"
        "<table><tr><th>position</th><th>planned frames</th><th>saved</th>"
        "<th>exposure times (s)</th></tr>" + "".join(rows) + "</table>"
        "<p class=note>Exposure times as photographers write them; where the camera's "
        "exact value differs (a body's 1/161 s marked 1/160), it follows in brackets. "
        "A metered position plans the bracket its test shots chose.</p>"
    )


def _is_metered(session: Session) -> bool:
    return "auto" in (session.plan.get("policy") or {})


def _img(uri: str, caption: str, *, wide: bool = False, width: int | None = None) -> str:
    cls = " class=wide" if wide else ""
    size = f' width="{width}"' if width else ""
    return (
        f'<figure{cls}><img src="{uri}" alt="{html.escape(caption)}"{size}>'
        f"<figcaption>{html.escape(caption)}</figcaption></figure>"
    )


def _viewer_link(session: Session, report_path: Path) -> str:
    """A link to the session's real-time viewer page, or how to make one (probe sessions)."""
    import os

    viewer = session.dir.derived / "viewer.html"
    if viewer.exists():
        href = os.path.relpath(viewer.resolve(), report_path.resolve().parent)
        return (
            f'<p><a href="{html.escape(Path(href).as_posix())}">open the real-time viewer</a>: '
            "the probe lighting a mirror and a diffuse sphere, at any exposure (WebGL2)</p>"
        )
    if (session.dir.derived / "probe" / "latlong.exr").exists():
        return (
            "<p>real-time viewer: make it with <code>rig view "
            + html.escape(str(session.root))
            + "</code></p>"
        )
    return ""


_PLAN_TITLES = {
    "probe": "Light probe",
    "lightfield": "Light-field grid",
    "bracket": "Bracket",
    "python": "Plan",
}
#: directory names that say nothing about a session (the demo's is "session")
_GENERIC_NAMES = {"session", "capture", "shoot", "out", "output", "."}


def report_title(session: Session) -> str:
    """``Light probe SHOOT1`` (``Light probe hdrig-demo/session`` for a generic name)."""
    kind = _PLAN_TITLES.get(str(session.plan.get("name")), "Session")
    root = session.root.resolve()
    name = root.name
    if name.lower() in _GENERIC_NAMES and root.parent.name:
        name = f"{root.parent.name}/{name}"
    return f"{kind} {name}"


def _plan_words(plan: dict[str, Any]) -> str:
    """The plan in a sentence."""
    kind = plan.get("name")
    policy = plan.get("policy") or {}
    if "auto" in policy:
        a = policy["auto"] or {}
        how = (
            "a bracket metered by test shots (highlights unclipped, shadows at SNR "
            f"{a.get('target_snr', 10):g} or better, at most {a.get('max_shots', 9)} shots)"
        )
    elif "evs" in policy:
        base = policy.get("base")
        how = f"EV steps {', '.join(f'{e:+g}' for e in policy['evs'])} around " + (
            f"{_time_text(base)} s" if base else "the metered exposure"
        )
    elif "times" in policy:
        how = f"exposure times {', '.join(_time_text(t) for t in policy['times'])} s"
    else:
        how = "its own exposures"
    extra = []
    if plan.get("f_number"):
        extra.append(f"f/{plan['f_number']:g}")
    if plan.get("iso"):
        extra.append(f"ISO {plan['iso']}")
    fixed = f" ({', '.join(extra)})" if extra else ""
    if kind == "probe":
        az = ", ".join(f"{float(a):g}" for a in plan.get("azimuths", (0, 90)))
        return f"mirror-ball views at azimuths {az} degrees; at each, {how}{fixed}"
    if kind == "lightfield":
        c = plan.get("centre") or (0, 0)
        return (
            f"a {plan.get('nx')} x {plan.get('ny')} grid, {plan.get('spacing_mm'):g} mm "
            f"apart, centred at x {float(c[0]):g}, y {float(c[1]):g} mm; at each, "
            f"{how}{fixed}"
        )
    if kind == "python":
        return f"the user plan {plan.get('ref')} with {plan.get('kwargs') or 'no arguments'}"
    return f"one position; {how}{fixed}"


def _facts_table(session: Session) -> str:
    """Plan, devices, lens and software as rows a person reads (raw JSON folded away)."""
    devices = session.info.get("devices", {}) or {}
    cam = devices.get("camera") or {}
    rows = [("Plan", _plan_words(session.plan))]
    body = " ".join(x for x in (cam.get("manufacturer"), cam.get("model")) if x) or "unknown"
    serial = f", serial {cam['serial_number']}" if cam.get("serial_number") else ""
    rows.append(("Camera", f"{body}{serial} at {devices.get('camera_url') or '?'}"))
    lens = devices.get("lens") or {}
    if lens.get("focal_length_mm"):
        text = f"{lens['focal_length_mm']:g} mm on a {lens.get('sensor_width_mm', 36):g} mm sensor"
        if lens.get("distance_mm"):
            text += f", {lens['distance_mm']:g} mm from the ball"
        if lens.get("sphere_radius_mm"):
            text += f" of radius {lens['sphere_radius_mm']:g} mm"
        rows.append(("Lens", text))
    rig = devices.get("rig") or {}
    profile = (rig.get("profile") or {}) if isinstance(rig, dict) else {}
    motion = devices.get("motion_url")
    if motion:
        name = profile.get("name") or devices.get("profile") or ""
        rows.append(("Motion", f"{motion}" + (f", profile {name}" if name else "")))
    else:
        rows.append(("Motion", "none (the camera stays where it is)"))
    sw = session.info.get("software", {}) or {}
    parts = [f"hdrig {sw['hdrig']}"] if sw.get("hdrig") else []
    parts += [f"{k} {v}" for k, v in sw.items() if k not in ("hdrig", "platform")]
    if sw.get("platform"):
        parts.append(f"on {sw['platform']}")
    rows.append(("Software", ", ".join(parts) or "unknown"))
    first = session.events("started")
    if first:
        rows.append(("Shot", f"{first[0]['t'][:19].replace('T', ' ')} UTC"))
    body_rows = "".join(
        f"<tr><th>{html.escape(k)}</th><td>{html.escape(str(v))}</td></tr>" for k, v in rows
    )
    raw = html.escape(json.dumps({"plan": session.plan, "software": sw}, indent=1))
    return (
        f"<table class=facts>{body_rows}</table>"
        f"<details><summary>plan and software as recorded (session.json)</summary>"
        f"<pre>{raw}</pre></details>"
    )


def _stages(session: Session) -> list[dict[str, Any]]:
    path = session.dir.derived / "stages.json"
    if not path.exists():
        return []
    try:
        return list(json.loads(path.read_text()))
    except (OSError, ValueError):
        return []


def _failure_banner(stages: list[dict[str, Any]], session: Session) -> str:
    failed = [s for s in stages if (s.get("info") or {}).get("failed")]
    if not failed:
        return ""
    items = "".join(
        f"<li><b>{html.escape(s['name'])}</b>: {html.escape(s['error'].removeprefix('failed: '))}"
        "</li>"
        for s in failed
    )
    return (
        "<div class=failure role=alert><p><b>A processing stage failed.</b> What ran "
        "before it, and what does not need it, is shown below; after fixing the cause, "
        f"run <code>rig report {html.escape(str(session.root))} --process</code> again.</p>"
        f"<ul>{items}</ul></div>"
    )


def _truth_section(session: Session, truth: Any, stages: list[dict[str, Any]]) -> str:
    """Errors of the merged views and of the probe against the simulator's truth."""
    from pipeline.io import read_image
    from rig.truth import format_error, log_error

    rows = []
    brackets = session.brackets()
    matched = sum(truth.matched(frames) for frames in brackets.values())
    total = sum(len(frames) for frames in brackets.values())
    merged = session.dir.derived / "merged"
    for position, frames in brackets.items():
        path = merged / f"{position}.exr"
        render = truth.render_of(frames)
        if render is None or not path.exists():
            why = "not merged yet" if not path.exists() else "no truth for these frames"
            rows.append((f"merge {position}", why))
            continue
        image, _ = read_image(path)
        conf = image[..., 3] if image.shape[-1] > 3 else None
        if image.shape[:2] != render.shape[:2]:
            rows.append((f"merge {position}", "sizes differ from the truth"))
            continue
        rows.append((f"merge {position}", format_error(log_error(image[..., :3], render, conf))))
    probe = next((s for s in stages if s["name"] == "probe"), None)
    probe_json = session.dir.derived / "probe" / "probe.json"
    if probe is not None and probe_json.exists():
        err = json.loads(probe_json.read_text()).get("truth_error")
        rows.append(("probe (lat-long)", format_error(err) if err else "no truth environment"))
    lens = "" if (session.info.get("devices", {}) or {}).get("lens") else (
        " The session recorded no lens (the simulated body writes no EXIF lens data), "
        "so processing used the truth's lens and ball size, as EXIF would give them."
    )  # fmt: skip
    body = "".join(f"<tr><td>{html.escape(k)}</td><td>{html.escape(v)}</td></tr>" for k, v in rows)
    return (
        "<h2>Against the simulator's truth</h2>"
        f"<p>Truth: <code>{html.escape(str(truth.folder))}</code>; {matched} of {total} "
        "frames found in it (matched by the sha256 the journal vouches for). Errors are "
        "of luminance, in stops, after one global gain (camera units against scene "
        f"units): median and 95th percentile of |log2(estimate / truth)|.{html.escape(lens)}"
        "</p><table><tr><th>output</th><th>error against truth</th></tr>" + body + "</table>"
    )


def build_report(
    session_path: str | Path, out: str | Path | None = None, *, truth: Any = None
) -> Path:
    """Write the session's report; return its path (``derived/report.html`` by default).

    ``truth`` (a :class:`rig.truth.SimTruth`) defaults to the one the session has
    (:func:`rig.truth.find_truth`).
    """
    from rig.truth import find_truth

    session = Session(session_path)
    out_path = Path(out) if out else session.dir.derived / "report.html"
    if truth is None:
        from rig.errors import ConfigError

        try:
            truth = find_truth(session)
        except ConfigError:  # an unreadable truth folder costs its section, not the report
            truth = None
    stages = _stages(session)
    parts: list[str] = []
    title = report_title(session)
    parts.append(f"<h1>{html.escape(title)}</h1>")
    parts.append(_failure_banner(stages, session))
    parts.append(_facts_table(session))
    parts.append("<h2>Plan against what happened</h2>")
    parts.append(_plan_vs_actual(session))
    parts.append("<details><summary>journal</summary>" + _journal_tables(session) + "</details>")

    parts.append("<h2>Brackets</h2>")
    parts.append(
        "<p class=note>Each frame as the camera wrote it (its JPEG), with the histogram of "
        "each channel: code value across, pixels per code up (logarithmic); the dashed "
        "lines at 0 and 255 carry the share of pixels clipped black or white in the "
        "worst channel (red when above 0.1%).</p>"
    )
    for pos, frames in session.brackets().items():
        parts.append(f"<h3>{html.escape(pos)}</h3>")
        for f in frames:
            jpg = f.file(".jpg", ".jpeg", ".png", ".tif", ".tiff")
            if jpg is None:
                parts.append(f"<p>{f.index}: {html.escape(f.exposure.describe())} (raw only)</p>")
                continue
            thumb = _thumb(jpg, 240)
            hist = _histogram_png(jpg)
            caption = f"{pos} frame {f.index}: {f.exposure.describe()}"
            parts.append("<div class=frame>")
            if thumb:
                parts.append(_img(_png_uri(thumb), caption))
            if hist:
                parts.append(_img(_png_uri(hist), f"histogram of {pos} frame {f.index}"))
            parts.append("</div>")

    parts.append("<h2>Response curves</h2>")
    png, notes = _response_png(session, truth)
    if png:
        parts.append(
            _img(
                _png_uri(png),
                "inverse response recovered from each bracket's JPEGs (one "
                "line style per view, one colour per channel)",
            )
        )
    raw = any(f.file(".dng") for fs in session.brackets().values() for f in fs)
    if raw:
        notes.append("raw frames are linear and are merged without a response")
    parts.append("<ul class=note>" + "".join(f"<li>{html.escape(n)}</li>" for n in notes) + "</ul>")

    previews = session.dir.derived / "previews"
    merged = sorted(previews.glob("merged_*.png")) if previews.exists() else []
    if merged:
        parts.append("<h2>Merged previews</h2>")
        parts.append(
            "<p class=note>Each position's merged HDR image, tone-mapped for display "
            "(Reinhard global); colours brighter than display white go to white.</p>"
        )
        for p in merged:
            thumb = _thumb(p, 560)
            if thumb:
                parts.append(_img(_png_uri(thumb), f"merged {p.stem.removeprefix('merged_')}"))
    probe_maps = [
        ("probe_latlong.png", "lat-long panorama (centre: -Z, the direction the camera "
         "looked at azimuth 0)", 1150),
        ("probe_cube_cross.png", "cube map (horizontal cross: +Y top, -X +Z +X -Z across, "
         "-Y bottom)", 1150),
        ("probe_angular.png", "angular map (Debevec's light-probe format: centre +Z, rim "
         "-Z)", 420),
        ("probe_irradiance.png", "diffuse irradiance, lat-long (SH9, Ramamoorthi & "
         "Hanrahan 2001)", 420),
    ]  # fmt: skip
    if any((previews / n).exists() for n, _, _ in probe_maps):
        parts.append("<h2>Light probe</h2>")
        for name, caption, width in probe_maps:
            p = previews / name
            if p.exists():
                thumb = _thumb(p, width)
                if thumb:  # a small map (irradiance, 128 x 64) is shown at the width asked
                    parts.append(_img(_png_uri(thumb), caption, wide=width > 600, width=width))
        probe_json = session.dir.derived / "probe" / "probe.json"
        if probe_json.exists():
            sh9 = json.loads(probe_json.read_text()).get("sh9")
            if sh9:
                parts.append(
                    _img(_png_uri(_lit_sphere_png(sh9)), "diffuse sphere lit by the SH9 irradiance")
                )
    parts.append(_viewer_link(session, out_path))
    lfdir = session.dir.derived / "lightfield"
    lf = sorted(lfdir.glob("*.png")) if lfdir.exists() else []
    if lf:
        parts.append("<h2>Light field</h2>")
        words = {
            "refocus_near": "refocused on the nearest depth of the focal stack",
            "refocus_far": "refocused on the farthest depth of the focal stack",
            "all_in_focus": "all in focus (each pixel from its sharpest depth)",
        }
        for p in lf:
            thumb = _thumb(p, 360)
            if thumb:
                parts.append(_img(_png_uri(thumb), words.get(p.stem, p.stem)))

    if truth is not None:
        parts.append(_truth_section(session, truth, stages))

    if stages:
        parts.append(
            "<h2>Stages</h2><table><tr><th>stage</th><th>seconds</th>"
            "<th>error against truth / note</th><th>outputs</th></tr>"
        )
        for st in stages:
            failed = (st.get("info") or {}).get("failed")
            cls = " class=bad" if failed else ""
            parts.append(
                f"<tr><td>{html.escape(st['name'])}</td><td>{st['seconds']:.2f}</td>"
                f"<td{cls}>{html.escape(st['error'] or st['note'])}</td>"
                f"<td>{html.escape(', '.join(st['outputs']))}</td></tr>"
            )
        parts.append("</table>")
    page = (
        "<!doctype html><html lang=en><head><meta charset=utf-8>"
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>"
        + "\n".join(p for p in parts if p)
        + "</body></html>\n"
    )
    out_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_path.with_name(out_path.name + ".part")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(out_path)
    return out_path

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
    import cv2
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        return None
    fig, ax = plt.subplots(figsize=(3.2, 1.6))
    for c, colour in enumerate(("b", "g", "r")):
        hist = np.bincount(img[..., c].ravel(), minlength=256)
        ax.plot(hist, color=colour, lw=0.8)
    ax.set_yscale("log")
    ax.set_xlim(0, 255)
    ax.set_yticks([])
    ax.tick_params(labelsize=7)
    return _figure_png(fig)


def _response_png(session: Session) -> tuple[bytes | None, str]:
    """Recover a response from each JPEG bracket and plot it."""
    import cv2
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    from pipeline.response import recover_response

    fig, ax = plt.subplots(figsize=(4.5, 3))
    notes = []
    drawn = 0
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
        known = (
            np.asarray(curve.constrained, bool)
            if curve.constrained is not None
            else np.ones_like(curve.exposure, bool)
        )
        for c, colour in enumerate(("r", "g", "b")):
            k = min(c, curve.exposure.shape[1] - 1)
            ok = known[:, k]
            g = np.log2(np.maximum(curve.exposure[:, k], 1e-12))
            ax.plot(curve.codes[ok], g[ok], color=colour, lw=1)
        span = int(known.any(axis=1).sum())
        notes.append(f"{position}: {curve.method}, {span} of {len(curve.codes)} codes observed")
        drawn += 1
    if not drawn:
        plt.close(fig)
        return None, "; ".join(notes)
    ax.set_xlabel("code value (codes the bracket observed)")
    ax.set_ylabel("log2 relative exposure")
    ax.grid(alpha=0.3)
    return _figure_png(fig), "; ".join(notes)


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


def _journal_tables(session: Session) -> str:
    recs = session.journal.records
    rows = []
    t_prev = None
    for r in recs:
        t = _dt.datetime.fromisoformat(r["t"])
        dt = "" if t_prev is None else f"{(t - t_prev).total_seconds():.2f}"
        t_prev = t
        kind = r["kind"]
        detail = ""
        if kind == "moved":
            detail = f"{r['position']} -> {r.get('reached')}"
        elif kind == "metered":
            times = ", ".join(e["exposure_time"] for e in r["exposures"])
            detail = f"{r['position']}: {times} ({r.get('reason', '')})"
        elif kind == "saved":
            files = ", ".join(
                f"{f['file']} ({f['size'] / 1e6:.2f} MB, {f['sha256'][:10]})" for f in r["files"]
            )
            detail = f"{r['position']}/{r['index']} {r['exposure']['exposure_time']} s: {files}"
        elif kind in ("fault", "interrupted", "aborted"):
            detail = f"<span class=bad>{html.escape(str(r.get('message', kind)))}</span>"
        elif kind in ("started", "complete"):
            detail = html.escape(
                json.dumps({k: v for k, v in r.items() if k not in ("kind", "seq", "t")})
            )
        if kind not in ("fault", "interrupted", "aborted"):
            detail = html.escape(detail)
        rows.append(
            f"<tr><td>{r['seq']}</td><td>{r['t'][11:23]}</td><td>{dt}</td>"
            f"<td>{kind}</td><td>{detail}</td></tr>"
        )
    return (
        "<table><tr><th>#</th><th>time (UTC)</th><th>+s</th><th>record</th>"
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
    rows = []
    for pos, n in planned.items():
        got = len(saved.get(pos, []))
        cls = "ok" if got == n and n else "bad"
        times = ", ".join(
            f"{format_time(f.exposure.exposure_time)} ({f.exposure.exposure_time})"
            for f in saved.get(pos, [])
        )
        rows.append(
            f"<tr><td>{pos}</td><td>{n if pos in metered else '?'}</td>"
            f"<td class={cls}>{got}</td><td>{html.escape(times)}</td></tr>"
        )
    status = "complete" if session.complete else "not complete (run rig resume)"
    runs = len(session.events("started"))
    return (
        f"<p>status: <b class={'ok' if session.complete else 'bad'}>{status}</b>; "
        f"runs: {runs}; faults: {faults}; orphaned files: {orphans}</p>"
        "<table><tr><th>position</th><th>planned frames</th><th>saved</th>"
        "<th>exposure times (s)</th></tr>" + "".join(rows) + "</table>"
    )


def _img(uri: str, caption: str, *, wide: bool = False) -> str:
    cls = " class=wide" if wide else ""
    return (
        f'<figure{cls}><img src="{uri}" alt="{html.escape(caption)}">'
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


def build_report(session_path: str | Path, out: str | Path | None = None) -> Path:
    """Write the session's report; return its path (``derived/report.html`` by default)."""
    session = Session(session_path)
    out_path = Path(out) if out else session.dir.derived / "report.html"
    parts: list[str] = []
    title = f"hdrig session {session.root.name}"
    parts.append(f"<h1>{html.escape(title)}</h1>")
    devices = session.info.get("devices", {})
    cam = devices.get("camera") or {}
    parts.append(
        "<p>plan <code>"
        + html.escape(json.dumps(session.plan))
        + "</code><br>camera: "
        + html.escape(
            f"{cam.get('manufacturer', '')} {cam.get('model', '')} "
            f"({devices.get('camera_url', '')})"
        )
        + "<br>motion: "
        + html.escape(str(devices.get("motion_url") or "none"))
        + "<br>software: "
        + html.escape(json.dumps(session.info.get("software", {})))
        + "</p>"
    )
    parts.append("<h2>Plan against what happened</h2>")
    parts.append(_plan_vs_actual(session))
    parts.append("<details><summary>journal</summary>" + _journal_tables(session) + "</details>")

    parts.append("<h2>Brackets</h2>")
    for pos, frames in session.brackets().items():
        parts.append(f"<h3>{html.escape(pos)}</h3>")
        for f in frames:
            jpg = f.file(".jpg", ".jpeg", ".png", ".tif", ".tiff")
            if jpg is None:
                parts.append(f"<p>{f.index}: {f.exposure.describe()} (raw only)</p>")
                continue
            thumb = _thumb(jpg, 240)
            hist = _histogram_png(jpg)
            if thumb:
                parts.append(_img(_png_uri(thumb), f"{f.index}: {f.exposure.describe()}"))
            if hist:
                parts.append(_img(_png_uri(hist), f"histogram {f.index}"))

    parts.append("<h2>Response curves</h2>")
    png, note = _response_png(session)
    if png:
        parts.append(_img(_png_uri(png), "inverse response recovered from the JPEGs"))
    raw = any(f.file(".dng") for fs in session.brackets().values() for f in fs)
    parts.append(
        f"<p>{html.escape(note)}"
        + ("; raw frames are linear and are merged without a response" if raw else "")
        + "</p>"
    )

    previews = session.dir.derived / "previews"
    merged = sorted(previews.glob("merged_*.png")) if previews.exists() else []
    if merged:
        parts.append("<h2>Merged previews</h2>")
        for p in merged:
            thumb = _thumb(p, 560)
            if thumb:
                parts.append(_img(_png_uri(thumb), p.stem.removeprefix("merged_")))
    probe_png = [previews / n for n in ("probe_latlong.png", "probe_cube_cross.png")]
    if any(p.exists() for p in probe_png):
        parts.append("<h2>Light probe</h2>")
        for p in probe_png:
            if p.exists():
                thumb = _thumb(p, 1150)
                if thumb:
                    parts.append(_img(_png_uri(thumb), p.stem.removeprefix("probe_"), wide=True))
        probe_json = session.dir.derived / "probe" / "probe.json"
        if probe_json.exists():
            sh9 = json.loads(probe_json.read_text()).get("sh9")
            if sh9:
                parts.append(
                    _img(_png_uri(_lit_sphere_png(sh9)), "diffuse sphere lit by the SH9 irradiance")
                )
    parts.append(_viewer_link(session, out_path))
    lf = (
        sorted((session.dir.derived / "lightfield").glob("*.png"))
        if (session.dir.derived / "lightfield").exists()
        else []
    )
    if lf:
        parts.append("<h2>Light field</h2>")
        for p in lf:
            thumb = _thumb(p, 360)
            if thumb:
                parts.append(_img(_png_uri(thumb), p.stem))

    stages_json = session.dir.derived / "stages.json"
    if stages_json.exists():
        stages = json.loads(stages_json.read_text())
        parts.append(
            "<h2>Stages</h2><table><tr><th>stage</th><th>seconds</th>"
            "<th>error against truth / note</th><th>outputs</th></tr>"
        )
        for s in stages:
            parts.append(
                f"<tr><td>{html.escape(s['name'])}</td><td>{s['seconds']:.2f}</td>"
                f"<td>{html.escape(s['error'] or s['note'])}</td>"
                f"<td>{html.escape(', '.join(s['outputs']))}</td></tr>"
            )
        parts.append("</table>")
    page = (
        "<!doctype html><html lang=en><head><meta charset=utf-8>"
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>"
        + "\n".join(parts)
        + "</body></html>\n"
    )
    out_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_path.with_name(out_path.name + ".part")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(out_path)
    return out_path

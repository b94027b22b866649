"""The simulator's ground truth, read back for error figures on simulated sessions.

A simulated rig (``rig sim rig --truth DIR``, or an in-process ``sim:`` camera, which
writes ``SESSION/truth``) records what every frame should show, in the layout of
:mod:`simulators.rig`: ``rig.json`` (scene, lens), ``environment.npy`` (the lat-long a
probe should recover), ``renders/*.npy`` (the radiance of each pose) and
``frames/<sha256>.json`` (per file). A session's frames are matched by the sha256 the
journal vouches for, so truth from another run can never be taken for this one's.

This module reads plain JSON and ``.npy`` only; it never imports :mod:`simulators`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from rig.errors import ConfigError

TRUTH_SUBDIR = "truth"


class SimTruth:
    """A truth folder a simulator wrote.

    Parameters
    ----------
    folder : path
        The folder (it holds ``rig.json``).
    """

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        info = self.folder / "rig.json"
        if not info.is_file():
            raise ConfigError(
                f"{self.folder} is not a simulator truth folder (no rig.json); "
                "`rig sim rig --truth DIR` writes one"
            )
        try:
            self.info: dict[str, Any] = json.loads(info.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise ConfigError(f"{info}: not readable as JSON ({exc})") from None
        self._renders: dict[str, np.ndarray] = {}

    @property
    def lens(self) -> dict[str, float]:
        """Lens and ball as the simulated body would write them in EXIF (it writes none)."""
        keys = ("focal_length_mm", "sensor_width_mm", "distance_mm", "focal_px")
        lens = self.info.get("lens", {})
        out = {k: float(lens[k]) for k in (*keys, "sphere_radius_mm") if k in lens}
        return out

    @property
    def has_environment(self) -> bool:
        """Whether the scene has an environment a probe should recover."""
        return bool(self.info.get("environment"))

    def latlong(self, width: int, height: int | None = None) -> np.ndarray:
        """The environment as a (height, width, 3) lat-long (area-resampled if needed)."""
        import cv2

        height = height or width // 2
        env = np.load(self.folder / self.info["environment"], allow_pickle=False)
        if env.shape[:2] != (height, width):
            env = cv2.resize(env, (width, height), interpolation=cv2.INTER_AREA)
        return env

    def frame(self, sha256: str) -> dict[str, Any] | None:
        """The truth record of the file with this sha256, or None."""
        path = self.folder / "frames" / f"{sha256}.json"
        if not path.is_file():
            return None
        try:
            return json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None

    def render(self, name: str) -> np.ndarray:
        """A render's radiance array (cached)."""
        if name not in self._renders:
            self._renders[name] = np.load(self.folder / name, allow_pickle=False)
        return self._renders[name]

    def render_of(self, frames: list[Any]) -> np.ndarray | None:
        """The radiance a bracket (a list of :class:`rig.session.Frame`) shows, or None.

        None unless every frame of the bracket is in the truth and all show one render.
        """
        names = set()
        for f in frames:
            recs = [self.frame(s) for s in f.sha256]
            recs = [r for r in recs if r is not None]
            if not recs or not recs[0].get("render"):
                return None
            names.add(recs[0]["render"])
        if len(names) != 1:
            return None
        return self.render(names.pop())

    def matched(self, frames: list[Any]) -> int:
        """How many of ``frames`` have truth records here."""
        return sum(1 for f in frames if any(self.frame(s) for s in f.sha256))


#: where ``rig report --truth DIR`` records the folder it was given (inside ``derived/``)
LINK_FILE = "truth.json"


def find_truth(session: Any, explicit: str | Path | None = None) -> SimTruth | None:
    """The truth of a session, or None.

    ``explicit`` first; else ``SESSION/truth`` (written by an in-process ``sim:``
    camera); else the folder an earlier ``rig report --truth DIR`` recorded in
    ``derived/truth.json``.
    """
    if explicit is not None:
        return SimTruth(explicit)
    own = Path(session.root) / TRUTH_SUBDIR
    if (own / "rig.json").is_file():
        return SimTruth(own)
    link = Path(session.root) / "derived" / LINK_FILE
    if link.is_file():
        try:
            folder = Path(json.loads(link.read_text(encoding="utf-8"))["folder"])
        except (OSError, ValueError, KeyError, TypeError):
            return None
        if (folder / "rig.json").is_file():
            return SimTruth(folder)
    return None


def link_truth(session: Any, truth: SimTruth) -> None:
    """Record ``truth`` for the session (``derived/truth.json``), for later reports."""
    derived = Path(session.root) / "derived"
    derived.mkdir(parents=True, exist_ok=True)
    text = json.dumps({"folder": str(truth.folder.resolve())}) + "\n"
    (derived / LINK_FILE).write_text(text, encoding="utf-8")


def session_lens(session: Any) -> dict[str, float]:
    """The lens (and ball) a session's processing uses.

    What ``session.json`` recorded (a ``sim:`` camera records it, as EXIF would give it);
    else, for a simulated body that recorded none (over PTP/IP it writes no EXIF lens
    data), the lens of its truth folder (:func:`find_truth`); else nothing.
    """
    recorded = dict((session.info.get("devices", {}) or {}).get("lens") or {})
    if recorded:
        return recorded
    try:
        truth = find_truth(session)
    except ConfigError:
        return {}
    return truth.lens if truth is not None else {}


def log_error(
    estimate: np.ndarray, truth: np.ndarray, confidence: np.ndarray | None = None
) -> dict[str, float]:
    """Luminance error in stops after one global gain (camera units against scene units).

    Pixels count where both are positive and ``confidence`` (when given) is positive;
    the gain is the median ratio, so the figure says how far the shape of the
    radiance is off, not its unit.

    Returns
    -------
    dict
        ``median_stops``, ``p95_stops`` (of ``|log2(estimate / truth)|`` after the gain)
        and ``coverage`` (fraction of pixels counted).
    """
    est = np.asarray(estimate, np.float64)
    ref = np.asarray(truth, np.float64)
    if est.shape[:2] != ref.shape[:2]:
        raise ValueError(f"shapes differ: {est.shape[:2]} against truth {ref.shape[:2]}")
    lum_e = est[..., :3].mean(axis=-1) if est.ndim == 3 else est
    lum_t = ref[..., :3].mean(axis=-1) if ref.ndim == 3 else ref
    ok = (lum_e > 0) & (lum_t > 0) & np.isfinite(lum_e) & np.isfinite(lum_t)
    if confidence is not None:
        ok &= np.asarray(confidence) > 0
    if ok.sum() < 16:
        return {"median_stops": math.nan, "p95_stops": math.nan, "coverage": 0.0}
    ratio = np.log2(lum_e[ok] / lum_t[ok])
    ratio -= np.median(ratio)
    a = np.abs(ratio)
    return {
        "median_stops": float(np.median(a)),
        "p95_stops": float(np.percentile(a, 95)),
        "coverage": float(ok.mean()),
    }


def format_error(err: dict[str, float]) -> str:
    """``median |log2| 0.041 stops, p95 0.23 (after one gain)``."""
    if not math.isfinite(err.get("median_stops", math.nan)):
        return "no pixels to compare"
    return (
        f"median |log2| {err['median_stops']:.3f} stops, p95 {err['p95_stops']:.2f} "
        f"(after one gain; {err['coverage']:.0%} of pixels)"
    )


__all__ = ["SimTruth", "find_truth", "format_error", "link_truth", "log_error", "session_lens"]

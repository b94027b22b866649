"""Probe reports are strict JSON: numbers and lists, NaN as null, never a repr string."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from pipeline.io import write_image
from rig.cli.main import main
from rig.jsondata import dumps, json_data
from tests.probe.simprobe import render_view


def strict_loads(text: str):
    """json.loads that refuses NaN / Infinity (as jq and JSON.parse do)."""

    def refuse(name):
        raise ValueError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def _no_repr_strings(value, path="$"):
    if isinstance(value, dict):
        for k, v in value.items():
            _no_repr_strings(v, f"{path}.{k}")
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _no_repr_strings(v, f"{path}[{i}]")
    elif isinstance(value, str):
        assert "(" not in value or "/" in value, f"{path} looks like a repr: {value!r}"


def test_json_data_converts_and_refuses():
    @dataclass
    class Fit:
        cx: float
        rms: float

    got = json_data({
        "nan": float("nan"), "inf": np.float32(np.inf), "arr": np.array([1.0, np.nan]),
        "i": np.int64(3), "t": (1, 2), "fit": Fit(1.5, math.nan), "path": Path("a/b"),
        "time": Fraction(1, 250), "ok": True, "none": None,
    })  # fmt: skip
    assert got == {
        "nan": None, "inf": None, "arr": [1.0, None], "i": 3, "t": [1, 2],
        "fit": {"cx": 1.5, "rms": None}, "path": "a/b", "time": 0.004, "ok": True,
        "none": None,
    }  # fmt: skip
    assert strict_loads(dumps({"x": float("nan")})) == {"x": None}
    with pytest.raises(TypeError, match="not JSON data"):
        json_data({"x": object()})


def test_probe_unwrap_report_is_strict_json_without_a_focal_length(tmp_path):
    """No focal length: the orthographic model's discrepancy is unknown (NaN) -> null."""
    a = tmp_path / "a.exr"
    write_image(a, render_view(0.0).image)
    out = tmp_path / "probe.exr"
    assert main(["probe", "unwrap", str(a), "--size", "128x64", "-o", str(out)]) == 0
    text = out.with_suffix(".json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    report = strict_loads(text)
    _no_repr_strings(report)
    view = report["views"][0]
    assert view["model"] == "orthographic"
    assert isinstance(view["sphere"]["radius"], float)


def test_probe_stage_writes_strict_json(tmp_path):
    """The session stage's derived/probe/probe.json, from a simulated capture."""
    from rig.demo import capture
    from rig.session import Session
    from rig.stages import stage_merge, stage_probe

    root = tmp_path / "session"
    capture(root, on_event=None, time_scale=0.01, size=(160, 120))
    session = Session(root)
    stage_merge(session)
    result = stage_probe(session, size=(128, 64))
    text = (root / "derived" / "probe" / "probe.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    report = strict_loads(text)
    _no_repr_strings(report)
    assert len(report["sh9"]) == 9 and len(report["views"]) == 2
    assert result.outputs[-1].name == "probe.json"

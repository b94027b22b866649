"""session.json and derived/merged/*.json hold data a tool can read: no repr strings,
no NaN, exposure times as seconds with their display string, the curve as a CSV."""

from __future__ import annotations

import json
import math
import re
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from rig.session import exposure_time_json, jsonable

PROFILE = Path(__file__).resolve().parents[2] / "examples" / "profiles" / "turntable.toml"
#: what a repr looks like: ``ControllerInfo(port=...``, ``ResponseCurve(codes=array(``
REPR = re.compile(r"^[A-Z][A-Za-z0-9_]*\(.*=")


def _strings(value):
    if isinstance(value, str):
        yield value
    elif isinstance(value, dict):
        for k, v in value.items():
            yield k
            yield from _strings(v)
    elif isinstance(value, list):
        for v in value:
            yield from _strings(v)


def _strict_load(path: Path):
    """json.loads that refuses NaN / Infinity (which are not JSON)."""

    def refuse(token):
        raise AssertionError(f"{path.name} holds {token}")

    return json.loads(path.read_text(), parse_constant=refuse)


@pytest.fixture(scope="module")
def probe_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from rig.devices import connect
    from rig.session import Session, start
    from rig.stages import stage_merge

    out = tmp_path_factory.mktemp("json") / "probe"
    with connect("sim:", "sim://grbl", PROFILE, time_scale=0.0, scene_hint="probe",
                 sim_size=(96, 64)) as (camera, rig):  # fmt: skip
        spec = {"name": "probe", "policy": {"times": ["1/2000", "1/250", "1/30"]},
                "azimuths": [0.0]}  # fmt: skip
        start(out, spec, camera, rig)
    stage_merge(Session(out))
    return out


def test_session_json_is_data(probe_session: Path) -> None:
    data = _strict_load(probe_session / "session.json")
    controller = data["devices"]["rig"]["controller"]
    assert isinstance(controller, dict) and controller["firmware"]
    bad = [s for s in _strings(data) if REPR.match(s)]
    assert not bad, bad[:3]


def test_merged_json_is_data_with_the_curve_beside_it(probe_session: Path) -> None:
    from pipeline.response import load_response

    merged = probe_session / "derived" / "merged"
    records = sorted(merged.glob("*.json"))
    assert records
    for path in records:
        data = _strict_load(path)
        assert not [s for s in _strings(data) if REPR.match(s)]
        for t in data["times"]:
            assert isinstance(t["seconds"], float) and t["display"] in ("1/2000", "1/250", "1/30")
            assert math.isclose(float(Fraction(t["exact"])), t["seconds"])
        if "curve" in data:  # LDR frames: the curve as a CSV that load_response reads
            curve = load_response(merged / data["curve"]["file"])
            assert curve.method == data["curve"]["method"] and curve.channels == 3


def test_jsonable_turns_objects_into_data() -> None:
    import dataclasses

    @dataclasses.dataclass
    class Info:
        port: str
        settings: dict

    got = jsonable({"info": Info("/dev/tty", {100: 80.0}), "t": Fraction(1, 250),
                    "nan": float("nan"), "arr": np.arange(3), "x": np.float32(0.5),
                    "p": Path("a/b"), "tup": (1, 2)})  # fmt: skip
    assert got == {"info": {"port": "/dev/tty", "settings": {"100": 80.0}},
                   "t": {"seconds": 0.004, "exact": "1/250", "display": "1/250"},
                   "nan": None, "arr": [0, 1, 2], "x": 0.5, "p": "a/b", "tup": [1, 2]}  # fmt: skip
    json.dumps(got, allow_nan=False)
    with pytest.raises(TypeError):
        jsonable(object())
    assert exposure_time_json(Fraction(1, 3))["display"] == "1/3"

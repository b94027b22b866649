"""The session report: built from a real simulated probe session, checked in a browser."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.support import require_module, require_tool

PROFILE = Path(__file__).resolve().parents[2] / "examples" / "profiles" / "turntable.toml"


@pytest.fixture(scope="module")
def probe_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from rig.devices import connect
    from rig.session import start
    from rig.stages import run_stages

    out = tmp_path_factory.mktemp("report") / "probe"
    with connect(
        "sim:", "sim://grbl", PROFILE, time_scale=0.01, scene_hint="probe", sim_size=(320, 240)
    ) as (camera, rig):
        from simulators.shoot import default_camera

        lens = default_camera(camera.simulator.frame_source.scene, 320, 240)
        spec = {"name": "probe", "policy": {"times": ["1/2000", "1/250", "1/30"]}}
        start(out, spec, camera, rig)
    run_stages(
        out,
        context={
            "lens": {
                "focal_px": lens.focal_px,
                "distance_mm": lens.distance_mm,
                "sphere_radius_mm": camera.simulator.frame_source.scene.radius,
            }
        },
    )
    return out


@pytest.mark.slow
def test_report_is_self_contained(probe_session: Path) -> None:
    page = (probe_session / "derived" / "report.html").read_text()
    assert "<script" not in page
    assert "http://" not in page and "https://" not in page  # nothing to fetch in the field
    for heading in (
        "Plan against what happened",
        "Brackets",
        "Response curves",
        "Merged previews",
        "Light probe",
        "Stages",
    ):
        assert heading in page
    assert page.count("data:image/png;base64,") >= 2 * 3 + 2 + 2 + 1
    stages = json.loads((probe_session / "derived" / "stages.json").read_text())
    assert [s["name"] for s in stages] == ["merge", "probe", "previews", "viewer", "report"]


@pytest.mark.slow
@pytest.mark.browser
def test_report_in_headless_chromium(probe_session: Path, tmp_path: Path) -> None:
    chromium = require_tool("chromium", install="apt-get install chromium")
    chromedriver = require_tool("chromedriver", install="apt-get install chromium-driver")
    require_module("selenium", install="pip install selenium")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for flag in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        f"--user-data-dir={tmp_path / 'profile'}",
        "--window-size=1280,2000",
    ):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(chromedriver), options=options)
    try:
        driver.get((probe_session / "derived" / "report.html").resolve().as_uri())
        images = driver.execute_script(
            "return Array.from(document.images).map(i => [i.alt, i.complete, i.naturalWidth,"
            " i.naturalHeight, i.getBoundingClientRect().width])"
        )
        errors = [e for e in driver.get_log("browser") if e["level"] in ("SEVERE", "ERROR")]
        title = driver.title
    finally:
        driver.quit()
    assert title == "Light probe probe"  # the plan, then the session directory
    assert not errors, errors
    assert len(images) >= 10
    for alt, complete, w, h, shown in images:
        assert complete and w > 0 and h > 0, f"image {alt!r} did not decode"
        assert shown > 0, f"image {alt!r} is not visible"

"""The viewer page in a real browser: headless Chromium, WebGL2 in software (SwiftShader).

The page written by ``rig demo`` loads with no console error; every key and a drag change
the look; the address keeps the look; the framebuffer read back through the page's test
hook matches the CPU reference (:mod:`rig.viewer.reference`, made with pipeline.panorama
and pipeline.tonemap) for every operator: >= 40 dB on the background and the mirror
sphere, >= 35 dB on the diffuse sphere. Frames and screenshots are kept as artefacts
(see conftest.py).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from rig.viewer import build_viewer, default_state, load
from rig.viewer import reference as ref
from rig.viewer.state import ViewState
from tests.viewer.browser import console_errors, open_viewer, read_frame
from tests.viewer.conftest import sky_latlong, write_exr_unchecked

pytestmark = [pytest.mark.browser, pytest.mark.slow]

W, H = 320, 180
#: PSNR floors (dB) per region, the issue's figures
FLOORS = {"background": 40.0, "mirror": 40.0, "diffuse": 35.0}
REGIONS = {"background": ref.BACKGROUND, "mirror": ref.MIRROR, "diffuse": ref.MATTE}


@pytest.fixture(scope="module")
def demo_page(demo_session: Path) -> Path:
    page = demo_session / "derived" / "viewer.html"
    assert page.exists(), "rig demo did not write its viewer"
    return page


@pytest.fixture(scope="module")
def demo_env(demo_session: Path):
    return load(demo_session)


@pytest.fixture(scope="module")
def sky_page(sky_exr: Path, tmp_path_factory: pytest.TempPathFactory):
    """A harder map than the demo's: a sun 2000 times the sky, coloured walls."""
    path, env = build_viewer(sky_exr, tmp_path_factory.mktemp("sky-page") / "sky.html")
    return path, env


def _ensure(chrome, page: Path, size: tuple[int, int] = (W, H)) -> None:
    """Load ``page`` unless it is the one shown (tests share one load where they can)."""
    if chrome.current_url != page.resolve().as_uri() or not chrome.execute_script(
        "return !!(window.hdrig && hdrig.ready)"
    ):
        open_viewer(chrome, page)
        assert chrome.execute_script("return hdrig.errors") == []
    chrome.execute_script("hdrig.setSize(arguments[0], arguments[1])", *size)


def _save(path: Path, rgb: np.ndarray) -> None:
    cv2.imwrite(str(path), np.ascontiguousarray(rgb[..., ::-1]))


def _compare(chrome, env, state: ViewState, size, artefacts: Path, name: str) -> dict:
    chrome.execute_script("hdrig.set(arguments[0])", state.as_json())
    gpu = read_frame(chrome)
    assert gpu.shape == (size[1], size[0], 3)
    cpu = ref.render(env, state, *size)
    diff = np.abs(gpu.astype(np.int16) - cpu.display.astype(np.int16)).astype(np.uint8)
    _save(artefacts / f"{name}_gpu.png", gpu)
    _save(artefacts / f"{name}_cpu.png", cpu.display)
    _save(artefacts / f"{name}_diff_x10.png", np.minimum(diff.astype(np.int32) * 10, 255))
    scores = {}
    for region, code in REGIONS.items():
        mask = ref.interior(cpu.regions, code)
        assert mask.sum() > 50, f"{name}: too few {region} pixels in view"
        scores[region] = ref.psnr(gpu, cpu.display, mask)
    with (artefacts / "psnr.jsonl").open("a") as f:
        f.write(json.dumps({"case": name, "size": list(size), **scores}) + "\n")
    return scores


DEMO_CASES = {
    "linear": {"op": "linear"},
    "scurve": {"op": "scurve"},
    "retinex": {"op": "retinex"},
    "retinex-surrounds": {"op": "retinex", "surrounds": (0.0, 1.0, 3.0), "gain": 0.8},
    "reinhard": {"op": "reinhard"},
    "reinhard-sh9-fresnel": {"op": "reinhard", "irradiance": "sh9", "fresnel": True},
    "scurve-moved": {"op": "scurve", "pos": (0.4, 0.3, 2.2), "yaw": 8.0, "pitch": -6.0,
                     "mirror": (-0.3, 0.0, 0.0, 0.45), "matte": (0.5, 0.2, -0.6, 0.5),
                     "n": 2.5, "sigma": 0.3},
}  # fmt: skip


@pytest.mark.parametrize("case", list(DEMO_CASES))
def test_demo_frame_matches_the_cpu_reference(chrome, demo_page, demo_env, artefacts, case):
    _ensure(chrome, demo_page)
    state = default_state(demo_env).replace(**DEMO_CASES[case])
    scores = _compare(chrome, demo_env, state, (W, H), artefacts, f"demo_{case}")
    for region, floor in FLOORS.items():
        assert scores[region] >= floor, (case, scores)
    assert console_errors(chrome) == []


SKY_CASES = {
    "linear-bloom": ({"op": "linear", "bloom": 0.3, "threshold": 2.0, "pitch": 12.0}, (W, H)),
    "retinex-odd-size": ({"op": "retinex", "pitch": 10.0}, (333, 187)),
    # looking toward -X (the green wall) and +X (the red wall), spheres moved along
    "reinhard-bright": ({"op": "reinhard", "ev": 1.0, "yaw": 90.0, "mirror": (-2.6, 0, 3.8, 0.5),
                         "matte": (-2.6, 0, 2.6, 0.5)}, (W, H)),
    "scurve-no-bloom": ({"op": "scurve", "bloom": 0.0, "yaw": -90.0,
                         "mirror": (2.6, 0, 2.6, 0.5), "matte": (2.6, 0, 3.8, 0.5)}, (W, H)),
}  # fmt: skip


@pytest.mark.parametrize("case", list(SKY_CASES))
def test_sky_frame_matches_the_cpu_reference(chrome, sky_page, artefacts, case):
    page, env = sky_page
    settings, size = SKY_CASES[case]
    _ensure(chrome, page, size)
    state = default_state(env).replace(**settings)
    scores = _compare(chrome, env, state, size, artefacts, f"sky_{case}")
    for region, floor in FLOORS.items():
        assert scores[region] >= floor, (case, scores)


def _state(chrome) -> dict:
    return chrome.execute_script("return hdrig.state()")


def test_demo_viewer_loads_and_every_control_changes_the_look(
    chrome, demo_page, demo_env, artefacts
):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    open_viewer(chrome, demo_page)
    assert chrome.execute_script("return hdrig.errors") == []
    assert console_errors(chrome) == []
    start = _state(chrome)
    want = default_state(demo_env).as_json()
    assert start["op"] == want["op"] and abs(start["ev"] - want["ev"]) < 1e-9
    chrome.save_screenshot(str(artefacts / "demo_viewer_loaded.png"))

    canvas = chrome.find_element(By.ID, "view")
    canvas.click()

    def press(key) -> dict:
        ActionChains(chrome).send_keys(key).perform()
        return _state(chrome)

    s = press("w")
    assert s["pos"][2] < start["pos"][2]  # forward is -Z at yaw 0
    s2 = press("s")
    assert s2["pos"][2] > s["pos"][2]
    s = press("a")
    assert s["pos"][0] < s2["pos"][0]
    s2 = press("d")
    assert s2["pos"][0] > s["pos"][0]
    ev = s2["ev"]
    assert press(Keys.ARROW_UP)["ev"] == pytest.approx(ev + 1 / 3)
    assert press(Keys.ARROW_DOWN)["ev"] == pytest.approx(ev)
    thr = s2["threshold"]
    assert press(Keys.ARROW_RIGHT)["threshold"] == pytest.approx(thr + 1 / 3)
    assert press(Keys.ARROW_LEFT)["threshold"] == pytest.approx(thr)
    keys = (("b", "scurve", "S-curve (B)"), ("n", "retinex", "retinex"),
            ("v", "linear", "linear (V)"), ("m", "reinhard", "Reinhard"))  # fmt: skip
    for key, op, label in keys:
        assert press(key)["op"] == op
        chrome.execute_script("hdrig.render()")
        hud = chrome.find_element(By.ID, "hud").text
        assert label in hud, hud
        assert chrome.find_element(By.ID, "ctl-op").get_attribute("value") == op
    before = _state(chrome)
    ActionChains(chrome).click_and_hold(canvas).move_by_offset(60, 30).release().perform()
    after = _state(chrome)
    assert after["yaw"] > before["yaw"] + 1 and after["pitch"] > before["pitch"] + 0.5
    hud = chrome.find_element(By.ID, "hud").text
    assert "exposure" in hud and "bloom threshold" in hud and "frame" in hud

    # the panel drives the same state
    chrome.execute_script(
        "const el = document.getElementById('ctl-bloom'); el.value = '0.5';"
        "el.dispatchEvent(new Event('input'));"
    )
    assert _state(chrome)["bloom"] == pytest.approx(0.5)
    assert chrome.find_element(By.ID, "val-bloom").text == "0.5"
    # frame time is reported as a moving average once frames were rendered
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and chrome.execute_script("return isNaN(hdrig.frameMs())"):
        chrome.execute_script("hdrig.set({ev: hdrig.state().ev + 0.01})")
        time.sleep(0.1)
    assert chrome.execute_script("return hdrig.frameMs()") > 0
    chrome.save_screenshot(str(artefacts / "demo_viewer_after_keys.png"))
    assert console_errors(chrome) == []


def test_the_address_keeps_the_look(chrome, demo_page):
    open_viewer(chrome, demo_page)
    look = {"ev": -3.0, "op": "scurve", "yaw": 12.5, "pos": [0.1, 0.2, 2.5], "fresnel": True,
            "sigma": 0.75, "mirror": [-0.7, 0.1, 0.0, 0.4]}  # fmt: skip
    chrome.execute_script("hdrig.set(arguments[0])", look)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and "op=scurve" not in chrome.current_url:
        time.sleep(0.05)
    url = chrome.current_url
    assert "op=scurve" in url and "fresnel=1" in url
    chrome.get("about:blank")
    chrome.get(url)
    open_viewer(chrome, demo_page, url[url.index("#") :])
    s = _state(chrome)
    for key, value in look.items():
        assert s[key] == (pytest.approx(value) if not isinstance(value, str) else value), key
    # a damaged link opened afresh: the good settings are kept, the bad ones named
    chrome.get("about:blank")
    open_viewer(chrome, demo_page, "#op=nonsense&ev=abc&zzz=1&yaw=33")
    s = _state(chrome)
    assert s["yaw"] == 33 and s["op"] == "reinhard"
    from selenium.webdriver.common.by import By

    note = chrome.find_element(By.ID, "note")
    assert note.is_displayed() and "ignored link settings: op, ev, zzz" in note.text
    assert console_errors(chrome) == []


def test_sanitised_map_shows_a_visible_note(chrome, tmp_path: Path, artefacts):
    from selenium.webdriver.common.by import By

    img = sky_latlong(64)
    img[3, 3] = np.nan
    img[4, 4] = np.inf
    exr = write_exr_unchecked(tmp_path / "holes.exr", img)
    page, _env = build_viewer(exr, tmp_path / "holes.html")
    open_viewer(chrome, page)
    assert chrome.execute_script("return hdrig.errors") == []
    note = chrome.find_element(By.ID, "note")
    assert note.is_displayed() and "1 NaN texel shown black" in note.text
    frame = read_frame(chrome)
    assert frame.std() > 3  # the sanitised map renders
    chrome.save_screenshot(str(artefacts / "sanitised_note.png"))
    assert console_errors(chrome) == []


def test_benchmark_mode_prints_the_mean(chrome, sky_page):
    page, _env = sky_page
    open_viewer(chrome, page, "#bench=3&size=160x90")
    deadline = time.monotonic() + 60
    result = None
    while time.monotonic() < deadline and result is None:
        result = chrome.execute_script("return hdrig.benchResult")
        time.sleep(0.05)
    assert result and result["frames"] == 3 and result["width"] == 160 and result["mean_ms"] > 0
    logs = [e["message"] for e in chrome.get_log("browser")]
    assert any("hdrig bench:" in m for m in logs), logs
    floor = chrome.execute_script("return hdrig.bench(2, 'floor')")
    cube = chrome.execute_script("return hdrig.bench(2, 'cube')")
    assert floor["mode"] == "floor" and cube["mode"] == "cube" and cube["mean_ms"] > 0

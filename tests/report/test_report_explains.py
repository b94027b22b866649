"""The report explains itself: each complaint of the field, fixed and checked, in a browser too.

A probe session shot by ``rig capture probe --camera sim:`` (so it carries the
simulator's truth in ``SESSION/truth``) with a dark bracket (1/10000 and 1/2000 s: the
JPEGs never reach the middle code, and the sun's reflection saturates a photosite),
processed by ``rig report --process``. Screenshots of each section go to
``$HDRIG_TEST_ARTEFACTS/report`` (else a pytest temporary directory).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.support import SUBPROCESS_TIMEOUT, require_module, require_tool

ROOT = Path(__file__).resolve().parents[2]
TURNTABLE = str(ROOT / "examples" / "profiles" / "turntable.toml")


def _rig(*args: str, ok: bool = True) -> subprocess.CompletedProcess[str]:
    r = subprocess.run(
        [sys.executable, "-m", "rig.cli.main", *args], capture_output=True, text=True,
        timeout=SUBPROCESS_TIMEOUT, check=False, cwd=ROOT,
    )  # fmt: skip
    if ok:
        assert r.returncode == 0, f"rig {' '.join(args)}: {r.stderr}"
    return r


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # a directory named "session", as rig demo names its own
    out = tmp_path_factory.mktemp("explains") / "session"
    _rig("capture", "probe", str(out), "--camera", "sim:", "--motion", "sim://grbl",
         "--profile", TURNTABLE, "--times", "1/10000,1/2000", "--time-scale", "0",
         "--sim-size", "480x320")  # fmt: skip
    _rig("report", str(out), "--process")
    return out


@pytest.fixture(scope="module")
def page(session: Path) -> str:
    return (session / "derived" / "report.html").read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def failed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 'probe' whose views hold no ball (a bracket of the sky relabelled)."""
    out = tmp_path_factory.mktemp("failed") / "SKY1"
    _rig("capture", "bracket", str(out), "--camera", "sim:", "--times", "1/2000,1/250",
         "--time-scale", "0", "--sim-size", "160x120")  # fmt: skip
    info = json.loads((out / "session.json").read_text())
    info["plan"] = {"name": "probe", "policy": {"times": ["1/2000", "1/250"]}, "azimuths": [0]}
    (out / "session.json").write_text(json.dumps(info))
    r = _rig("report", str(out), "--process", ok=False)
    assert r.returncode == 2 and "the report shows what was done" in r.stderr
    return out


pytestmark = pytest.mark.slow  # every test here needs a captured, processed session


def test_title_names_the_plan_and_the_session(session, page):
    title = re.search(r"<title>(.*?)</title>", page).group(1)
    assert title == f"Light probe {session.parent.name}/session"
    assert "hdrig session session" not in page


def test_plan_and_software_read_as_words(page):
    head = page.split("<details>", 1)[0]  # the raw record is folded away below
    assert "mirror-ball views at azimuths 0, 90 degrees" in head
    assert "exposure times 1/10000, 1/2000 s" in head
    assert '{"' not in head and "&quot;" not in head
    assert re.search(r"<th>Software</th><td>hdrig [^<]*python", head)


def test_journal_detail_is_escaped_once(page):
    journal = page.split("<summary>journal</summary>", 1)[1].split("</details>", 1)[0]
    assert "&amp;quot;" not in journal and "&quot;" not in journal
    assert "run started" in journal and "complete: 4 frames" in journal


def test_exposure_times_say_why_two_values(page):
    assert not re.search(r"(\d+/\d+) \(\1\)", page)  # never "1/125 (1/125)"
    assert "where the camera's exact value differs" in page


def test_histograms_have_axes_and_clipping(page):
    assert "code value across, pixels per code up (logarithmic)" in page
    assert 'alt="histogram of az000 frame 0"' in page


def test_response_channels_are_aligned_and_explained(page, session):
    """The channels are drawn through one observed code, where the merge anchors them."""
    assert re.search(r"channels drawn through 0 at code \d+ \(the merge anchors the channels "
                     r"at code \d+, seen in each", page)  # fmt: skip
    assert "which the bracket never reached" not in page
    assert "sRGB (IEC 61966-2-1)" in page  # the truth curve, from the standard


def test_aligned_channels_agree_with_each_other_and_with_srgb(session):
    import cv2

    from pipeline.response import recover_response
    from rig.report import _srgb_inverse, aligned_response
    from rig.session import Session

    frames = Session(session).brackets()["az000"]
    stack = [cv2.imread(str(f.file(".jpg")), cv2.IMREAD_COLOR)[..., ::-1] for f in frames]
    curve = recover_response(stack, [float(f.exposure.exposure_time) for f in frames])
    logs, known, ref, spread = aligned_response(curve)
    # the pipeline anchors the channels where the data is (was: stops apart, at code 128)
    assert curve.info["anchor"] != 128 and spread < 0.5
    both = known.all(axis=1)
    codes = np.flatnonzero(both & (np.arange(len(both)) > 4))
    assert len(codes) > 10
    span = logs[codes].max(axis=1) - logs[codes].min(axis=1)
    assert np.median(span) < 0.2, np.median(span)  # aligned: one curve, three channels
    srgb = np.log2(_srgb_inverse(codes)) - np.log2(_srgb_inverse(np.array([ref])))[0]
    assert np.median(np.abs(logs[codes, 1] - srgb)) < 0.3


def test_every_probe_map_is_shown(page):
    for words in ("lat-long panorama", "cube map", "angular map", "diffuse irradiance",
                  "diffuse sphere lit by the SH9 irradiance"):  # fmt: skip
        assert f'alt="{words}' in page, words


def test_merge_and_probe_errors_against_truth(page):
    section = page.split("Against the simulator", 1)[1]
    assert "4 of 4 frames found in it" in section
    for row in ("merge az000", "merge az090", "probe (lat-long)"):
        assert re.search(rf"<td>{re.escape(row)}</td><td>median \|log2\| \d", section), row


def test_previews_have_no_magenta_sun(session):
    import cv2

    from pipeline.io import read_image
    from pipeline.tonemap import to_srgb8, tonemap

    def magenta(rgb8: np.ndarray) -> int:
        im = rgb8.astype(int)
        return int(((im[..., 0] > 200) & (im[..., 2] > 200) & (im[..., 1] < 150)).sum())

    merged, _ = read_image(session / "derived" / "merged" / "az000.exr")
    assert magenta(to_srgb8(tonemap(merged[..., :3]))) > 0  # clipped per channel: magenta
    for png in sorted((session / "derived" / "previews").glob("*.png")):
        rgb = cv2.imread(str(png), cv2.IMREAD_COLOR)[..., ::-1]
        assert magenta(rgb) == 0, png.name


def test_a_failed_stage_still_writes_the_report(failed):
    page = (failed / "derived" / "report.html").read_text()
    assert "A processing stage failed" in page and "no mirror ball found" in page
    assert "Merged previews" in page  # what does not need the probe still ran
    stages = json.loads((failed / "derived" / "stages.json").read_text())
    assert [(s["name"], bool(s["info"].get("failed"))) for s in stages] == [
        ("merge", False), ("probe", True), ("previews", False), ("report", False)]  # fmt: skip


@pytest.mark.browser
def test_the_report_in_headless_chromium(session, failed, tmp_path_factory):
    chromium = require_tool("chromium", install="apt-get install chromium")
    chromedriver = require_tool("chromedriver", install="apt-get install chromium-driver")
    require_module("selenium", install="pip install selenium")
    from selenium.webdriver.common.by import By

    from tests.viewer.browser import console_errors, launch

    root = os.environ.get("HDRIG_TEST_ARTEFACTS")
    shots = Path(root) / "report" if root else tmp_path_factory.mktemp("report-artefacts")
    shots.mkdir(parents=True, exist_ok=True)
    driver = launch(tmp_path_factory.mktemp("chrome"), chromium=chromium,
                    chromedriver=chromedriver, window=(1280, 1000))  # fmt: skip
    try:
        driver.get((session / "derived" / "report.html").resolve().as_uri())
        assert driver.title.startswith("Light probe ") and "session session" not in driver.title
        images = driver.execute_script(
            "return Array.from(document.images).map(i => [i.alt, i.complete, i.naturalWidth,"
            " i.getBoundingClientRect().width])"
        )
        for alt, complete, natural, shown in images:
            assert complete and natural > 0 and shown > 0, alt
        alts = [a for a, *_ in images]
        assert any(a.startswith("angular map") for a in alts)
        assert any(a.startswith("diffuse irradiance") for a in alts)
        assert any(a.startswith("histogram of") for a in alts)
        facts = driver.find_element(By.CSS_SELECTOR, "table.facts")
        assert "mirror-ball views" in facts.text and "{" not in facts.text
        journal = driver.find_element(By.TAG_NAME, "details")
        driver.execute_script("arguments[0].open = true", journal)
        assert "&quot;" not in journal.text
        sections = {
            "facts": "table.facts",
            "plan": "h2 + p + table",
            "journal": "table.journal",
        }
        for name, css in sections.items():
            driver.find_element(By.CSS_SELECTOR, css).screenshot(str(shots / f"{name}.png"))
        for n, fig in enumerate(driver.find_elements(By.TAG_NAME, "figure")):
            alt = fig.find_element(By.TAG_NAME, "img").get_attribute("alt")
            slug = re.sub(r"[^a-z0-9]+", "_", alt.lower())[:40]
            driver.execute_script("arguments[0].scrollIntoView()", fig)
            fig.screenshot(str(shots / f"figure_{n:02d}_{slug}.png"))
        truth = driver.find_element(By.XPATH, "//h2[starts-with(., 'Against')]/following::table")
        assert "median |log2|" in truth.text
        truth.screenshot(str(shots / "truth.png"))
        driver.set_window_size(1280, driver.execute_script("return document.body.scrollHeight"))
        driver.save_screenshot(str(shots / "report_full.png"))
        assert not console_errors(driver)
        driver.get((failed / "derived" / "report.html").resolve().as_uri())
        banner = driver.find_element(By.CSS_SELECTOR, "div.failure")
        assert banner.is_displayed() and "no mirror ball found" in banner.text
        assert "rig probe unwrap" in banner.text and "--ball X,Y,R" in banner.text
        banner.screenshot(str(shots / "failed_banner.png"))
        driver.save_screenshot(str(shots / "failed_report.png"))
        assert not console_errors(driver)
    finally:
        driver.quit()
    assert (shots / "report_full.png").stat().st_size > 10_000


def test_a_jpeg_merge_of_a_dark_bracket_keeps_its_colour(session):
    from pipeline.io import read_codes
    from pipeline.merge import merge
    from rig.session import Session
    from rig.truth import SimTruth

    frames = Session(session).brackets()["az000"]
    codes = [read_codes(f.file(".jpg"))[0] for f in frames]
    result = merge(codes, [float(f.exposure.exposure_time) for f in frames], response="auto")
    truth = SimTruth(session / "truth").render_of(frames)
    ok = (result.confidence > 0) & (truth.min(axis=-1) > 0)
    ratio = np.median(result.radiance[ok] / truth[ok], axis=0)
    cast = np.abs(np.log2(ratio / ratio[1]))
    assert cast.max() < 0.25, f"colour cast {cast} stops (R, G, B against G)"

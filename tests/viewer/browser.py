"""Headless Chromium with software WebGL2 (SwiftShader), for the viewer tests and bench.

Chromium runs with ``--headless=new --use-angle=swiftshader --enable-unsafe-swiftshader``
(WebGL2 and float framebuffers on the CPU, no GPU needed), no sandbox, a fresh profile
directory and every background network service off (the test machines have no network).
"""

from __future__ import annotations

import base64
import time
from pathlib import Path
from typing import Any

import numpy as np

CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
FLAGS = (
    "--headless=new",
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-quic",
    "--no-first-run",
)


def launch(profile: Path, *, chromium: str = CHROMIUM, chromedriver: str = CHROMEDRIVER,
           window: tuple[int, int] = (1024, 700)) -> Any:  # fmt: skip
    """A selenium Chrome driver on a new empty profile, browser console logs captured."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for flag in (*FLAGS, f"--user-data-dir={profile}", f"--window-size={window[0]},{window[1]}"):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(chromedriver), options=options)
    driver.set_script_timeout(600)
    return driver


def open_viewer(driver: Any, page: Path, fragment: str = "", timeout: float = 60.0) -> None:
    """Load a viewer page and wait until its script is ready (or has failed)."""
    driver.get(Path(page).resolve().as_uri() + fragment)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if driver.execute_script("return !!(window.hdrig && (hdrig.ready || hdrig.errors.length))"):
            return
        time.sleep(0.05)
    raise TimeoutError(f"{page} did not get ready in {timeout} s")


def read_frame(driver: Any) -> np.ndarray:
    """The page's framebuffer through its test hook: ``(H, W, 3)`` uint8, row 0 at the top."""
    r = driver.execute_script("return hdrig.read()")
    data = np.frombuffer(base64.b64decode(r["data"]), np.uint8)
    return data.reshape(r["height"], r["width"], 4)[..., :3].copy()


def console_errors(driver: Any) -> list[dict]:
    """Browser console entries at level SEVERE or ERROR since the last call."""
    return [e for e in driver.get_log("browser") if e["level"] in ("SEVERE", "ERROR")]

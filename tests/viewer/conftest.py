"""Fixtures of the viewer tests: a synthetic sky written here, the demo session, Chromium.

Screenshots and read-back frames go to ``$HDRIG_TEST_ARTEFACTS/viewer`` when that
variable is set (CI collects it), else to a pytest temporary directory (its path is
printed by ``pytest -rA`` in the test's output).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from tests.support import require_module, require_tool


def sky_latlong(width: int = 128, sun: float = 2000.0) -> np.ndarray:
    """A lat-long sky written from the docs/design.md convention alone (not the pipeline's code).

    u = 0.5 + atan2(x, -z) / (2 pi), v = acos(y) / pi. Blue above the horizon, brighter
    toward it; a brown ground; a red wall toward +X and a green one toward -X near the
    horizon; a sun 30 degrees up toward -Z (the view's direction at yaw 0).
    """
    h = width // 2
    u = (np.arange(width) + 0.5) / width
    v = (np.arange(h) + 0.5) / h
    phi = (u - 0.5) * 2 * math.pi
    theta = v * math.pi
    x = np.sin(theta)[:, None] * np.sin(phi)[None, :]
    y = np.repeat(np.cos(theta)[:, None], width, axis=1)
    z = -np.sin(theta)[:, None] * np.cos(phi)[None, :]
    img = np.zeros((h, width, 3), np.float32)
    up = y > 0
    img[up] = np.array([0.3, 0.5, 1.0]) * (0.5 + 1.5 * (1 - y[up]))[:, None]
    img[~up] = np.array([0.35, 0.25, 0.15])
    img[(x > 0.8) & (np.abs(y) < 0.3)] = (1.5, 0.1, 0.1)
    img[(x < -0.8) & (np.abs(y) < 0.3)] = (0.1, 1.2, 0.1)
    s = np.array([0.0, math.sin(math.radians(30)), -math.cos(math.radians(30))])
    near = (x * s[0] + y * s[1] + z * s[2]) > math.cos(math.radians(4))
    img[near] = sun
    return img


def write_exr_unchecked(path: Path, image: np.ndarray) -> Path:
    """Write float RGB as EXR through OpenImageIO directly: NaN and Inf included (a
    damaged file; ``pipeline.io.write_image`` rightly refuses to write one)."""
    import OpenImageIO as oiio  # noqa: N813

    h, w = image.shape[:2]
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(w, h, 3, "float"))
    out.write_image(np.ascontiguousarray(image, np.float32))
    out.close()
    return path


@pytest.fixture(scope="session")
def sky_exr(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 128 x 64 lat-long EXR of :func:`sky_latlong`."""
    from pipeline.io import write_image

    path = tmp_path_factory.mktemp("sky") / "sky.exr"
    write_image(path, sky_latlong())
    return path


@pytest.fixture(scope="session")
def artefacts(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Where screenshots and frames are kept (see the module notes)."""
    root = os.environ.get("HDRIG_TEST_ARTEFACTS")
    out = Path(root) / "viewer" if root else tmp_path_factory.mktemp("viewer-artefacts")
    out.mkdir(parents=True, exist_ok=True)
    return out


@pytest.fixture(scope="session")
def demo_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``rig demo`` at 160 x 120, no simulated delays: a probe session with its viewer."""
    from rig import demo

    out = tmp_path_factory.mktemp("demo") / "demo"
    result = demo.run(out, time_scale=0.0, size=(160, 120))
    return result.session


@pytest.fixture(scope="module")
def chrome(tmp_path_factory: pytest.TempPathFactory):
    """One headless Chromium (SwiftShader WebGL2) for the tests of a module."""
    chromium = require_tool("chromium", install="apt-get install chromium")
    chromedriver = require_tool("chromedriver", install="apt-get install chromium-driver")
    require_module("selenium", install="pip install selenium")
    from tests.viewer.browser import launch

    driver = launch(tmp_path_factory.mktemp("chrome-profile"), chromium=chromium,
                    chromedriver=chromedriver)  # fmt: skip
    try:
        yield driver
    finally:
        driver.quit()

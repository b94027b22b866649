import json

import numpy as np
import pytest

from pipeline.io import write_image
from pipeline.lightfield import (
    LightFieldError,
    StanfordNameError,
    is_stanford_folder,
    load_stanford,
    open_lightfield,
    parse_stanford_name,
)


@pytest.mark.parametrize(
    ("name", "row", "col", "y", "x"),
    [
        ("out_00_00_-859.738525_1022.898743_.png", 0, 0, -859.738525, 1022.898743),
        ("out_00_00_-859.738525_1022.898743.png", 0, 0, -859.738525, 1022.898743),
        ("out_16_03_-381.4_-22.75_.png", 16, 3, -381.4, -22.75),
        ("out_3_12_12_-7.png", 3, 12, 12.0, -7.0),
        ("out_01_02_+0.5_-.25_.PNG", 1, 2, 0.5, -0.25),
        ("out_10_11_1e-3_-2.5E+2.jpg", 10, 11, 1e-3, -250.0),
        ("/some/dir/out_05_07_-0.000000_0.000000_.png", 5, 7, 0.0, 0.0),
    ],
)
def test_parse_both_variants(name, row, col, y, x):
    parsed = parse_stanford_name(name)
    assert (parsed.row, parsed.col) == (row, col)
    assert parsed.y == pytest.approx(y, abs=1e-12)
    assert parsed.x == pytest.approx(x, abs=1e-12)


@pytest.mark.parametrize(
    "name",
    [
        "out_00_00_1.0.png",  # one coordinate
        "out_00_00_1.0_2.0__.png",  # two trailing underscores
        "out_-1_00_1.0_2.0.png",  # negative grid index
        "out_00_00_1.0_2.0.txt",
        "img_00_00_1.0_2.0.png",
        "out_00_00_1..0_2.0.png",
        "out_00_00_--1_2.png",
        "xout_00_00_1_2.png",
        "out_00_00_1_2.png.bak",
    ],
)
def test_parse_rejects(name):
    with pytest.raises(StanfordNameError, match="not a Stanford"):
        parse_stanford_name(name)


def _write_folder(tmp_path, n=3, h=8, w=10, trailing=True, x0=100.0, step=-2.5, y0=-50.0):
    """A small Stanford folder: x decreases along the column index (as in the archive)."""
    rng = np.random.default_rng(0)
    codes = {}
    for r in range(n):
        for c in range(n):
            img = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
            codes[(r, c)] = img
            x, y = x0 + step * c, y0 + 1.5 * r
            end = "_" if trailing else ""
            write_image(tmp_path / f"out_{r:02d}_{c:02d}_{y:.6f}_{x:.6f}{end}.png", img)
    (tmp_path / "README.txt").write_text("not a view")
    return codes


@pytest.mark.parametrize("trailing", [True, False])
def test_load_folder_positions_and_linearisation(tmp_path, trailing):
    codes = _write_folder(tmp_path, trailing=trailing)
    assert is_stanford_folder(tmp_path)
    table = np.linspace(0.0, 2.0, 256)
    lf = load_stanford(tmp_path, response=table)
    assert lf.views.shape == (3, 3, 8, 10, 3)
    assert lf.views.dtype == np.float32
    np.testing.assert_allclose(lf.views[1, 2], table[codes[(1, 2)]], rtol=1e-6)
    # u increases with the column (x decreased), v with the row (y increased)
    assert np.all(np.diff(lf.positions[..., 0], axis=1) == pytest.approx(2.5))
    assert np.all(np.diff(lf.positions[..., 1], axis=0) == pytest.approx(1.5))
    assert lf.meta["u_from_x_sign"] == -1 and lf.meta["v_from_y_sign"] == 1
    assert lf.units == "px"
    assert len(lf.meta["files"]) == 9


def test_open_lightfield_detects_stanford(tmp_path):
    _write_folder(tmp_path, n=2)
    lf = open_lightfield(tmp_path, response="linear")
    assert lf.grid_shape == (2, 2)
    assert lf.views.max() <= 1.0


def test_missing_view_is_named(tmp_path):
    _write_folder(tmp_path)
    victim = next(tmp_path.glob("out_01_01_*"))
    victim.unlink()
    with pytest.raises(LightFieldError, match=r"misses 1 view.*\(1, 1\)"):
        load_stanford(tmp_path)


def test_duplicate_cell(tmp_path):
    _write_folder(tmp_path, n=2)
    write_image(tmp_path / "out_00_00_9.0_9.0.png", np.zeros((8, 10, 3), np.uint8))
    with pytest.raises(LightFieldError, match="two files for grid cell row 0, col 0"):
        load_stanford(tmp_path)


def test_size_mismatch(tmp_path):
    _write_folder(tmp_path, n=2)
    write_image(tmp_path / "out_01_01_0.0_0.0_.png", np.zeros((9, 10, 3), np.uint8))
    for old in tmp_path.glob("out_01_01_*"):
        if old.name != "out_01_01_0.0_0.0_.png":
            old.unlink()
    with pytest.raises(LightFieldError, match="differs from the first view"):
        load_stanford(tmp_path)


def test_corrupt_file(tmp_path):
    _write_folder(tmp_path, n=2)
    target = next(tmp_path.glob("out_00_01_*"))
    target.write_bytes(b"\x89PNG garbage")
    with pytest.raises(LightFieldError, match="cannot read view"):
        load_stanford(tmp_path)


def test_empty_and_not_a_folder(tmp_path):
    with pytest.raises(LightFieldError, match="no Stanford view files"):
        load_stanford(tmp_path)
    with pytest.raises(LightFieldError, match="not a directory"):
        load_stanford(tmp_path / "nope")


def test_session_directory_is_refused_with_a_hint(tmp_path):
    (tmp_path / "session.json").write_text(json.dumps({"plan": "grid"}))
    with pytest.raises(LightFieldError, match="capture session"):
        open_lightfield(tmp_path)


def test_hdr_exr_views_load_as_linear_radiance(tmp_path):
    rng = np.random.default_rng(4)
    truth = {}
    for r in range(2):
        for c in range(2):
            img = (rng.random((6, 7, 3)) * 10.0 ** rng.uniform(-3, 5)).astype(np.float32)
            truth[(r, c)] = img
            write_image(tmp_path / f"out_{r:02d}_{c:02d}_{1.5 * r:.3f}_{-2.0 * c:.3f}_.exr", img)
    lf = load_stanford(tmp_path, response="srgb")  # the response is for integer files only
    for (r, c), img in truth.items():
        np.testing.assert_array_equal(lf.views[r, c], img)

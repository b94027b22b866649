"""``rig tonemap`` end to end: real files in, real files out."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.io import read_codes, write_image
from rig.cli.main import main
from rig.cli.tonemap import parse_params


@pytest.fixture
def hdr_file(tmp_path):
    rng = np.random.default_rng(0)
    img = np.exp(rng.normal(0, 3, (48, 80, 3))).astype(np.float32)
    path = tmp_path / "in.exr"
    write_image(path, img)
    return path, img


@pytest.fixture
def nan_exr(tmp_path):
    """An EXR holding NaN and Inf samples (our writer refuses them; other tools do not)."""
    import OpenImageIO as oiio  # noqa: N813 (the name OpenImageIO documents)

    img = np.full((16, 24, 3), 0.5, np.float32)
    img[3, 3] = np.nan
    img[4, 4, 1] = np.inf
    path = tmp_path / "bad.exr"
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(24, 16, 3, "float"))
    out.write_image(img)
    out.close()
    return path


def test_nan_and_inf_in_the_file_do_not_reach_the_png(nan_exr, tmp_path):
    out = tmp_path / "out.png"
    assert main(["tonemap", str(nan_exr), "-o", str(out), "--op", "reinhard-local"]) == 0
    codes, _ = read_codes(out)
    assert codes[3, 3].max() == 0  # NaN shows black
    assert codes[4, 4, 1] == 255  # +Inf shows white
    assert codes[8, 12].min() > 0


def test_tonemap_writes_an_8bit_png(hdr_file, tmp_path, capsys):
    path, _ = hdr_file
    out = tmp_path / "out.png"
    rc = main(["tonemap", str(path), "-o", str(out), "--op", "durand", "-p", "target_contrast=8"])
    assert rc == 0
    codes, _ = read_codes(out)
    assert codes.dtype == np.uint8 and codes.shape == (48, 80, 3)
    assert 20 < codes.mean() < 235
    assert "wrote" in capsys.readouterr().out


def test_same_pixels_as_the_library(hdr_file, tmp_path):
    from pipeline.io import read_image
    from pipeline.tonemap import to_srgb8, tonemap

    path, _ = hdr_file
    out = tmp_path / "out.png"
    assert main(["tonemap", str(path), "-o", str(out), "--op", "log", "-p", "contrast=1e3"]) == 0
    image, _ = read_image(path)
    expected = to_srgb8(tonemap(image, "log", contrast=1e3))
    np.testing.assert_array_equal(read_codes(out)[0], expected)


def test_contact_sheet(hdr_file, tmp_path):
    path, _ = hdr_file
    sheet = tmp_path / "sheet.png"
    out = tmp_path / "o.png"
    assert (
        main(["tonemap", str(path), "--sheet", str(sheet), "-o", str(out), "--thumb-width", "64"])
        == 0
    )
    codes, _ = read_codes(sheet)
    from pipeline.tonemap.sheet import SHEET_VARIANTS

    rows = len(SHEET_VARIANTS) // 3
    assert codes.shape[1] == 3 * 64 and codes.shape[0] == rows * (38 + 22)
    assert out.exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--op", "nope"], "unknown operator 'nope'"),
        (["-p", "key"], "NAME=VALUE"),
        (["-p", "bogus=1"], "takes key"),
        (["-p", "key=abc"], "expected a value of type float"),
        (["-p", "key=-1"], "key must be a finite number > 0"),
    ],
)
def test_bad_options_are_one_line_errors(hdr_file, tmp_path, capsys, args, message):
    path, _ = hdr_file
    out = tmp_path / "x.png"
    assert main(["tonemap", str(path), "-o", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert message in err.replace("\n", " ") and "Traceback" not in err
    assert not out.exists()


def test_missing_input_and_nothing_to_write(tmp_path, capsys):
    assert main(["tonemap", str(tmp_path / "missing.exr"), "-o", str(tmp_path / "x.png")]) == 2
    assert "missing.exr" in capsys.readouterr().err
    assert main(["tonemap", str(tmp_path / "missing.exr")]) == 2
    assert "nothing to write" in capsys.readouterr().err


def test_list_operators(capsys):
    assert main(["tonemap", "--list"]) == 0
    out = capsys.readouterr().out
    for name in ("linear", "durand", "mertens", "target_contrast"):
        assert name in out


def test_parse_params_types():
    p = parse_params("retinex", ["surrounds=10,20", "mode=channels", "reference-size=none"])
    assert p == {"surrounds": (10.0, 20.0), "mode": "channels", "reference_size": None}
    assert parse_params("photoreceptor", ["normalize=yes", "sigma=2"]) == {
        "normalize": True,
        "sigma": 2.0,
    }
    assert parse_params("reinhard-local", ["num_scales=6"]) == {"num_scales": 6}

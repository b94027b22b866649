import json

import numpy as np
import pytest

from pipeline.io import read_image, write_image
from rig.cli.main import main
from tests.lightfield.synthetic import plane_lightfield


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """A 5 x 5 Stanford-layout folder (16-bit PNG, linear response) of one textured plane."""
    root = tmp_path_factory.mktemp("stanford")
    views, pos, _ = plane_lightfield(5, 48, 64, alpha_true=0.8, seed=2)
    views = views / views.max()
    for r in range(5):
        for c in range(5):
            u, v = pos[r, c]
            # Stanford names hold (y, x) with x decreasing along the column index
            name = f"out_{r:02d}_{c:02d}_{v:.6f}_{-u:.6f}_.png"
            write_image(root / name, views[r, c], bits=16)
    return root, views


def test_refocus_writes_exr_with_confidence_and_sidecar(folder, tmp_path, capsys):
    root, views = folder
    out = tmp_path / "focus.exr"
    rc = main(
        [
            "lightfield",
            "refocus",
            str(root),
            "--alpha",
            "0.8",
            "--response",
            "linear",
            "-o",
            str(out),
        ]
    )
    assert rc == 0
    image, meta = read_image(out)
    assert image.shape == (48, 64, 4) and meta.channels[-1] == "confidence"
    # in focus it is the centre view
    centre = views[2, 2]
    err = np.abs(image[8:-8, 8:-8, :3] - centre[8:-8, 8:-8]).max()
    assert err < 1e-2 * centre.max()
    info = json.loads(out.with_suffix(".json").read_text())
    assert info["method"] == "shift-add" and info["views"] == 25
    assert "shift-add" in capsys.readouterr().out


def test_refocus_aperture_and_depth_with_geometry(folder, tmp_path):
    root, _ = folder
    out = tmp_path / "a.exr"
    assert (
        main(
            [
                "lightfield",
                "refocus",
                str(root),
                "--alpha",
                "0.8",
                "--aperture",
                "1",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    assert json.loads(out.with_suffix(".json").read_text())["views"] == 5
    out2 = tmp_path / "d.exr"
    args = ["lightfield", "refocus", str(root), "--depth", "1250", "--units", "mm"]
    args += ["--focal-length-mm", "10", "--pixel-pitch-mm", "0.01", "-o", str(out2)]
    assert main(args) == 0
    info = json.loads(out2.with_suffix(".json").read_text())
    assert info["alpha"] == pytest.approx(1000 / 1250) and info["depth_mm"] == pytest.approx(1250)


def test_stack_and_depth(folder, tmp_path):
    root, _ = folder
    out = tmp_path / "stack"
    rc = main(
        [
            "lightfield",
            "stack",
            str(root),
            "--depths",
            "8",
            "--alpha-min",
            "0",
            "--alpha-max",
            "1.6",
            "-o",
            str(out),
        ]
    )
    assert rc == 0
    info = json.loads((out / "stack.json").read_text())
    assert info["method"] == "shift-add" and len(info["files"]) == 8
    assert info["method_reason"] == "auto: shift-add (a small job, no timing needed)"
    np.testing.assert_allclose(info["alphas"], np.linspace(0, 1.6, 8))
    assert all((out / f).exists() for f in info["files"])
    depth = tmp_path / "depth.exr"
    aif = tmp_path / "aif.exr"
    rc = main(
        [
            "lightfield",
            "depth",
            str(root),
            "--depths",
            "9",
            "-o",
            str(depth),
            "--all-in-focus",
            str(aif),
        ]
    )
    assert rc == 0
    values, _ = read_image(depth)
    side = json.loads(depth.with_suffix(".json").read_text())
    assert side["quantity"] == "alpha"
    alpha = values[..., 0]
    conf = values[..., 1]
    good = conf[10:-10, 10:-10] > 0.1
    assert good.mean() > 0.5
    assert np.median(np.abs(alpha[10:-10, 10:-10][good] - 0.8)) < 0.1
    assert aif.exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["refocus", "{root}", "--alpha", "1", "--depth", "5", "-o", "{out}"],
            "exactly one of --alpha",
        ),
        (["refocus", "{root}", "--depth", "500", "-o", "{out}"], "geometry"),
        (
            ["refocus", "{root}", "--alpha", "1", "--focal-length-mm", "50", "-o", "{out}"],
            "both --focal",
        ),
        (["refocus", "{missing}", "--alpha", "1", "-o", "{out}"], "no such file"),
        (
            ["refocus", "{root}", "--alpha", "1", "--response", "gamma22", "-o", "{out}"],
            "--response",
        ),
        (
            ["refocus", "{root}", "--alpha", "1", "--aperture", "-1", "-o", "{out}"],
            "must be >= 0",
        ),
        (
            ["refocus", "{root}", "--alpha", "1", "--method", "bilinear", "-o", "{out}"],
            "unknown refocus",
        ),
        (["stack", "{root}", "--depths", "0", "-o", "{out}"], "--depths"),
        (["stack", "{root}", "--alpha-min", "0", "-o", "{out}"], "both --alpha-min"),
        (["depth", "{root}", "--depths", "2", "-o", "{out}"], ">= 3 for depth"),
    ],
)
def test_errors_are_one_clean_line(folder, tmp_path, capsys, args, message):
    root, _ = folder
    subs = {"root": str(root), "out": str(tmp_path / "x.exr"), "missing": str(tmp_path / "nope")}
    rc = main(["lightfield", *[a.format(**subs) for a in args]])
    err = " ".join(capsys.readouterr().err.split())  # rich wraps long lines
    assert rc == 2
    assert message in err
    assert "Traceback" not in err
    assert not (tmp_path / "x.exr").exists()


def test_broken_session_directory_is_one_clean_error(tmp_path, capsys):
    (tmp_path / "session.json").write_text("{}")
    rc = main(
        ["lightfield", "refocus", str(tmp_path), "--alpha", "1", "-o", str(tmp_path / "o.exr")]
    )
    assert rc == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "session.json" in err and "Traceback" not in err
    assert not (tmp_path / "o.exr").exists()

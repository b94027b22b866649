"""``rig merge`` and ``rig response``: HDR merging of a folder of bracketed photos.

Inputs are image paths today. ``_bracket_inputs`` is the one place that turns the
command-line arguments into (frame path, exposure time) pairs, so a capture-session
directory (frames plus exposures from its journal) plugs in there as another resolver.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from rig.cli.outputs import (
    check_display_output,
    check_hdr_output,
    check_writable_dir,
    tone_mapped,
)
from rig.errors import ConfigError, DataError


def _merge_session(
    session_dir: Path,
    output: Path,
    *,
    weights: str,
    align: str,
    deghost: str,
    half: bool,
    confidence: bool,
    as_json: bool = False,
    preview: Path | None = None,
) -> None:
    """Merge every bracket of a capture session; exposures come from its journal.

    One position writes ``output``; several write ``output`` with ``_<position>``
    before its suffix (``probe.exr`` -> ``probe_az000.exr``, ``probe_az090.exr``).
    """
    from pipeline.io import write_image
    from rig.exposure import format_time
    from rig.session import Session
    from rig.stages import merge_bracket, verify_frames

    session = Session(session_dir)
    verify_frames(session)
    brackets = session.brackets()
    if not brackets:
        raise ConfigError(f"{session_dir} holds no saved frames yet; run `rig resume` first")
    for position, frames in brackets.items():
        result = merge_bracket(frames, weights=weights, align=align, deghost=deghost)
        path = output if len(brackets) == 1 else output.with_name(
            f"{output.stem}_{position}{output.suffix}")  # fmt: skip
        exr = path.suffix.lower() in (".exr", ".tif", ".tiff")
        write_image(path, result.radiance, half=half,
                    confidence=result.confidence if confidence and exr else None)  # fmt: skip
        if preview is not None:
            shown = preview if len(brackets) == 1 else preview.with_name(
                f"{preview.stem}_{position}{preview.suffix}")  # fmt: skip
            write_image(shown, tone_mapped(result.radiance))
        times = ", ".join(format_time(f.exposure.exposure_time) for f in frames)
        if result.info.get("response_fallback"):
            typer.echo(f"warning: {position}: response: {result.info['response_fallback']}",
                       err=True)  # fmt: skip
        if as_json:
            _echo_json({"position": position, "output": str(path), "frames": len(frames),
                        "times": [str(f.exposure.exposure_time) for f in frames],
                        **_result_json(result)})  # fmt: skip
        else:
            typer.echo(f"{position}: merged {len(frames)} frames ({times} s) -> {path}")


def _echo_json(doc: dict) -> None:
    import json

    typer.echo(json.dumps(doc, default=str))


def _result_json(result) -> dict:
    """What ``--json`` says of a merge: method, colour space, size, flags, shifts."""
    from pipeline.merge import FLAG_NAMES

    h, w = result.radiance.shape[:2]
    return {
        "response": result.info.get("response"),
        "colour_space": result.info.get("colour_space"),
        "width": int(w),
        "height": int(h),
        "flagged": {name: int(result.count(bit)) for bit, name in FLAG_NAMES.items()},
        "shifts": [[float(dy), float(dx)] for dy, dx in result.shifts],
        "motion_found": bool(result.info.get("motion_found")),
    }


def _bracket_inputs(
    images: list[Path], times: str | None
) -> tuple[list[Path], list[float], list[Any]]:
    """Frame paths, exposure times (EXIF, list file or --times) and what was read.

    Nothing is decoded twice: LDR and float frames give their metadata from the file
    header (``pipeline.io.read_meta``); raw frames are read once here and returned
    (the third list holds an ``ImageMeta`` or a ``RawFrame`` per frame).
    """
    from pipeline.io import read_meta, read_raw, resolve_times
    from pipeline.io.raw import is_raw

    if not images:
        raise ConfigError("no images given")
    for p in images:
        if p.is_dir():
            raise ConfigError(
                f"{p} is a directory but not a capture session (no session.json): pass a "
                "session alone, or the frame files (and --times)"
            )
        if not p.is_file():
            raise ConfigError(f"{p}: no such file")
    read = [read_raw(p) if is_raw(p) else read_meta(p) for p in images]
    exif = [r.exposure_time for r in read]
    return images, resolve_times(images, times, exif), read


def _decode_all(paths: list[Path], metas: list[Any]) -> list[Any]:
    """Every frame's samples, decoded once, two at a time where there are two cores.

    Integer files give their code values (uint8 / uint16), float files linear values.
    """
    import os
    from concurrent.futures import ThreadPoolExecutor

    from pipeline.io import read_codes, read_image

    def one(item):
        path, meta = item
        return read_image(path)[0] if meta.is_float else read_codes(path)[0]

    workers = max(1, min(len(paths), os.cpu_count() or 1))
    if workers == 1:
        return [one(item) for item in zip(paths, metas, strict=True)]
    with ThreadPoolExecutor(workers) as pool:  # the decoders release the GIL
        return list(pool.map(one, zip(paths, metas, strict=True)))


def _load_ldr(paths: list[Path]):
    from pipeline.io import read_codes, read_image

    frames, metas = [], []
    for p in paths:
        try:
            codes, meta = read_codes(p)
        except DataError:
            codes, meta = read_image(p)
        frames.append(codes)
        metas.append(meta)
    return frames, metas


#: ``--sampling`` of ``rig merge`` and ``rig response``
_Sampling = Annotated[
    str,
    typer.Option(
        "--sampling",
        help="Response samples: 'histogram' (quantiles of each frame, Grossberg & Nayar "
        "2003: not bent by shake or moving objects) or 'pixels' (pixel locations).",
    ),
]


def _check_sampling(sampling: str) -> None:
    if sampling not in ("pixels", "histogram"):
        raise ConfigError(f"--sampling {sampling!r}: expected 'pixels' or 'histogram'")


def merge_command(
    images: Annotated[
        list[Path],
        typer.Argument(help="Bracketed frames (JPEG/PNG/TIFF or raw), or one capture session."),
    ],
    output: Annotated[
        Path,
        typer.Option("-o", "--output", help="Output HDR image: .exr, .hdr or .tif (float)."),
    ],
    times: Annotated[
        str | None,
        typer.Option("--times", help="Exposure list file, or times like '1/250,1/60,1/15'."),
    ] = None,
    response: Annotated[
        str, typer.Option("--response", help="Response CSV, 'auto' (recover) or 'linear'.")
    ] = "auto",
    sampling: _Sampling = "histogram",
    weights: Annotated[str, typer.Option("--weights", help="'noise' or 'hat'.")] = "noise",
    align: Annotated[str, typer.Option("--align", help="'auto' or 'off'.")] = "auto",
    deghost: Annotated[str, typer.Option("--deghost", help="'auto' or 'off'.")] = "auto",
    half: Annotated[bool, typer.Option("--half/--float", help="EXR sample type.")] = False,
    confidence: Annotated[
        bool, typer.Option("--confidence/--no-confidence", help="Add a confidence channel.")
    ] = True,
    ghost_mask: Annotated[
        Path | None, typer.Option("--ghost-mask", help="Also write the ghost mask (PNG).")
    ] = None,
    as_json: Annotated[
        bool,
        typer.Option("--json", help="Print the result as JSON (one line per output) on stdout."),
    ] = False,
    preview: Annotated[
        Path | None,
        typer.Option("--preview", help="Also write a tone-mapped preview (PNG or JPEG)."),
    ] = None,
) -> None:
    """Merge a bracket into one HDR image.

    Example: rig merge IMG_0001.JPG IMG_0002.JPG IMG_0003.JPG -o merged.exr (or: rig merge
    SHOOT1 -o SHOOT1.exr, a capture session: exposures from its journal)
    """
    _check_sampling(sampling)
    check_hdr_output(output, "-o", preview="--preview")
    check_writable_dir(output, "-o")
    if preview is not None:
        check_display_output(preview, "--preview")
        check_writable_dir(preview, "--preview")
    if ghost_mask is not None:
        check_writable_dir(ghost_mask, "--ghost-mask")
    import numpy as np

    from pipeline.io import ImageMeta, write_image
    from pipeline.io.raw import is_raw
    from pipeline.merge import FLAG_NAMES, merge, merge_raw
    from pipeline.response import load_response

    if len(images) == 1 and (images[0] / "session.json").is_file():
        _merge_session(images[0], output, weights=weights, align=align, deghost=deghost,
                       half=half, confidence=confidence, as_json=as_json,
                       preview=preview)  # fmt: skip
        return
    paths, t, read = _bracket_inputs(list(images), times)
    raw_flags = {is_raw(p) for p in paths}
    if len(raw_flags) != 1:
        raise ConfigError("mix of raw and non-raw frames: merge one kind at a time")
    if raw_flags == {True}:
        result = merge_raw(read, t, weights=weights, align=align, deghost=deghost)
        meta = ImageMeta(make=read[0].make, model=read[0].model, iso=read[0].iso,
                         f_number=read[0].f_number,
                         chromaticities=result.info.get("chromaticities"))  # fmt: skip
    else:
        if len({m.is_float for m in read}) != 1:
            raise ConfigError("mix of float (HDR) and integer frames: merge one kind at a time")
        frames = _decode_all(paths, read)
        curve = response if response in ("auto", "linear") else load_response(response)
        if curve == "auto" and not read[0].is_float and sampling != "histogram":
            from pipeline.response import recover_response

            # Pixel samples need no full resolution: a 2x decimated copy is enough.
            curve = recover_response([f[::2, ::2] for f in frames], t, sampling=sampling)
        result = merge(frames, t, response=curve, weights=weights, align=align,
                       deghost=deghost)  # fmt: skip
        del frames
        m0 = read[0]
        meta = ImageMeta(make=m0.make, model=m0.model, iso=m0.iso, f_number=m0.f_number)
    if not np.isfinite(result.radiance).all():  # defensive: the merge guarantees this
        raise DataError("merge produced non-finite values")
    # Everything is computed and checked first; each file goes to a temporary name and
    # is renamed into place complete (write_image).
    shown = tone_mapped(result.radiance) if preview is not None else None
    write_image(output, result.radiance, meta=meta, half=half,
                confidence=result.confidence if confidence and output.suffix.lower() in (
                    ".exr", ".tif", ".tiff") else None)  # fmt: skip
    if ghost_mask is not None:
        write_image(ghost_mask, result.ghost_mask)
    if shown is not None:
        write_image(preview, shown)
    if result.info.get("response_fallback"):
        typer.echo(f"warning: response: {result.info['response_fallback']}", err=True)
    if as_json:
        _echo_json({"output": str(output), "frames": len(paths), "times": [float(x) for x in t],
                    "weights": weights, **_result_json(result)})  # fmt: skip
        return
    counts = ", ".join(f"{name} {result.count(bit)}" for bit, name in FLAG_NAMES.items())
    moved = [f"{dy:+.2f},{dx:+.2f}" for dy, dx in result.shifts if (dy, dx) != (0.0, 0.0)]
    space = {"rec709": ", Rec. 709 primaries", "camera": ", camera RGB primaries"}.get(
        result.info.get("colour_space", ""), ""
    )
    typer.echo(
        f"merged {len(paths)} frames ({result.info.get('response')}, {weights} weights{space}) "
        f"-> {output}  [{result.radiance.shape[1]}x{result.radiance.shape[0]}]"
    )
    typer.echo(f"flagged pixels: {counts}")
    typer.echo(
        "alignment: " + (f"applied ({'; '.join(moved)})" if moved else "no shift detected")
        + "; motion: " + ("found" if result.info.get("motion_found") else "none")
    )  # fmt: skip
    if preview is not None:
        typer.echo(f"preview (tone-mapped, reinhard-global) -> {preview}")


def response_command(
    images: Annotated[list[Path], typer.Argument(help="Bracketed 8/16-bit frames.")],
    output: Annotated[Path, typer.Option("-o", "--output", help="Response CSV to write.")],
    times: Annotated[
        str | None,
        typer.Option("--times", help="Exposure list file, or times like '1/250,1/60,1/15'."),
    ] = None,
    method: Annotated[
        str, typer.Option("--method", help="auto, debevec1997, robertson2003, mitsunaga1999.")
    ] = "auto",
    plot: Annotated[Path | None, typer.Option("--plot", help="Also plot the curve (PNG).")] = None,
    sampling: _Sampling = "histogram",
) -> None:
    """Recover the camera response of a bracket and save it as CSV.

    Example: rig response IMG_0001.JPG IMG_0002.JPG IMG_0003.JPG -o response.csv --plot
    response.png
    """
    import numpy as np

    _check_sampling(sampling)
    from pipeline.response import heldout_error, recover_response, save_response

    paths, t, _ = _bracket_inputs(list(images), times)
    frames, metas = _load_ldr(paths)
    if any(m.is_float for m in metas):
        raise ConfigError("response recovery needs 8- or 16-bit frames (float data is linear)")
    curve = recover_response(frames, t, method=method, sampling=sampling)
    save_response(output, curve)
    err = heldout_error(curve, frames, t)
    shared = " (one curve for every channel)" if curve.info.get("channels") == "shared" else ""
    typer.echo(
        f"{curve.method}{shared}: {curve.codes.size} codes x {curve.channels} channels -> "
        f"{output}; re-exposure error {err:.2f} codes"
    )
    if curve.info.get("fallback"):
        typer.echo(f"warning: {curve.info['fallback']}", err=True)
    if plot is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 4))
        for c, colour in zip(range(curve.channels), "rgbk", strict=False):
            ax.plot(np.log2(np.maximum(curve.exposure[:, c], 1e-30)), curve.codes, colour)
        ax.set_xlabel("log2 relative exposure")
        ax.set_ylabel("code value")
        ax.set_title(f"{curve.method} response")
        fig.tight_layout()
        import os

        tmp = plot.with_name(f".{plot.name}.tmp{plot.suffix}")
        try:
            fig.savefig(tmp, dpi=100)
            os.replace(tmp, plot)
        finally:
            plt.close(fig)
            tmp.unlink(missing_ok=True)


def register(app: typer.Typer, sim: typer.Typer) -> None:
    """Add ``merge`` and ``response`` to the ``rig`` app."""
    app.command("merge")(merge_command)
    app.command("response")(response_command)

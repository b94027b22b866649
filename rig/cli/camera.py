"""``rig camera``: identify a PTP camera, read and set its exposure, shoot brackets.

    rig camera info  --camera usb:
    rig camera props --camera ptpip://192.168.1.1
    rig camera set   --camera usb:04a9:3218 --exposure-time 1/250 --f-number 8 --iso 100
    rig camera shoot --camera sim: --times 1/250,1/60,1/15 [--raw] -o DIR
    rig camera liveview --camera usb: [--port 8080] [--fps 10] [--save DIR]
    rig camera frame-check --camera usb: --probe [--json] [--save FILE]

``info`` and ``props`` take ``--json`` (one JSON document on stdout). Camera URLs:
``usb:``, ``usb:VID:PID``, ``usb:BUS.ADDR``, ``ptpip://HOST[:PORT]``,
``sim:`` (see :mod:`rig.camera_url`). ``RIG_CAMERA`` sets the default.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import typer

from rig.errors import ConfigError

CAMERA_HELP = (
    "Camera URL: usb:, usb:VID:PID, usb:BUS.ADDR, ptpip://HOST[:PORT], sim: or "
    "sim:canon-eos|nikon|sony"
)


def _camera_option() -> Any:
    return typer.Option("usb:", "--camera", "-c", help=CAMERA_HELP, envvar="RIG_CAMERA")


def parse_times(text: str) -> list[Any]:
    """``1/250,1/60,1/15`` -> exact exposure times (``Fraction`` seconds)."""
    from drivers.ptp.vendors.generic import parse_exposure_time

    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise ConfigError("--times needs at least one exposure time, e.g. 1/250,1/60,1/15")
    out = []
    for t in items:
        try:
            out.append(parse_exposure_time(t))
        except ConfigError as exc:
            raise ConfigError(f"--times {text!r}: {exc}") from None
    return out


def _console() -> Any:
    """Plain console: names and paths print as they are.

    No rich markup (``[b]``) and no emoji codes (``:x:``) are read out of them.
    """
    from rich.console import Console

    return Console(highlight=False, markup=False, emoji=False)


_JSON = typer.Option(False, "--json", help="Print one JSON document on stdout.")


def _value(v: Any) -> Any:
    """A property value as JSON: numbers stay numbers, exact fractions (seconds) are text."""
    from fractions import Fraction

    if isinstance(v, Fraction):
        return str(v)
    if isinstance(v, (int, float, str, bool)) or v is None:
        return v
    return str(v)


def info_command(camera: str = _camera_option(), as_json: bool = _JSON) -> None:
    """Show what the camera says about itself (DeviceInfo, storages).

    Example: rig camera info --camera ptpip://192.168.1.20 --json
    """
    import json

    from rich.table import Table

    from drivers.ptp.constants import name_of
    from rig.camera_url import open_camera

    console = _console()
    with open_camera(camera) as cam:
        i = cam.info
        if as_json:
            doc = dict(cam.describe())
            doc["storages"] = [
                {
                    "id": f"0x{sid:08X}",
                    "label": st.volume_label or st.storage_description,
                    "free_bytes": st.free_space_in_bytes,
                    "capacity_bytes": st.max_capacity,
                    "free_images": st.free_space_in_images,
                }
                for sid, st in cam.storages()
            ]
            typer.echo(json.dumps(doc, default=str))
            return
        table = Table(title=f"{cam.name} at {cam.url}", show_header=False)
        table.add_column("field", style="bold")
        table.add_column("value")
        rows = [
            ("Manufacturer", i.manufacturer),
            ("Model", i.model),
            ("Serial number", i.serial_number),
            ("Firmware", i.device_version),
            ("PTP version", f"{i.standard_version / 100:.2f}"),
            ("Vendor extension", _extension(i)),
            ("Driver module", f"{cam.vendor.name} ({cam.vendor.key})"),
            ("Can do", _capabilities(cam.capabilities())),
            ("Operations", ", ".join(cam.session.name(c) for c in i.operations_supported)),
            ("Events", ", ".join(name_of(c) for c in i.events_supported)),
            ("Properties", ", ".join(name_of(c) for c in i.device_properties_supported)),
            ("Capture formats", ", ".join(name_of(c) for c in i.capture_formats)),
        ]
        if i.vendor_extension_desc:
            rows.insert(6, ("Extension desc", i.vendor_extension_desc))
        for sid, st in cam.storages():
            free = st.free_space_in_bytes / 1e9
            cap = st.max_capacity / 1e9
            label = st.volume_label or st.storage_description or "storage"
            rows.append((f"Storage 0x{sid:08X}", f"{label}: {free:.1f} GB free of {cap:.1f} GB"))
        if cam.vendor.unsupported:
            rows.insert(8, ("Not supported", cam.vendor.unsupported))
        for k, v in rows:
            table.add_row(k, str(v))
        console.print(table)


def _extension(info: Any) -> str:
    """The VendorExtensionID, and the maker it stands for when the body is in MTP mode."""
    from drivers.ptp.vendors import effective_vendor_id, vendor_name

    text = vendor_name(info.vendor_extension_id)
    real = effective_vendor_id(info)
    if real != info.vendor_extension_id:
        text += f", read as {vendor_name(real)} from Manufacturer {info.manufacturer!r}"
    return text


def _capabilities(caps: dict[str, Any]) -> str:
    """One line: settings, capture, RAW format, live view."""
    parts = [f"settings: {', '.join(caps.get('exposure') or ['none'])}"]
    parts.append("capture" if caps.get("capture") else "no capture")
    if caps.get("raw"):
        parts.append(f"RAW {caps['raw']}")
    parts.append("live view" if caps.get("liveview") else "no live view")
    if caps.get("bulb"):
        parts.append("bulb")
    return "; ".join(parts)


def props_command(camera: str = _camera_option(), as_json: bool = _JSON) -> None:
    """List exposure time, f-number and ISO: current value and every allowed value.

    Example: rig camera props --camera usb: --json
    """
    import json

    from rich.table import Table

    from rig.camera_url import open_camera

    console = _console()
    with open_camera(camera) as cam:
        if as_json:
            states = cam.properties()
            doc = {
                "camera": cam.name,
                "url": cam.url,
                "settings": [
                    {
                        "name": st.name,
                        "label": st.label,
                        "code": f"0x{st.code:04X}",
                        "value": _value(st.value),
                        "display": st.formatted(),
                        "writable": bool(st.writable),
                        "allowed": [_value(v) for v in st.allowed],
                        "allowed_display": [st.formatted(v) for v in st.allowed],
                    }
                    for st in states.values()
                ],
            }
            if not states:
                doc["note"] = cam.vendor.unsupported or "its driver module exposes no settings"
            typer.echo(json.dumps(doc, default=str))
            return
        table = Table(title=f"{cam.name} at {cam.url}")
        table.add_column("setting", style="bold")
        table.add_column("code")
        table.add_column("current")
        table.add_column("writable")
        table.add_column("allowed values")
        states = cam.properties()
        if not states:
            why = cam.vendor.unsupported or "its driver module exposes no settings"
            console.print(f"{cam.name} at {cam.url}: no exposure settings over PTP ({why})")
            return
        for st in states.values():
            allowed = ", ".join(st.formatted(v) for v in st.allowed) or "(any)"
            table.add_row(
                st.label,
                f"0x{st.code:04X}",
                st.formatted(),
                "yes" if st.writable else "no",
                allowed,
            )
        console.print(table)


def _print_results(console: Any, results: list[Any], cam: Any) -> None:
    from rich.table import Table

    table = Table(title=f"{cam.name} at {cam.url}")
    for col in ("setting", "requested", "applied", "note"):
        table.add_column(col)
    for r in results:
        spec = cam.vendor.properties[r.name]
        note = "exact" if r.exact else f"nearest allowed ({r.stops_off:.2g} stop off)"
        table.add_row(spec.label, spec.format(r.requested), spec.format(r.applied), note)
    console.print(table)


def set_command(
    camera: str = _camera_option(),
    exposure_time: str | None = typer.Option(
        None, "--exposure-time", "-t", help="Seconds: 1/250, 0.5, 2, 30s or bulb."
    ),
    f_number: str | None = typer.Option(None, "--f-number", "-f", help="Aperture: 8, 5.6."),
    iso: str | None = typer.Option(None, "--iso", help="ISO speed: 100, 400, auto."),
) -> None:
    """Set exposure; each value snaps to the nearest one the camera allows, and says so.

    Example: rig camera set --camera usb: --exposure-time 1/250 --f-number 8 --iso 100
    """
    from rig.camera_url import open_camera

    if exposure_time is None and f_number is None and iso is None:
        raise ConfigError("nothing to set: give --exposure-time, --f-number and/or --iso")
    console = _console()
    with open_camera(camera) as cam:
        results = cam.set_exposure(exposure_time=exposure_time, f_number=f_number, iso=iso)
        _print_results(console, results, cam)


def shoot_command(
    camera: str = _camera_option(),
    times: str = typer.Option(
        ..., "--times", help="Exposure times, comma-separated: 1/250,1/60,1/15."
    ),
    output: Path = typer.Option(..., "--output", "-o", help="Directory for the frames."),
    raw: bool = typer.Option(False, "--raw", help="Ask for RAW files instead of JPEG."),
    f_number: str | None = typer.Option(None, "--f-number", "-f", help="Set first: 8, 5.6."),
    iso: str | None = typer.Option(None, "--iso", help="Set first: 100."),
    delete: bool = typer.Option(False, "--delete", help="Delete each frame from the card."),
) -> None:
    """Shoot one frame per exposure time and download every file, hashed.

    Example: rig camera shoot --camera sim: --times 1/250,1/60,1/15 -o shots
    """
    from rich.progress import BarColumn, DownloadColumn, Progress, TransferSpeedColumn
    from rich.table import Table

    from rig.camera_url import open_camera

    exposure_times = parse_times(times)
    console = _console()
    rows = []
    with open_camera(camera) as cam:
        spec = cam.vendor.properties.get("exposure_time")
        if f_number is not None or iso is not None:
            _print_results(console, cam.set_exposure(f_number=f_number, iso=iso), cam)
        with Progress(
            "[progress.description]{task.description}",
            BarColumn(),
            DownloadColumn(),
            TransferSpeedColumn(),
            console=console,
            transient=True,
        ) as bar:
            for k, t in enumerate(exposure_times, 1):
                result = cam.set("exposure_time", t)
                task = bar.add_task(f"frame {k}/{len(exposure_times)}", total=None)

                def progress(done: int, total: int | None, task: Any = task) -> None:
                    bar.update(task, completed=done, total=total)

                files = cam.capture(output, raw=raw, delete=delete, progress=progress)
                bar.remove_task(task)
                for f in files:
                    rows.append((k, result, f))
                    # one line per file as soon as it is safe on disk, in case a later
                    # shot fails
                    applied = spec.format(result.applied) if spec else str(result.applied)
                    console.print(f"saved {f.path} ({f.size:,} bytes) at {applied}")
    table = Table(title=f"{len(exposure_times)} shots, {len(rows)} files in {output}")
    for col in ("#", "requested", "applied", "file", "bytes", "sha256"):
        table.add_column(col)
    for k, result, f in rows:
        fmt = spec.format if spec is not None else str
        table.add_row(
            str(k),
            fmt(result.requested),
            fmt(result.applied),
            f.path.name,
            f"{f.size:,}",
            f.sha256[:16],
        )
    console.print(table)


def liveview_command(
    camera: str = _camera_option(),
    port: int = typer.Option(0, "--port", help="Port on 127.0.0.1 (0: any free port)."),
    fps: float = typer.Option(10.0, "--fps", help="Frames per second to pull at most."),
    save: Path | None = typer.Option(None, "--save", help="Also write frames to this folder."),
    every: int = typer.Option(1, "--every", help="With --save: keep every N-th frame."),
    frames: int | None = typer.Option(
        None, "--frames", help="Stop after this many frames (default: until Ctrl-C)."
    ),
) -> None:
    """Serve the camera's live view as MJPEG on 127.0.0.1 (open the printed URL).

    Example: rig camera liveview --camera usb: --port 8080 --save lv --every 10
    """
    from rig.camera_url import open_camera
    from rig.liveview import LiveView, MjpegServer, frame_saver

    if not fps > 0:
        raise ConfigError(f"--fps must be > 0, got {fps:g}")
    if every < 1:
        raise ConfigError(f"--every must be at least 1, got {every}")
    if not 0 <= port <= 65535:
        raise ConfigError(f"--port must be 0..65535, got {port}")
    with open_camera(camera) as cam:
        saver = frame_saver(save, every) if save is not None else None
        live = LiveView(cam, fps=fps, on_frame=saver).start()
        try:
            try:
                server = MjpegServer(live, port).start()
            except OSError as exc:
                raise ConfigError(
                    f"cannot serve live view on 127.0.0.1:{port}: {exc.strerror or exc}; "
                    "--port 0 picks a free port"
                ) from exc
            typer.echo(server.url, color=False)
            typer.echo(
                f"live view of {cam.name} at {server.url} (MJPEG: {server.url}stream.mjpg); "
                "Ctrl-C stops",
                err=True,
            )
            try:
                while live.error is None and (frames is None or live.frames < frames):
                    time.sleep(0.1)
            except KeyboardInterrupt:
                typer.echo("stopping live view", err=True)
            finally:
                server.stop()
            if live.error is not None:
                raise live.error
        finally:
            live.stop()


def frame_check_command(
    camera: str = _camera_option(),
    probe: bool = typer.Option(
        True,
        "--probe",
        help="Check the framing of a mirror ball (light probe): the one check there is, "
        "done whether or not this is given.",
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the report as JSON."),
    save: Path | None = typer.Option(None, "--save", help="Write the checked frame (JPEG)."),
) -> None:
    """Check one live-view frame: ball centre, diameter, margin and focus; GO or NO-GO.

    Exit status 0 for GO, 1 for NO-GO.

    Example: rig camera frame-check --camera usb: --probe --save frame.jpg
    """
    import json

    from rig.camera_url import open_camera
    from rig.framecheck import check_camera, format_report

    with open_camera(camera) as cam:
        report, jpeg = check_camera(cam)
    if save is not None:
        save.write_bytes(jpeg)
    if as_json:
        typer.echo(json.dumps(report.as_dict()))
    else:
        for line in format_report(report):
            typer.echo(line)
    if not report.go:
        raise typer.Exit(1)


def register(app: typer.Typer, sim: typer.Typer) -> None:
    """Add ``rig camera info|props|set|shoot|liveview|frame-check``."""
    camera = typer.Typer(
        help="PTP cameras over USB or PTP/IP.\n\nExample: rig camera info --camera usb:",
        no_args_is_help=True,
    )
    camera.command("info")(info_command)
    camera.command("props")(props_command)
    camera.command("set")(set_command)
    camera.command("shoot")(shoot_command)
    camera.command("liveview")(liveview_command)
    camera.command("frame-check")(frame_check_command)
    app.add_typer(camera, name="camera")


__all__ = ["parse_times", "register"]

"""Output files the CLI writes: honest formats, checked before any work starts."""

from __future__ import annotations

from pathlib import Path

from rig.errors import ConfigError

#: Formats that hold HDR radiance (floating point)
HDR_EXTENSIONS = (".exr", ".hdr", ".rgbe", ".tif", ".tiff")
#: Formats that hold display values (8/16-bit codes, clipped to [0, 1])
DISPLAY_EXTENSIONS = (".png", ".jpg", ".jpeg")


def check_hdr_output(path: Path, option: str, *, preview: str | None = None) -> None:
    """Refuse an output that cannot hold HDR radiance, in one line naming the formats.

    ``preview`` names the option that writes a tone-mapped display image instead.
    """
    ext = path.suffix.lower()
    if ext in HDR_EXTENSIONS:
        return
    hint = f", or pass {preview} {path.name} for a tone-mapped preview" if preview else ""
    if ext in DISPLAY_EXTENSIONS:
        raise ConfigError(
            f"{option} {path}: {ext[1:].upper()} stores display values and would clip the HDR "
            f"radiance; write {', '.join(HDR_EXTENSIONS)}{hint}"
        )
    raise ConfigError(f"{option} {path}: unknown HDR format {ext or '(none)'!r}; write "
                      f"{', '.join(HDR_EXTENSIONS)}{hint}")  # fmt: skip


def check_display_output(path: Path, option: str) -> None:
    """A preview must be a display format (PNG or JPEG)."""
    if path.suffix.lower() not in DISPLAY_EXTENSIONS:
        raise ConfigError(
            f"{option} {path}: a preview is a display image; write {', '.join(DISPLAY_EXTENSIONS)}"
        )


def check_writable_dir(path: Path, option: str) -> None:
    """The output's directory exists (or can be made) and is writable, before the work."""
    parent = path.parent if str(path.parent) else Path(".")
    probe = parent
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise ConfigError(f"{option} {path}: {probe} is not a directory")
    import os

    if probe.exists() and not os.access(probe, os.W_OK | os.X_OK):
        raise ConfigError(f"{option} {path}: cannot write in {probe}")


def tone_mapped(radiance, method: str = "reinhard-global"):
    """An 8-bit sRGB preview of linear radiance (the report's and previews' operator)."""
    from pipeline.tonemap import to_srgb8, tonemap

    return to_srgb8(tonemap(radiance[..., :3], method=method))

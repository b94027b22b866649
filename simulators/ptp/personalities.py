"""Simulated camera personalities by name: ``generic``, ``canon-eos``, ``nikon``, ``sony``.

``rig sim camera --vendor NAME`` and the ``sim:NAME`` camera URL pick one here. Each
personality is a :class:`~simulators.ptp.responder.SimulatedCamera` subclass that
follows its maker's public protocol record (libgphoto2 ``camlibs/ptp2``; see each
module's docstring) and is driven over the same simulated USB and PTP/IP faces.
"""

from __future__ import annotations

import importlib
from typing import Any

from simulators.ptp.responder import SimulatedCamera

#: personality name -> (module, class)
PERSONALITIES: dict[str, tuple[str, str]] = {
    "generic": ("simulators.ptp.responder", "SimulatedCamera"),
    "canon-eos": ("simulators.ptp.canon_eos", "SimulatedCanonEOS"),
    "nikon": ("simulators.ptp.nikon", "SimulatedNikon"),
    "sony": ("simulators.ptp.sony", "SimulatedSony"),
}
_ALIASES = {"canon": "canon-eos", "eos": "canon-eos", "standard": "generic", "ptp": "generic"}


def personality_name(name: str) -> str:
    """The canonical personality name of ``name`` (ValueError if there is none)."""
    key = str(name).strip().lower().replace("_", "-")
    key = _ALIASES.get(key, key) or "generic"
    if key not in PERSONALITIES:
        raise ValueError(
            f"unknown camera personality {name!r}: use one of {', '.join(PERSONALITIES)}"
        )
    return key


def personality_class(name: str) -> type[SimulatedCamera]:
    """The simulated camera class of a personality."""
    module, cls = PERSONALITIES[personality_name(name)]
    return getattr(importlib.import_module(module), cls)


def make_camera(name: str = "generic", *args: Any, **kwargs: Any) -> SimulatedCamera:
    """A simulated camera of personality ``name`` (other arguments: SimulatedCamera's)."""
    return personality_class(name)(*args, **kwargs)


__all__ = ["PERSONALITIES", "make_camera", "personality_class", "personality_name"]

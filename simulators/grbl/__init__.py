"""Simulated GRBL 1.1 controller (firmware model plus pty, socket and ``sim://`` ports).

``register_url_scheme()`` adds this package's ``urlhandler`` to
``serial.protocol_handler_packages`` so ``serial.serial_for_url("sim://grbl")`` works;
``sim://grbl?name=NAME`` attaches to a controller registered with :func:`register`.
"""

from __future__ import annotations

import itertools
import threading

from simulators.grbl.firmware import DEFAULT_SETTINGS, Faults, GrblSim, SimConfig, Stop
from simulators.grbl.serve import InProcessLink, PtyPort, SocketPort

_REGISTRY: dict[str, InProcessLink] = {}
_LOCK = threading.Lock()
_COUNTER = itertools.count(1)

HANDLER_PACKAGE = "simulators.grbl.urlhandler"


def register_url_scheme() -> None:
    """Make ``sim://`` known to pyserial's ``serial_for_url`` (idempotent)."""
    import serial

    if HANDLER_PACKAGE not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append(HANDLER_PACKAGE)


def register(sim: GrblSim, name: str | None = None) -> str:
    """Publish ``sim`` for ``sim://grbl?name=NAME``; return the URL."""
    register_url_scheme()
    with _LOCK:
        if name is None:
            name = f"grbl{next(_COUNTER)}"
        _REGISTRY[name] = InProcessLink(sim)
    return f"sim://grbl?name={name}"


def lookup(name: str) -> InProcessLink:
    """The in-process link registered under ``name`` (KeyError if none)."""
    with _LOCK:
        return _REGISTRY[name]


def unregister(name: str) -> None:
    """Forget ``name``."""
    with _LOCK:
        _REGISTRY.pop(name, None)


__all__ = [
    "DEFAULT_SETTINGS",
    "Faults",
    "GrblSim",
    "InProcessLink",
    "PtyPort",
    "SimConfig",
    "SocketPort",
    "Stop",
    "lookup",
    "register",
    "register_url_scheme",
    "unregister",
]

"""Camera URLs: turn ``usb:``, ``ptpip://HOST`` or ``sim:`` into an open camera.

========================  ==========================================================
URL                       camera
========================  ==========================================================
``usb:``                  the first USB device with a PTP interface (class 6/1/1)
``usb:VID:PID``           that vendor and product id, in hex (``usb:04a9:3218``)
``usb:BUS.ADDR``          that bus and address, as ``lsusb`` prints them (``usb:1.4``)
``ptpip://HOST[:PORT]``   PTP/IP over the network (port 15740 by default)
``sim:``                  an in-process simulated camera on its simulated USB bus
``sim:VENDOR``            the same with a vendor personality: ``canon-eos``,
                          ``nikon``, ``sony`` or ``generic`` (``rig sim camera
                          --vendor``)
========================  ==========================================================

This is the only module of ``rig`` (with the ``rig sim``/``rig demo`` commands) that
imports :mod:`simulators`, and only inside :func:`open_camera` for ``sim:``.
"""

from __future__ import annotations

from typing import Any

from rig.errors import ConfigError

SCHEMES = ("usb:", "ptpip://", "sim:")


def open_camera(url: str, **opts: Any) -> Any:
    """Open the camera ``url`` names and return a :class:`drivers.ptp.camera.Camera`.

    Parameters
    ----------
    url : str
        ``usb:``, ``usb:VID:PID``, ``usb:BUS.ADDR``, ``ptpip://HOST[:PORT]``, ``sim:`` or
        ``sim:VENDOR``.
    **opts
        ``timeouts`` (:class:`drivers.ptp.session.Timeouts`) for any camera;
        ``backend`` (a pyusb backend) for ``usb:``; ``guid``, ``friendly_name`` for
        ``ptpip://``; ``simulator`` (an existing ``SimulatedCamera``) or keyword
        arguments of ``SimulatedCamera`` (``clock``, ``faults``, ``frame_source``...)
        for ``sim:``.
    """
    from drivers.ptp.camera import Camera

    text = url.strip()
    timeouts = opts.pop("timeouts", None)
    if text.startswith("usb:"):
        from drivers.ptp.usb import UsbTransport

        transport = UsbTransport.open(text[4:], backend=opts.pop("backend", None))
    elif text.startswith("ptpip://"):
        from drivers.ptp.ptpip import PtpIpTransport, parse_address

        host, port = parse_address(text[len("ptpip://") :])
        transport = PtpIpTransport(host, port, **_only(opts, {"guid", "friendly_name"}, url))
    elif text.startswith("sim:"):
        vendor = sim_personality(text)
        from drivers.ptp.usb import UsbTransport
        from simulators.ptp.personalities import make_camera

        simulator = opts.pop("simulator", None)
        if simulator is None:
            simulator = make_camera(vendor, **opts)
            opts = {}
        # the backend holds the simulator, so it lives as long as the link
        transport = UsbTransport.open("", backend=simulator.usb_backend())
    else:
        raise ConfigError(
            f"{url!r} is not a camera URL; use usb:, usb:VID:PID, usb:BUS.ADDR, "
            "ptpip://HOST[:PORT], sim: or sim:VENDOR"
        )
    if opts:
        transport.close()
        raise ConfigError(f"{url}: unknown options {sorted(opts)}")
    try:
        return Camera.open(transport, timeouts=timeouts)
    except BaseException:
        transport.close()
        raise


#: simulated camera personalities ``sim:VENDOR`` names (simulators.ptp.personalities)
SIM_VENDORS = ("generic", "canon-eos", "nikon", "sony")
_SIM_ALIASES = {"": "generic", "canon": "canon-eos", "eos": "canon-eos"}


def sim_personality(url: str) -> str:
    """The personality a ``sim:`` URL names (``sim:`` alone is ``generic``)."""
    text = url.strip()
    rest = text[len("sim://") :] if text.startswith("sim://") else text[len("sim:") :]
    key = rest.strip().strip("/").lower()
    key = _SIM_ALIASES.get(key, key)
    if key not in SIM_VENDORS:
        raise ConfigError(
            f"{url}: unknown simulated camera {rest!r}; use sim: or sim:VENDOR with VENDOR "
            f"one of {', '.join(SIM_VENDORS)}"
        )
    return key


def is_sim(url: str) -> bool:
    """Whether ``url`` names an in-process simulated camera."""
    return url.strip().startswith("sim:")


def _only(opts: dict[str, Any], allowed: set[str], url: str) -> dict[str, Any]:
    extra = set(opts) - allowed
    if extra:
        raise ConfigError(f"{url}: unknown options {sorted(extra)}")
    picked = {k: opts.pop(k) for k in list(opts) if k in allowed}
    return picked


__all__ = ["SCHEMES", "SIM_VENDORS", "is_sim", "open_camera", "sim_personality"]

"""Camera URLs: turn ``usb:``, ``ptpip://HOST`` or ``sim:`` into an open camera.

========================  ==========================================================
URL                       camera
========================  ==========================================================
``usb:``                  the first USB device with a PTP interface (class 6/1/1)
``usb:VID:PID``           that vendor and product id, in hex (``usb:04a9:3218``)
``usb:BUS.ADDR``          that bus and address, as ``lsusb`` prints them (``usb:1.4``)
``ptpip://HOST[:PORT]``   PTP/IP over the network (port 15740 by default)
``sim:``                  an in-process simulated camera on its simulated USB bus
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
        ``usb:``, ``usb:VID:PID``, ``usb:BUS.ADDR``, ``ptpip://HOST[:PORT]`` or ``sim:``.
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
        if text not in ("sim:", "sim://"):
            raise ConfigError(f"{url}: the simulated camera takes no address; use sim:")
        from drivers.ptp.usb import UsbTransport
        from simulators.ptp import SimulatedCamera

        simulator = opts.pop("simulator", None)
        if simulator is None:
            simulator = SimulatedCamera(**opts)
            opts = {}
        # the backend holds the simulator, so it lives as long as the link
        transport = UsbTransport.open("", backend=simulator.usb_backend())
    else:
        raise ConfigError(
            f"{url!r} is not a camera URL; use usb:, usb:VID:PID, usb:BUS.ADDR, "
            "ptpip://HOST[:PORT] or sim:"
        )
    if opts:
        transport.close()
        raise ConfigError(f"{url}: unknown options {sorted(opts)}")
    try:
        return Camera.open(transport, timeouts=timeouts)
    except BaseException:
        transport.close()
        raise


def _only(opts: dict[str, Any], allowed: set[str], url: str) -> dict[str, Any]:
    extra = set(opts) - allowed
    if extra:
        raise ConfigError(f"{url}: unknown options {sorted(extra)}")
    picked = {k: opts.pop(k) for k in list(opts) if k in allowed}
    return picked


__all__ = ["SCHEMES", "open_camera"]

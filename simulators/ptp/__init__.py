"""Simulated PTP camera: the responder, its USB (pyusb backend) and PTP/IP faces.

``SimulatedCamera`` is the device; ``cam.usb_backend()`` presents it to pyusb and
``PtpIpServer(cam)`` on TCP. ``Faults`` are its fault knobs, ``TestPatternSource`` its
default frame source. The contract the driver codes against is
``notes/PTP_SIM_API.md``. Vendor personalities (a Canon EOS, a Nikon and a Sony Alpha
body, following libgphoto2's record of their protocols) are made by name with
:func:`simulators.ptp.personalities.make_camera`.
"""

from simulators.ptp.faults import Faults
from simulators.ptp.pattern import TestPatternSource
from simulators.ptp.ptpip import PtpIpServer
from simulators.ptp.responder import CapturedFile, Reply, SimulatedCamera

__all__ = [
    "CapturedFile",
    "Faults",
    "PtpIpServer",
    "Reply",
    "SimulatedCamera",
    "TestPatternSource",
]

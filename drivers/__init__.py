"""Device drivers: the code that talks to cameras and motion controllers.

- :mod:`drivers.ptp`: the PTP (ISO 15740) camera driver: the wire codec (containers,
  datasets, datatypes), sessions and transactions, the camera API, vendor modules
  (:mod:`drivers.ptp.vendors`: generic, Canon EOS, Nikon, Sony) and two transports,
  USB through pyusb (:mod:`drivers.ptp.usb`) and PTP/IP over TCP
  (:mod:`drivers.ptp.ptpip`, CIPA DC-005).
- :mod:`drivers.motion`: motion controllers: the serial link (any pyserial URL), the
  GRBL 1.1 dialect (:mod:`drivers.motion.grbl`) and logical axes in user units
  (:mod:`drivers.motion.axes`: degrees and millimetres over GRBL machine coordinates).

The same code runs against hardware and against the simulators, which plug in below it
(a pyusb backend, a PTP/IP server, a pty or socket).

Imports (import-linter contracts in ``pyproject.toml``; ``docs/design.md``, "Layers"):
``drivers`` never imports :mod:`pipeline`, :mod:`simulators` or :mod:`rig`, except
:mod:`rig.errors` (every error is a leaf of ``RigError``). :mod:`rig` imports
``drivers``; :mod:`simulators` may import the PTP wire codec but not the modules that
talk to hardware (:mod:`drivers.motion`, ``drivers.ptp.session``, ``.camera``,
``.usb``, ``.ptpip``, ``.transport``).
"""

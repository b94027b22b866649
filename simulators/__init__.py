"""Hardware simulators: the device side of every seam, and the pipeline's ground truth.

- :mod:`simulators.ptp`: a PTP camera (generic, Canon EOS, Nikon and Sony
  personalities) served as a pyusb backend on a simulated USB bus
  (:mod:`simulators.ptp.usb`) and as a PTP/IP server (:mod:`simulators.ptp.ptpip`);
  real gphoto2 works against it.
- :mod:`simulators.grbl`: a GRBL 1.1 controller served on a pseudo-terminal, a TCP
  socket or the ``sim://grbl`` pyserial URL scheme.
- :mod:`simulators.world`, :mod:`~simulators.optics`, :mod:`~simulators.sensor`,
  :mod:`~simulators.scenes`: one shared world (scene, rig pose, clock) that the
  motion simulator moves and the camera renders from, by its own physics (a
  ray-traced sphere, pinhole grid cameras, a sensor noise model).
- :mod:`simulators.rig`: one process serving a camera and a controller in one world
  (``rig sim rig``), and the ground truth each frame should show.

Imports (import-linter contracts in ``pyproject.toml``; ``docs/design.md``, "Layers"):
``simulators`` never imports :mod:`pipeline` or :mod:`rig` (it is the pipeline's
oracle, never an inversion of its formulas), except :mod:`rig.errors` in the modules
the contract lists (scenes, sensor, shoot, truth, camera_source) and indirectly
through the PTP codec. It may import the PTP wire codec of :mod:`drivers.ptp`, never
the driver code that talks to hardware. Only ``tests``, ``bench`` and the rig modules
that build simulated devices (``rig sim``, ``rig demo``, ``sim:`` and ``sim://grbl``
URLs) import ``simulators``, lazily.
"""

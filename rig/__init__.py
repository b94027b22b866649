"""hdrig: capture-rig controller and tethered HDR acquisition.

``rig`` is the product face, the top layer: the ``rig`` command line (:mod:`rig.cli`),
device URLs (:mod:`rig.camera_url`, :mod:`rig.motion_url`, :mod:`rig.devices`), rig
profiles, plans (:mod:`rig.plans`), the session runner and its journal
(:mod:`rig.runner`, :mod:`rig.journal`, :mod:`rig.session`), the exposure planner and
metering, the processing stages and their task graph (:mod:`rig.stages`,
:mod:`rig.process`), the report and the viewer. It composes the layers below.

Imports (import-linter contracts in ``pyproject.toml``; ``docs/design.md``, "Layers"):
``rig`` may import :mod:`drivers` and :mod:`pipeline`; neither of them imports ``rig``,
except :mod:`rig.errors`, the one error root every layer raises from. ``rig`` never
imports :mod:`simulators`, except lazily, for ``sim:`` and ``sim://`` devices, in the
modules that build them (``rig.cli.simcamera``, ``rig.cli.simmotion``,
``rig.cli.simrig``, ``rig.camera_url``, ``rig.motion_url``, ``rig.demo``,
``rig.devices``).

Keep this module free of imports: ``rig.errors`` is imported by every layer.
"""

__version__ = "0.1.0.dev0"

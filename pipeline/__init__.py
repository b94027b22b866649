"""The numerical pipeline: pure functions on arrays and metadata.

Image I/O (:mod:`pipeline.io`), camera response recovery (:mod:`pipeline.response`),
HDR merge (:mod:`pipeline.merge`), alignment (:mod:`pipeline.align`), deghosting
(:mod:`pipeline.deghost`), mirror-ball light probes (:mod:`pipeline.probe`),
panorama maps and irradiance (:mod:`pipeline.panorama`, whose
:mod:`~pipeline.panorama.conventions` pins every axis and map convention), light
fields (:mod:`pipeline.lightfield`) and tone mapping (:mod:`pipeline.tonemap`). Each
method lives in a module named for its paper, and its docstring gives the units and
the equations it implements. Nothing here knows of devices or of the capture
directory's layout.

Imports (import-linter contracts in ``pyproject.toml``; ``docs/design.md``, "Layers"):
``pipeline`` never imports :mod:`drivers`, :mod:`simulators` or :mod:`rig`, except
:mod:`rig.errors` (every error is a leaf of ``RigError``). :mod:`rig` imports
``pipeline``; :mod:`simulators` never does, so the simulator stays an independent
oracle for it.
"""

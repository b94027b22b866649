"""hdrig: capture-rig controller and tethered HDR acquisition.

Keep this module free of imports: ``rig.errors`` is imported by every layer.
"""

__version__ = "0.1.0.dev0"

"""Sony bodies (not yet written: no body matches, the standard module drives them)."""

from drivers.ptp.codec import DeviceInfo


def matches(info: DeviceInfo) -> bool:
    """No Sony body is driven by this module yet."""
    return False

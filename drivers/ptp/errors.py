"""Errors of the PTP wire format.

Parsing never lets ``IndexError`` or ``struct.error`` escape: bytes that break
ISO 15740 raise :class:`PTPProtocolError` naming the field that ran out or lied.
"""

from __future__ import annotations

from rig.errors import DeviceError, ProtocolError


class PTPProtocolError(ProtocolError):
    """Bytes that do not follow ISO 15740 / PTP-IP (a lying length, a short dataset).

    Attributes
    ----------
    field : str
        The dataset field or container part being parsed when the bytes ran out.
    """

    def __init__(self, message: str, *, field: str = "") -> None:
        super().__init__(message)
        self.field = field


class PTPResponseError(DeviceError):
    """The camera answered an operation with a response code other than OK.

    Attributes
    ----------
    code : int
        PTP response code (0x2xxx).
    operation : int
        The operation code that was answered.
    params : tuple of int
        Response parameters.
    """

    def __init__(
        self, message: str, *, code: int, operation: int = 0, params: tuple[int, ...] = ()
    ) -> None:
        super().__init__(message)
        self.code = code
        self.operation = operation
        self.params = params


__all__ = ["PTPProtocolError", "PTPResponseError"]

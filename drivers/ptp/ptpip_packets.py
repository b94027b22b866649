"""PTP/IP packet framing (CIPA DC-005-2005), pure functions of bytes.

Every packet is ``u32 length`` (of the whole packet, header included), ``u32 type``,
then a body whose layout depends on the type. Names in PTP/IP are NUL-terminated
UTF-16LE without a count (unlike PTP strings). Parsing is strict about lengths and
raises :class:`~drivers.ptp.errors.PTPProtocolError` naming the field; it tolerates
what real initiators send, such as libgphoto2's Init_Command_Request whose version
field is missing or whose name is not NUL-terminated.

Reference: CIPA DC-005-2005 "PTP-IP", sections 2.3 (packet formats); libgphoto2
``camlibs/ptp2/ptpip.c`` for the initiator's actual bytes.
"""

from __future__ import annotations

import dataclasses
import enum
import struct
from typing import Self

from drivers.ptp.codec import utf16le
from drivers.ptp.errors import PTPProtocolError

PACKET_HEADER_SIZE = 8
#: largest control packet accepted (anything but Data/End_Data); a lying length beyond
#: this is refused before its body is read
MAX_CONTROL_PACKET = 64 * 1024
#: PTP/IP protocol version 1.0 as sent on the wire (major << 16 | minor)
PTPIP_VERSION = 0x00010000
#: Start_Data total length meaning "unknown"
UNKNOWN_LENGTH = 0xFFFFFFFFFFFFFFFF
_HEADER = struct.Struct("<II")


class PacketType(enum.IntEnum):
    """PTP/IP packet types."""

    INIT_COMMAND_REQUEST = 1
    INIT_COMMAND_ACK = 2
    INIT_EVENT_REQUEST = 3
    INIT_EVENT_ACK = 4
    INIT_FAIL = 5
    OPERATION_REQUEST = 6
    OPERATION_RESPONSE = 7
    EVENT = 8
    START_DATA = 9
    DATA = 10
    CANCEL = 11
    END_DATA = 12
    PROBE_REQUEST = 13
    PROBE_RESPONSE = 14


class DataPhase(enum.IntEnum):
    """Operation Request data-phase info."""

    NO_DATA_OR_DATA_IN = 1  # none, or data from the responder to the initiator
    DATA_OUT = 2  # data from the initiator to the responder
    UNKNOWN = 0


def _name_bytes(name: str, field: str = "friendly_name") -> bytes:
    """NUL-terminated UTF-16LE; a name UTF-16 cannot carry is refused by field."""
    return utf16le(name, field) + b"\x00\x00"


def _read_name(body: bytes, offset: int, field: str) -> tuple[str, int]:
    """NUL-terminated UTF-16LE starting at ``offset``; tolerate a missing NUL."""
    end = offset
    while end + 1 < len(body):
        if body[end] == 0 and body[end + 1] == 0:
            return body[offset:end].decode("utf-16-le", errors="replace"), end + 2
        end += 2
    if (len(body) - offset) % 2:
        raise PTPProtocolError(
            f"{field}: UTF-16 name has an odd number of bytes ({len(body) - offset})",
            field=field,
        )
    return body[offset:].decode("utf-16-le", errors="replace"), len(body)


def _need(body: bytes, n: int, what: str) -> None:
    if len(body) < n:
        raise PTPProtocolError(
            f"{what}: body needs at least {n} bytes, got {len(body)}", field=what
        )


def _params(body: bytes, offset: int, what: str) -> tuple[int, ...]:
    rest = len(body) - offset
    if rest % 4 or rest > 20:
        raise PTPProtocolError(
            f"{what}.params: {rest} parameter bytes; expected 0 to 20 in steps of 4",
            field=f"{what}.params",
        )
    return struct.unpack_from(f"<{rest // 4}I", body, offset)


def _pack_params(params: tuple[int, ...], what: str) -> bytes:
    if len(params) > 5:
        raise PTPProtocolError(f"{what}: at most 5 parameters, got {len(params)}", field=what)
    try:
        return struct.pack(f"<{len(params)}I", *params)
    except struct.error:
        raise PTPProtocolError(f"{what}: parameter out of u32 range", field=what) from None


class _Packet:
    """Common face of every packet: ``pack()`` gives header plus body."""

    TYPE: PacketType

    def body(self) -> bytes:  # pragma: no cover - every packet overrides it
        """Encode the body."""
        return b""

    def pack(self) -> bytes:
        """Encode the whole packet, header included."""
        body = self.body()
        return _HEADER.pack(PACKET_HEADER_SIZE + len(body), self.TYPE) + body


@dataclasses.dataclass(frozen=True)
class InitCommandRequest(_Packet):
    """Init_Command_Request: GUID, friendly name, protocol version."""

    guid: bytes
    friendly_name: str
    version: int | None = PTPIP_VERSION
    TYPE = PacketType.INIT_COMMAND_REQUEST

    def body(self) -> bytes:
        """Encode the body."""
        if len(self.guid) != 16:
            raise PTPProtocolError("GUID must be 16 bytes", field="InitCommandRequest.guid")
        tail = b"" if self.version is None else struct.pack("<I", self.version)
        return bytes(self.guid) + _name_bytes(self.friendly_name) + tail

    @classmethod
    def unpack(cls, body: bytes) -> Self:
        """Decode the body (the version field is optional)."""
        _need(body, 16, "InitCommandRequest.guid")
        name, off = _read_name(body, 16, "InitCommandRequest.friendly_name")
        version = struct.unpack_from("<I", body, off)[0] if len(body) - off >= 4 else None
        return cls(bytes(body[:16]), name, version)


@dataclasses.dataclass(frozen=True)
class InitCommandAck(_Packet):
    """Init_Command_Ack: connection number, responder GUID, name, version."""

    connection_number: int
    guid: bytes
    friendly_name: str
    version: int | None = PTPIP_VERSION
    TYPE = PacketType.INIT_COMMAND_ACK

    def body(self) -> bytes:
        """Encode the body."""
        if len(self.guid) != 16:
            raise PTPProtocolError("GUID must be 16 bytes", field="InitCommandAck.guid")
        tail = b"" if self.version is None else struct.pack("<I", self.version)
        return (
            struct.pack("<I", self.connection_number)
            + bytes(self.guid)
            + _name_bytes(self.friendly_name)
            + tail
        )

    @classmethod
    def unpack(cls, body: bytes) -> Self:
        """Decode the body."""
        _need(body, 20, "InitCommandAck")
        number = struct.unpack_from("<I", body, 0)[0]
        name, off = _read_name(body, 20, "InitCommandAck.friendly_name")
        version = struct.unpack_from("<I", body, off)[0] if len(body) - off >= 4 else None
        return cls(number, bytes(body[4:20]), name, version)


@dataclasses.dataclass(frozen=True)
class InitEventRequest(_Packet):
    """Init_Event_Request: the connection number from Init_Command_Ack."""

    connection_number: int
    TYPE = PacketType.INIT_EVENT_REQUEST

    def body(self) -> bytes:
        """Encode the body."""
        return struct.pack("<I", self.connection_number)

    @classmethod
    def unpack(cls, body: bytes) -> Self:
        """Decode the body."""
        _need(body, 4, "InitEventRequest")
        return cls(struct.unpack_from("<I", body, 0)[0])


@dataclasses.dataclass(frozen=True)
class InitEventAck(_Packet):
    """Init_Event_Ack: empty."""

    TYPE = PacketType.INIT_EVENT_ACK

    def body(self) -> bytes:
        """Encode the body."""
        return b""

    @classmethod
    def unpack(cls, body: bytes) -> Self:
        """Decode the body."""
        return cls()


@dataclasses.dataclass(frozen=True)
class InitFail(_Packet):
    """Init_Fail: a reason code (1 rejected initiator, 2 busy, 3 unspecified)."""

    reason: int
    TYPE = PacketType.INIT_FAIL

    def body(self) -> bytes:
        """Encode the body."""
        return struct.pack("<I", self.reason)

    @classmethod
    def unpack(cls, body: bytes) -> Self:
        """Decode the body (an empty body means reason 0)."""
        return cls(struct.unpack_from("<I", body, 0)[0] if len(body) >= 4 else 0)


@dataclasses.dataclass(frozen=True)
class OperationRequest(_Packet):
    """Operation_Request: data-phase info, operation code, transaction id, params."""

    data_phase: int
    code: int
    transaction_id: int
    params: tuple[int, ...] = ()
    TYPE = PacketType.OPERATION_REQUEST

    def body(self) -> bytes:
        """Encode the body."""
        return struct.pack("<IHI", self.data_phase, self.code, self.transaction_id) + (
            _pack_params(tuple(self.params), "OperationRequest")
        )

    @classmethod
    def unpack(cls, body: bytes) -> Self:
        """Decode the body."""
        _need(body, 10, "OperationRequest")
        phase, code, tid = struct.unpack_from("<IHI", body, 0)
        return cls(phase, code, tid, _params(body, 10, "OperationRequest"))


@dataclasses.dataclass(frozen=True)
class OperationResponse(_Packet):
    """Operation_Response: response code, transaction id, params."""

    code: int
    transaction_id: int
    params: tuple[int, ...] = ()
    TYPE = PacketType.OPERATION_RESPONSE

    def body(self) -> bytes:
        """Encode the body."""
        return struct.pack("<HI", self.code, self.transaction_id) + _pack_params(
            tuple(self.params), "OperationResponse"
        )

    @classmethod
    def unpack(cls, body: bytes) -> Self:
        """Decode the body."""
        _need(body, 6, "OperationResponse")
        code, tid = struct.unpack_from("<HI", body, 0)
        return cls(code, tid, _params(body, 6, "OperationResponse"))


@dataclasses.dataclass(frozen=True)
class Event(_Packet):
    """Event: event code, transaction id, params."""

    code: int
    transaction_id: int
    params: tuple[int, ...] = ()
    TYPE = PacketType.EVENT

    def body(self) -> bytes:
        """Encode the body."""
        return struct.pack("<HI", self.code, self.transaction_id) + _pack_params(
            tuple(self.params), "Event"
        )

    @classmethod
    def unpack(cls, body: bytes) -> Self:
        """Decode the body."""
        _need(body, 6, "Event")
        code, tid = struct.unpack_from("<HI", body, 0)
        return cls(code, tid, _params(body, 6, "Event"))


@dataclasses.dataclass(frozen=True)
class StartData(_Packet):
    """Start_Data: transaction id and total data length (u64)."""

    transaction_id: int
    total_length: int
    TYPE = PacketType.START_DATA

    def body(self) -> bytes:
        """Encode the body."""
        return struct.pack("<IQ", self.transaction_id, self.total_length)

    @classmethod
    def unpack(cls, body: bytes) -> Self:
        """Decode the body."""
        _need(body, 12, "StartData")
        return cls(*struct.unpack_from("<IQ", body, 0))


@dataclasses.dataclass(frozen=True)
class Data(_Packet):
    """Data: transaction id then a chunk of the data phase."""

    transaction_id: int
    payload: bytes
    TYPE = PacketType.DATA

    def body(self) -> bytes:
        """Encode the body."""
        return struct.pack("<I", self.transaction_id) + bytes(self.payload)

    @classmethod
    def unpack(cls, body: bytes) -> Self:
        """Decode the body."""
        _need(body, 4, "Data")
        return cls(struct.unpack_from("<I", body, 0)[0], bytes(body[4:]))


@dataclasses.dataclass(frozen=True)
class EndData(Data):
    """End_Data: transaction id then the last chunk of the data phase."""

    TYPE = PacketType.END_DATA


@dataclasses.dataclass(frozen=True)
class Cancel(_Packet):
    """Cancel: transaction id."""

    transaction_id: int
    TYPE = PacketType.CANCEL

    def body(self) -> bytes:
        """Encode the body."""
        return struct.pack("<I", self.transaction_id)

    @classmethod
    def unpack(cls, body: bytes) -> Self:
        """Decode the body."""
        _need(body, 4, "Cancel")
        return cls(struct.unpack_from("<I", body, 0)[0])


@dataclasses.dataclass(frozen=True)
class ProbeRequest(_Packet):
    """Probe_Request (keep-alive ping): empty."""

    TYPE = PacketType.PROBE_REQUEST

    def body(self) -> bytes:
        """Encode the body."""
        return b""

    @classmethod
    def unpack(cls, body: bytes) -> Self:
        """Decode the body."""
        return cls()


@dataclasses.dataclass(frozen=True)
class ProbeResponse(ProbeRequest):
    """Probe_Response (keep-alive pong): empty."""

    TYPE = PacketType.PROBE_RESPONSE


Packet = (
    InitCommandRequest
    | InitCommandAck
    | InitEventRequest
    | InitEventAck
    | InitFail
    | OperationRequest
    | OperationResponse
    | Event
    | StartData
    | Data
    | EndData
    | Cancel
    | ProbeRequest
    | ProbeResponse
)

_BY_TYPE: dict[int, type] = {
    cls.TYPE: cls
    for cls in (
        InitCommandRequest,
        InitCommandAck,
        InitEventRequest,
        InitEventAck,
        InitFail,
        OperationRequest,
        OperationResponse,
        Event,
        StartData,
        Data,
        EndData,
        Cancel,
        ProbeRequest,
        ProbeResponse,
    )
}


def pack_packet(packet: Packet) -> bytes:
    """Encode a whole packet: header then body (same as ``packet.pack()``)."""
    return packet.pack()


def read_header(buf: bytes | memoryview) -> tuple[int, int]:
    """Decode an 8-byte packet header into ``(length, type)``, checking both.

    A length shorter than the header, an unknown type, or a control packet longer
    than :data:`MAX_CONTROL_PACKET` raises before any body byte is read.
    """
    if len(buf) < PACKET_HEADER_SIZE:
        raise PTPProtocolError(f"PTP/IP header needs 8 bytes, got {len(buf)}", field="ptpip.header")
    length, ptype = _HEADER.unpack_from(buf, 0)
    if ptype not in _BY_TYPE:
        raise PTPProtocolError(f"PTP/IP packet type {ptype} is unknown", field="ptpip.type")
    if length < PACKET_HEADER_SIZE:
        raise PTPProtocolError(
            f"PTP/IP length {length} is shorter than the 8-byte header", field="ptpip.length"
        )
    if ptype not in (PacketType.DATA, PacketType.END_DATA) and length > MAX_CONTROL_PACKET:
        raise PTPProtocolError(
            f"PTP/IP {PacketType(ptype).name} packet claims {length} bytes; control packets "
            f"are at most {MAX_CONTROL_PACKET}",
            field="ptpip.length",
        )
    return length, ptype


def unpack_packet(ptype: int, body: bytes | memoryview) -> Packet:
    """Decode the body of a packet of type ``ptype``."""
    cls = _BY_TYPE.get(ptype)
    if cls is None:
        raise PTPProtocolError(f"PTP/IP packet type {ptype} is unknown", field="ptpip.type")
    return cls.unpack(bytes(body))


def unpack_whole(buf: bytes | memoryview) -> Packet:
    """Decode one whole packet whose length field must equal ``len(buf)``."""
    length, ptype = read_header(buf)
    if length != len(buf):
        raise PTPProtocolError(
            f"PTP/IP length field says {length} bytes, {len(buf)} were given",
            field="ptpip.length",
        )
    return unpack_packet(ptype, bytes(buf[PACKET_HEADER_SIZE:]))


__all__ = [
    "MAX_CONTROL_PACKET",
    "PACKET_HEADER_SIZE",
    "PTPIP_VERSION",
    "UNKNOWN_LENGTH",
    "Cancel",
    "Data",
    "DataPhase",
    "EndData",
    "Event",
    "InitCommandAck",
    "InitCommandRequest",
    "InitEventAck",
    "InitEventRequest",
    "InitFail",
    "OperationRequest",
    "OperationResponse",
    "Packet",
    "PacketType",
    "ProbeRequest",
    "ProbeResponse",
    "StartData",
    "pack_packet",
    "read_header",
    "unpack_packet",
    "unpack_whole",
]

"""PTP wire codec: datatypes, containers and datasets of ISO 15740.

Everything here is a pure function of bytes. Parsing is strict about what the
specification fixes (a length or count that runs past the buffer, a container length
that disagrees with the bytes received, an unknown form flag) and raises
:class:`~drivers.ptp.errors.PTPProtocolError` naming the field; it never lets
``IndexError`` or ``struct.error`` escape. It is lenient where real devices differ
harmlessly: bytes after the last dataset field (vendor padding) are ignored, a string
without its terminating NUL is accepted, and codes outside the standard tables stay
plain integers.

References: ISO 15740:2013 (PTP 1.1) section 5.3 (datatypes), 5.5 (datasets),
USB Still Image Capture Device Definition 1.0 section 7 (containers).
"""

from __future__ import annotations

import dataclasses
import logging
import struct
from collections.abc import Sequence
from typing import Any, ClassVar, Self

from drivers.ptp.constants import ARRAY_FLAG, ContainerType, DataType
from drivers.ptp.errors import PTPProtocolError

# struct formats of the fixed-size scalar types; the 128-bit types are handled apart
_SCALAR: dict[int, str] = {
    DataType.INT8: "<b",
    DataType.UINT8: "<B",
    DataType.INT16: "<h",
    DataType.UINT16: "<H",
    DataType.INT32: "<i",
    DataType.UINT32: "<I",
    DataType.INT64: "<q",
    DataType.UINT64: "<Q",
}
_WIDE = {DataType.INT128: True, DataType.UINT128: False}  # value: signed
_STRUCTS = {code: struct.Struct(fmt) for code, fmt in _SCALAR.items()}

#: longest PTP string in UTF-16 code units, counting the terminating NUL
MAX_STRING_UNITS = 255
CONTAINER_HEADER_SIZE = 12
MAX_PARAMS = 5
_HEADER = struct.Struct("<IHHI")


def element_size(dtype: int) -> int:
    """Size in bytes of one value of scalar datatype ``dtype``."""
    if dtype in _STRUCTS:
        return _STRUCTS[dtype].size
    if dtype in _WIDE:
        return 16
    raise PTPProtocolError(f"datatype 0x{dtype:04X} is not a scalar PTP type", field="datatype")


def _check_dtype(dtype: int, field: str) -> None:
    base = dtype & ~ARRAY_FLAG if dtype & ARRAY_FLAG and dtype != DataType.STR else dtype
    if dtype != DataType.STR and base not in _STRUCTS and base not in _WIDE:
        raise PTPProtocolError(f"{field}: unknown PTP datatype 0x{dtype:04X}", field=field)


# --------------------------------------------------------------------------- packing


def _pack_scalar(dtype: int, value: int, field: str) -> bytes:
    if isinstance(value, bool) or not isinstance(value, int):
        raise PTPProtocolError(
            f"{field}: expected an integer for datatype 0x{dtype:04X}, got {value!r}",
            field=field,
        )
    if dtype in _WIDE:
        signed = _WIDE[dtype]
        try:
            return value.to_bytes(16, "little", signed=signed)
        except OverflowError:
            raise PTPProtocolError(
                f"{field}: {value} does not fit a 128-bit {'signed' if signed else 'unsigned'} "
                "integer",
                field=field,
            ) from None
    try:
        return _STRUCTS[dtype].pack(value)
    except struct.error:
        raise PTPProtocolError(
            f"{field}: {value} is out of range for datatype 0x{dtype:04X}", field=field
        ) from None


def utf16le(s: str, field: str) -> bytes:
    """``s`` as UTF-16LE code units; a lone surrogate (which UTF-16 cannot carry) is refused."""
    try:
        return s.encode("utf-16-le")
    except UnicodeEncodeError as exc:
        raise PTPProtocolError(
            f"{field}: {s[exc.start : exc.end]!r} at position {exc.start} is a lone "
            "surrogate, which UTF-16 cannot encode; use valid Unicode",
            field=field,
        ) from None


def pack_string(s: str, *, field: str = "string") -> bytes:
    """Encode a PTP string: u8 unit count including the NUL, then UCS-2LE units.

    The empty string is the single byte ``0x00``.
    """
    if not s:
        return b"\x00"
    if "\x00" in s:
        raise PTPProtocolError(f"{field}: a PTP string cannot hold a NUL character", field=field)
    units = utf16le(s, field) + b"\x00\x00"
    count = len(units) // 2
    if count > MAX_STRING_UNITS:
        raise PTPProtocolError(
            f"{field}: {len(s)} characters is longer than a PTP string allows "
            f"({MAX_STRING_UNITS - 1})",
            field=field,
        )
    return bytes([count]) + units


def pack_value(dtype: int, value: Any, *, field: str = "value") -> bytes:
    """Encode ``value`` as PTP datatype ``dtype`` (scalar, array or string)."""
    _check_dtype(dtype, field)
    if dtype == DataType.STR:
        if not isinstance(value, str):
            raise PTPProtocolError(f"{field}: expected a string, got {value!r}", field=field)
        return pack_string(value, field=field)
    if dtype & ARRAY_FLAG:
        base = dtype & ~ARRAY_FLAG
        if base == DataType.UINT8 and isinstance(value, (bytes, bytearray, memoryview)):
            return struct.pack("<I", len(value)) + bytes(value)
        if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
            raise PTPProtocolError(f"{field}: expected a sequence, got {value!r}", field=field)
        parts = [struct.pack("<I", len(value))]
        parts += [_pack_scalar(base, v, f"{field}[{i}]") for i, v in enumerate(value)]
        return b"".join(parts)
    return _pack_scalar(dtype, value, field)


# --------------------------------------------------------------------------- parsing


class Reader:
    """Sequential, bounds-checked reader over a buffer.

    Every read names the field it is reading; running past the end raises
    :class:`PTPProtocolError` with that name and the byte offset.

    Parameters
    ----------
    buf : bytes-like
        What to read.
    what : str
        Name of the structure being parsed, for messages (``"DeviceInfo"``).
    """

    def __init__(self, buf: bytes | bytearray | memoryview, *, what: str = "dataset") -> None:
        self.buf = memoryview(buf).cast("B") if not isinstance(buf, bytes) else memoryview(buf)
        self.offset = 0
        self.what = what

    def remaining(self) -> int:
        """Bytes left after the current offset."""
        return len(self.buf) - self.offset

    def take(self, n: int, field: str) -> memoryview:
        """Take ``n`` raw bytes."""
        if n < 0 or n > self.remaining():
            raise PTPProtocolError(
                f"{self.what}.{field}: needs {n} bytes at offset {self.offset}, "
                f"only {self.remaining()} remain",
                field=field,
            )
        view = self.buf[self.offset : self.offset + n]
        self.offset += n
        return view

    def scalar(self, dtype: int, field: str) -> int:
        """Read one integer of scalar datatype ``dtype``."""
        if dtype in _WIDE:
            return int.from_bytes(self.take(16, field), "little", signed=_WIDE[dtype])
        st = _STRUCTS.get(dtype)
        if st is None:
            raise PTPProtocolError(
                f"{self.what}.{field}: 0x{dtype:04X} is not a scalar PTP datatype", field=field
            )
        return st.unpack(self.take(st.size, field))[0]

    def u8(self, field: str) -> int:
        """Read a UINT8."""
        return self.scalar(DataType.UINT8, field)

    def u16(self, field: str) -> int:
        """Read a UINT16."""
        return self.scalar(DataType.UINT16, field)

    def u32(self, field: str) -> int:
        """Read a UINT32."""
        return self.scalar(DataType.UINT32, field)

    def u64(self, field: str) -> int:
        """Read a UINT64."""
        return self.scalar(DataType.UINT64, field)

    def string(self, field: str) -> str:
        """Read a PTP string (u8 count of UCS-2 units including NUL, then the units)."""
        count = self.u8(f"{field}.length")
        if count == 0:
            return ""
        raw = bytes(self.take(2 * count, field))
        # Devices sometimes omit the NUL or pad with several: cut at the first NUL unit.
        for i in range(0, len(raw), 2):
            if raw[i] == 0 and raw[i + 1] == 0:
                raw = raw[:i]
                break
        return raw.decode("utf-16-le", errors="replace")

    def array(self, dtype: int, field: str) -> tuple[int, ...]:
        """Read a PTP array of scalar ``dtype``: u32 count, then the elements."""
        count = self.u32(f"{field}.count")
        size = element_size(dtype)
        if count * size > self.remaining():
            raise PTPProtocolError(
                f"{self.what}.{field}: count {count} needs {count * size} bytes at offset "
                f"{self.offset}, only {self.remaining()} remain",
                field=f"{field}.count",
            )
        if dtype in _WIDE:
            return tuple(self.scalar(dtype, f"{field}[{i}]") for i in range(count))
        data = self.take(count * size, field)
        return struct.unpack(f"<{count}{_SCALAR[dtype][1]}", data)

    def value(self, dtype: int, field: str) -> Any:
        """Read a value of any PTP datatype."""
        _check_dtype(dtype, f"{self.what}.{field}")
        if dtype == DataType.STR:
            return self.string(field)
        if dtype & ARRAY_FLAG:
            return self.array(dtype & ~ARRAY_FLAG, field)
        return self.scalar(dtype, field)


def unpack_value(
    dtype: int, buf: bytes | memoryview, offset: int = 0, *, field: str = "value"
) -> tuple[Any, int]:
    """Decode one value of datatype ``dtype`` at ``offset``; return it and the next offset."""
    r = Reader(buf, what="value")
    r.offset = offset
    return r.value(dtype, field), r.offset


def unpack_string(
    buf: bytes | memoryview, offset: int = 0, *, field: str = "string"
) -> tuple[str, int]:
    """Decode one PTP string at ``offset``; return it and the next offset."""
    return unpack_value(DataType.STR, buf, offset, field=field)


# --------------------------------------------------------------------------- containers


@dataclasses.dataclass(frozen=True)
class Container:
    """A PTP-over-USB container (command, data, response or event).

    Command, response and event containers carry up to five u32 parameters; a data
    container carries a payload. ``pack`` writes the length field from the content.
    """

    type: int
    code: int
    transaction_id: int
    params: tuple[int, ...] = ()
    payload: bytes = b""

    def __post_init__(self) -> None:
        if self.type != ContainerType.DATA and len(self.params) > MAX_PARAMS:
            raise PTPProtocolError(
                f"a container carries at most {MAX_PARAMS} parameters, got {len(self.params)}",
                field="params",
            )

    def pack(self) -> bytes:
        """Encode the whole container."""
        if self.type == ContainerType.DATA:
            body = bytes(self.payload)
        else:
            body = b"".join(_pack_scalar(DataType.UINT32, p, "param") for p in self.params)
        length = CONTAINER_HEADER_SIZE + len(body)
        try:
            head = _HEADER.pack(length, self.type, self.code, self.transaction_id)
        except struct.error:
            raise PTPProtocolError(
                f"container header out of range: type={self.type} code={self.code} "
                f"transaction_id={self.transaction_id}",
                field="header",
            ) from None
        return head + body

    @staticmethod
    def header(buf: bytes | memoryview) -> tuple[int, int, int, int]:
        """Decode the first 12 bytes: ``(length, type, code, transaction_id)``.

        For streaming a large data phase: read the header, then the payload in chunks.
        """
        if len(buf) < CONTAINER_HEADER_SIZE:
            raise PTPProtocolError(
                f"container header needs {CONTAINER_HEADER_SIZE} bytes, got {len(buf)}",
                field="container.header",
            )
        length, ctype, code, tid = _HEADER.unpack_from(buf, 0)
        if ctype not in (1, 2, 3, 4):
            raise PTPProtocolError(
                f"container type {ctype} is not command, data, response or event",
                field="container.type",
            )
        if length < CONTAINER_HEADER_SIZE:
            raise PTPProtocolError(
                f"container length {length} is shorter than its own header",
                field="container.length",
            )
        return length, ctype, code, tid

    @classmethod
    def unpack(cls, buf: bytes | memoryview) -> Self:
        """Decode one whole container; its length field must equal ``len(buf)``."""
        length, ctype, code, tid = cls.header(buf)
        if length != len(buf):
            raise PTPProtocolError(
                f"container length field says {length} bytes, {len(buf)} were received",
                field="container.length",
            )
        body = bytes(buf[CONTAINER_HEADER_SIZE:])
        if ctype == ContainerType.DATA:
            return cls(ctype, code, tid, (), body)
        if len(body) % 4 or len(body) > 4 * MAX_PARAMS:
            raise PTPProtocolError(
                f"{ContainerType(ctype).name.lower()} container has {len(body)} parameter "
                f"bytes; expected 0 to {4 * MAX_PARAMS} in steps of 4",
                field="container.params",
            )
        params = struct.unpack(f"<{len(body) // 4}I", body)
        return cls(ctype, code, tid, params, b"")


# --------------------------------------------------------------------------- datasets

_STR = DataType.STR
_AU16 = DataType.AUINT16


class _Dataset:
    """Datasets made of a fixed list of typed fields (ISO 15740 section 5.5)."""

    _FIELDS: ClassVar[tuple[tuple[str, int], ...]] = ()

    def pack(self) -> bytes:
        """Encode the dataset."""
        return b"".join(
            pack_value(dtype, getattr(self, name), field=f"{type(self).__name__}.{name}")
            for name, dtype in self._FIELDS
        )

    @classmethod
    def unpack(cls, buf: bytes | memoryview) -> Self:
        """Decode the dataset; trailing bytes after the last field are ignored."""
        r = Reader(buf, what=cls.__name__)
        values = {name: r.value(dtype, name) for name, dtype in cls._FIELDS}
        return cls(**values)


@dataclasses.dataclass(frozen=True)
class DeviceInfo(_Dataset):
    """DeviceInfo dataset (ISO 15740 5.5.1)."""

    standard_version: int = 100
    vendor_extension_id: int = 0
    vendor_extension_version: int = 0
    vendor_extension_desc: str = ""
    functional_mode: int = 0
    operations_supported: tuple[int, ...] = ()
    events_supported: tuple[int, ...] = ()
    device_properties_supported: tuple[int, ...] = ()
    capture_formats: tuple[int, ...] = ()
    image_formats: tuple[int, ...] = ()
    manufacturer: str = ""
    model: str = ""
    device_version: str = ""
    serial_number: str = ""

    _FIELDS: ClassVar[tuple[tuple[str, int], ...]] = (
        ("standard_version", DataType.UINT16),
        ("vendor_extension_id", DataType.UINT32),
        ("vendor_extension_version", DataType.UINT16),
        ("vendor_extension_desc", _STR),
        ("functional_mode", DataType.UINT16),
        ("operations_supported", _AU16),
        ("events_supported", _AU16),
        ("device_properties_supported", _AU16),
        ("capture_formats", _AU16),
        ("image_formats", _AU16),
        ("manufacturer", _STR),
        ("model", _STR),
        ("device_version", _STR),
        ("serial_number", _STR),
    )


@dataclasses.dataclass(frozen=True)
class StorageInfo(_Dataset):
    """StorageInfo dataset (ISO 15740 5.5.3)."""

    storage_type: int = 0
    filesystem_type: int = 0
    access_capability: int = 0
    max_capacity: int = 0
    free_space_in_bytes: int = 0
    free_space_in_images: int = 0
    storage_description: str = ""
    volume_label: str = ""

    _FIELDS: ClassVar[tuple[tuple[str, int], ...]] = (
        ("storage_type", DataType.UINT16),
        ("filesystem_type", DataType.UINT16),
        ("access_capability", DataType.UINT16),
        ("max_capacity", DataType.UINT64),
        ("free_space_in_bytes", DataType.UINT64),
        ("free_space_in_images", DataType.UINT32),
        ("storage_description", _STR),
        ("volume_label", _STR),
    )


@dataclasses.dataclass(frozen=True)
class ObjectInfo(_Dataset):
    """ObjectInfo dataset (ISO 15740 5.5.2).

    ``object_compressed_size`` is a u32: devices report 0xFFFFFFFF for objects of
    4 GiB or more. Dates are PTP date-time strings (``YYYYMMDDThhmmss[.s]``).

    :meth:`unpack` is strict about the 52-byte fixed part and lenient about the four
    strings after it: real responders send ObjectInfo that ends after the fixed part or
    lacks the Keywords string, and libgphoto2 (``ptp-pack.c`` ``ptp_unpack_OI``) checks
    only the fixed part's length. Missing strings read as empty; the first such dataset
    is logged once.
    """

    storage_id: int = 0
    object_format: int = 0
    protection_status: int = 0
    object_compressed_size: int = 0
    thumb_format: int = 0
    thumb_compressed_size: int = 0
    thumb_pix_width: int = 0
    thumb_pix_height: int = 0
    image_pix_width: int = 0
    image_pix_height: int = 0
    image_bit_depth: int = 0
    parent_object: int = 0
    association_type: int = 0
    association_desc: int = 0
    sequence_number: int = 0
    filename: str = ""
    capture_date: str = ""
    modification_date: str = ""
    keywords: str = ""

    _FIELDS: ClassVar[tuple[tuple[str, int], ...]] = (
        ("storage_id", DataType.UINT32),
        ("object_format", DataType.UINT16),
        ("protection_status", DataType.UINT16),
        ("object_compressed_size", DataType.UINT32),
        ("thumb_format", DataType.UINT16),
        ("thumb_compressed_size", DataType.UINT32),
        ("thumb_pix_width", DataType.UINT32),
        ("thumb_pix_height", DataType.UINT32),
        ("image_pix_width", DataType.UINT32),
        ("image_pix_height", DataType.UINT32),
        ("image_bit_depth", DataType.UINT32),
        ("parent_object", DataType.UINT32),
        ("association_type", DataType.UINT16),
        ("association_desc", DataType.UINT32),
        ("sequence_number", DataType.UINT32),
        ("filename", _STR),
        ("capture_date", _STR),
        ("modification_date", _STR),
        ("keywords", _STR),
    )

    #: bytes before the first string
    FIXED_SIZE: ClassVar[int] = 52

    @classmethod
    def unpack(cls, buf: bytes | memoryview) -> Self:
        """Decode: the fixed part strictly, the trailing strings leniently (see class doc)."""
        r = Reader(buf, what=cls.__name__)
        fields = cls._FIELDS
        values: dict[str, Any] = {}
        strings = [(n, d) for n, d in fields if d == _STR]
        for name, dtype in fields:
            if dtype == _STR:
                break
            values[name] = r.value(dtype, name)
        missing = []
        for name, _ in strings:
            if r.remaining() == 0:
                missing.append(name)
                continue
            start = r.offset
            try:
                values[name] = r.string(name)
            except PTPProtocolError:
                r.offset = start
                missing.append(name)
                r.offset = len(r.buf)
        if missing:
            _note_short_object_info(missing)
        return cls(**values)


_short_object_info_noted = False


def _note_short_object_info(missing: list[str]) -> None:
    global _short_object_info_noted
    if not _short_object_info_noted:
        _short_object_info_noted = True
        logging.getLogger("drivers.ptp.codec").warning(
            "the camera sent ObjectInfo without %s; reading them as empty (logged once)",
            ", ".join(missing),
        )


@dataclasses.dataclass(frozen=True)
class RangeForm:
    """DevicePropDesc range form (form flag 1): minimum, maximum, step."""

    minimum: Any
    maximum: Any
    step: Any


@dataclasses.dataclass(frozen=True)
class EnumForm:
    """DevicePropDesc enumeration form (form flag 2): the allowed values."""

    values: tuple[Any, ...]


FORM_NONE, FORM_RANGE, FORM_ENUM = 0, 1, 2
GET_ONLY, GET_SET = 0, 1


@dataclasses.dataclass(frozen=True)
class DevicePropDesc:
    """DevicePropDesc dataset (ISO 15740 5.5.4).

    Attributes
    ----------
    code : int
        Property code (e.g. 0x500D ExposureTime).
    datatype : int
        PTP datatype of the values.
    get_set : int
        0 read-only, 1 settable.
    factory_default, current_value : Any
        Values of ``datatype``.
    form : RangeForm or EnumForm or None
        What values the device allows.
    """

    code: int
    datatype: int
    get_set: int
    factory_default: Any
    current_value: Any
    form: RangeForm | EnumForm | None = None

    @property
    def allowed(self) -> tuple[Any, ...] | None:
        """The allowed values as a tuple, for an enumeration or a finite range."""
        if isinstance(self.form, EnumForm):
            return self.form.values
        if isinstance(self.form, RangeForm) and isinstance(self.form.step, int):
            lo, hi, step = self.form.minimum, self.form.maximum, self.form.step
            if step > 0 and (hi - lo) // step < 1_000_000:
                return tuple(range(lo, hi + 1, step))
        return None

    def pack(self) -> bytes:
        """Encode the dataset."""
        dt, name = self.datatype, "DevicePropDesc"
        out = [
            pack_value(DataType.UINT16, self.code, field=f"{name}.code"),
            pack_value(DataType.UINT16, dt, field=f"{name}.datatype"),
            pack_value(DataType.UINT8, self.get_set, field=f"{name}.get_set"),
            pack_value(dt, self.factory_default, field=f"{name}.factory_default"),
            pack_value(dt, self.current_value, field=f"{name}.current_value"),
        ]
        if self.form is None:
            out.append(b"\x00")
        elif isinstance(self.form, RangeForm):
            out.append(b"\x01")
            for part in ("minimum", "maximum", "step"):
                out.append(pack_value(dt, getattr(self.form, part), field=f"{name}.{part}"))
        else:
            values = self.form.values
            if len(values) > 0xFFFF:
                raise PTPProtocolError(
                    f"{name}: an enumeration holds at most 65535 values, got {len(values)}",
                    field=f"{name}.enum.count",
                )
            out.append(b"\x02" + struct.pack("<H", len(values)))
            out += [pack_value(dt, v, field=f"{name}.enum[{i}]") for i, v in enumerate(values)]
        return b"".join(out)

    @classmethod
    def unpack(cls, buf: bytes | memoryview) -> Self:
        """Decode the dataset; trailing bytes after the form are ignored."""
        r = Reader(buf, what="DevicePropDesc")
        code = r.u16("code")
        dt = r.u16("datatype")
        get_set = r.u8("get_set")
        default = r.value(dt, "factory_default")
        current = r.value(dt, "current_value")
        form: RangeForm | EnumForm | None
        if r.remaining() == 0:
            form = None  # some devices omit the form flag of form-less properties
        else:
            flag = r.u8("form_flag")
            if flag == FORM_NONE:
                form = None
            elif flag == FORM_RANGE:
                form = RangeForm(
                    r.value(dt, "range.minimum"),
                    r.value(dt, "range.maximum"),
                    r.value(dt, "range.step"),
                )
            elif flag == FORM_ENUM:
                count = r.u16("enum.count")
                form = EnumForm(tuple(r.value(dt, f"enum[{i}]") for i in range(count)))
            else:
                raise PTPProtocolError(
                    f"DevicePropDesc.form_flag: {flag} is not 0 (none), 1 (range) or 2 (enum)",
                    field="form_flag",
                )
        return cls(code, dt, get_set, default, current, form)


def pack_params(params: Sequence[int]) -> bytes:
    """Encode operation parameters as consecutive u32 values."""
    return b"".join(_pack_scalar(DataType.UINT32, p, f"param[{i}]") for i, p in enumerate(params))


__all__ = [
    "CONTAINER_HEADER_SIZE",
    "FORM_ENUM",
    "FORM_NONE",
    "FORM_RANGE",
    "GET_ONLY",
    "GET_SET",
    "MAX_PARAMS",
    "MAX_STRING_UNITS",
    "Container",
    "DeviceInfo",
    "DevicePropDesc",
    "EnumForm",
    "ObjectInfo",
    "RangeForm",
    "Reader",
    "StorageInfo",
    "element_size",
    "pack_params",
    "pack_string",
    "pack_value",
    "unpack_string",
    "unpack_value",
]

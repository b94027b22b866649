"""Code tables of ISO 15740 (PTP 1.1) used on the wire.

Values are :class:`enum.IntEnum` members; codes a device sends that are not listed
here stay plain ``int`` (see :func:`name_of`), so a vendor code never breaks parsing.
Source: ISO 15740:2013 tables; libgphoto2 ``camlibs/ptp2/ptp.h`` for cross-checks.
"""

from __future__ import annotations

import enum


class ContainerType(enum.IntEnum):
    """USB container types (PTP over USB, still image class spec, section 7)."""

    COMMAND = 1
    DATA = 2
    RESPONSE = 3
    EVENT = 4


class OperationCode(enum.IntEnum):
    """Standard operation codes."""

    GET_DEVICE_INFO = 0x1001
    OPEN_SESSION = 0x1002
    CLOSE_SESSION = 0x1003
    GET_STORAGE_IDS = 0x1004
    GET_STORAGE_INFO = 0x1005
    GET_NUM_OBJECTS = 0x1006
    GET_OBJECT_HANDLES = 0x1007
    GET_OBJECT_INFO = 0x1008
    GET_OBJECT = 0x1009
    GET_THUMB = 0x100A
    DELETE_OBJECT = 0x100B
    SEND_OBJECT_INFO = 0x100C
    SEND_OBJECT = 0x100D
    INITIATE_CAPTURE = 0x100E
    FORMAT_STORE = 0x100F
    RESET_DEVICE = 0x1010
    SELF_TEST = 0x1011
    SET_OBJECT_PROTECTION = 0x1012
    POWER_DOWN = 0x1013
    GET_DEVICE_PROP_DESC = 0x1014
    GET_DEVICE_PROP_VALUE = 0x1015
    SET_DEVICE_PROP_VALUE = 0x1016
    RESET_DEVICE_PROP_VALUE = 0x1017
    TERMINATE_OPEN_CAPTURE = 0x1018
    MOVE_OBJECT = 0x1019
    COPY_OBJECT = 0x101A
    GET_PARTIAL_OBJECT = 0x101B
    INITIATE_OPEN_CAPTURE = 0x101C


class ResponseCode(enum.IntEnum):
    """Standard response codes."""

    UNDEFINED = 0x2000
    OK = 0x2001
    GENERAL_ERROR = 0x2002
    SESSION_NOT_OPEN = 0x2003
    INVALID_TRANSACTION_ID = 0x2004
    OPERATION_NOT_SUPPORTED = 0x2005
    PARAMETER_NOT_SUPPORTED = 0x2006
    INCOMPLETE_TRANSFER = 0x2007
    INVALID_STORAGE_ID = 0x2008
    INVALID_OBJECT_HANDLE = 0x2009
    DEVICE_PROP_NOT_SUPPORTED = 0x200A
    INVALID_OBJECT_FORMAT_CODE = 0x200B
    STORE_FULL = 0x200C
    OBJECT_WRITE_PROTECTED = 0x200D
    STORE_READ_ONLY = 0x200E
    ACCESS_DENIED = 0x200F
    NO_THUMBNAIL_PRESENT = 0x2010
    SELF_TEST_FAILED = 0x2011
    PARTIAL_DELETION = 0x2012
    STORE_NOT_AVAILABLE = 0x2013
    SPECIFICATION_BY_FORMAT_UNSUPPORTED = 0x2014
    NO_VALID_OBJECT_INFO = 0x2015
    INVALID_CODE_FORMAT = 0x2016
    UNKNOWN_VENDOR_CODE = 0x2017
    CAPTURE_ALREADY_TERMINATED = 0x2018
    DEVICE_BUSY = 0x2019
    INVALID_PARENT_OBJECT = 0x201A
    INVALID_DEVICE_PROP_FORMAT = 0x201B
    INVALID_DEVICE_PROP_VALUE = 0x201C
    INVALID_PARAMETER = 0x201D
    SESSION_ALREADY_OPEN = 0x201E
    TRANSACTION_CANCELLED = 0x201F
    SPECIFICATION_OF_DESTINATION_UNSUPPORTED = 0x2020


class EventCode(enum.IntEnum):
    """Standard event codes."""

    UNDEFINED = 0x4000
    CANCEL_TRANSACTION = 0x4001
    OBJECT_ADDED = 0x4002
    OBJECT_REMOVED = 0x4003
    STORE_ADDED = 0x4004
    STORE_REMOVED = 0x4005
    DEVICE_PROP_CHANGED = 0x4006
    OBJECT_INFO_CHANGED = 0x4007
    DEVICE_INFO_CHANGED = 0x4008
    REQUEST_OBJECT_TRANSFER = 0x4009
    STORE_FULL = 0x400A
    DEVICE_RESET = 0x400B
    STORAGE_INFO_CHANGED = 0x400C
    CAPTURE_COMPLETE = 0x400D
    UNREPORTED_STATUS = 0x400E


class PropertyCode(enum.IntEnum):
    """Standard device property codes."""

    UNDEFINED = 0x5000
    BATTERY_LEVEL = 0x5001
    FUNCTIONAL_MODE = 0x5002
    IMAGE_SIZE = 0x5003
    COMPRESSION_SETTING = 0x5004
    WHITE_BALANCE = 0x5005
    RGB_GAIN = 0x5006
    F_NUMBER = 0x5007
    FOCAL_LENGTH = 0x5008
    FOCUS_DISTANCE = 0x5009
    FOCUS_MODE = 0x500A
    EXPOSURE_METERING_MODE = 0x500B
    FLASH_MODE = 0x500C
    EXPOSURE_TIME = 0x500D
    EXPOSURE_PROGRAM_MODE = 0x500E
    EXPOSURE_INDEX = 0x500F
    EXPOSURE_BIAS_COMPENSATION = 0x5010
    DATE_TIME = 0x5011
    CAPTURE_DELAY = 0x5012
    STILL_CAPTURE_MODE = 0x5013
    CONTRAST = 0x5014
    SHARPNESS = 0x5015
    DIGITAL_ZOOM = 0x5016
    EFFECT_MODE = 0x5017
    BURST_NUMBER = 0x5018
    BURST_INTERVAL = 0x5019
    TIMELAPSE_NUMBER = 0x501A
    TIMELAPSE_INTERVAL = 0x501B
    FOCUS_METERING_MODE = 0x501C
    UPLOAD_URL = 0x501D
    ARTIST = 0x501E
    COPYRIGHT_INFO = 0x501F


class ObjectFormat(enum.IntEnum):
    """Object format codes (ancillary 0x30xx, image 0x38xx)."""

    UNDEFINED = 0x3000
    ASSOCIATION = 0x3001
    SCRIPT = 0x3002
    EXECUTABLE = 0x3003
    TEXT = 0x3004
    HTML = 0x3005
    DPOF = 0x3006
    AIFF = 0x3007
    WAV = 0x3008
    MP3 = 0x3009
    AVI = 0x300A
    MPEG = 0x300B
    ASF = 0x300C
    UNDEFINED_IMAGE = 0x3800
    EXIF_JPEG = 0x3801
    TIFF_EP = 0x3802
    FLASHPIX = 0x3803
    BMP = 0x3804
    CIFF = 0x3805
    GIF = 0x3807
    JFIF = 0x3808
    PCD = 0x3809
    PICT = 0x380A
    PNG = 0x380B
    TIFF = 0x380D
    TIFF_IT = 0x380E
    JP2 = 0x380F
    JPX = 0x3810
    DNG = 0x3811


class DataType(enum.IntEnum):
    """Datatype codes of DevicePropDesc and property values."""

    UNDEFINED = 0x0000
    INT8 = 0x0001
    UINT8 = 0x0002
    INT16 = 0x0003
    UINT16 = 0x0004
    INT32 = 0x0005
    UINT32 = 0x0006
    INT64 = 0x0007
    UINT64 = 0x0008
    INT128 = 0x0009
    UINT128 = 0x000A
    AINT8 = 0x4001
    AUINT8 = 0x4002
    AINT16 = 0x4003
    AUINT16 = 0x4004
    AINT32 = 0x4005
    AUINT32 = 0x4006
    AINT64 = 0x4007
    AUINT64 = 0x4008
    AINT128 = 0x4009
    AUINT128 = 0x400A
    STR = 0xFFFF


#: flag that turns an element datatype into its array datatype
ARRAY_FLAG = 0x4000

# Still-image class requests on the control endpoint (USB still image class 1.0, 5.2).
CANCEL_REQUEST = 0x64
GET_EXTENDED_EVENT_DATA = 0x65
DEVICE_RESET_REQUEST = 0x66
GET_DEVICE_STATUS = 0x67

#: StorageID that means "the device chooses" for InitiateCapture
DEFAULT_STORAGE = 0x00000000
#: ObjectHandle/parent value meaning "all" or "root" in GetObjectHandles
ALL = 0xFFFFFFFF

_TABLES: tuple[type[enum.IntEnum], ...] = (
    OperationCode,
    ResponseCode,
    EventCode,
    PropertyCode,
    ObjectFormat,
)


def name_of(code: int) -> str:
    """Human name of any PTP code, e.g. ``DeviceBusy (0x2019)`` or ``0x9201``."""
    for table in _TABLES:
        try:
            member = table(code)
        except ValueError:
            continue
        words = "".join(w.capitalize() for w in member.name.split("_"))
        return f"{words} (0x{code:04X})"
    return f"0x{code:04X}"

"""The simulated memory card: one storage, a DCF folder tree, objects with real ObjectInfo.

Layout as a camera writes it (DCF): ``DCIM`` (association, handle 1) holding
``100HDRIG`` (association, handle 2) holding the files. Handles are never reused, so a
stale handle after DeleteObject is answered InvalidObjectHandle, as on real bodies.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import hashlib
import struct
import threading

from drivers.ptp.codec import ObjectInfo, StorageInfo
from drivers.ptp.constants import ObjectFormat

STORAGE_ID = 0x00010001
#: ISO 15740 StorageType 0x0004 removable RAM (a memory card), FilesystemType 0x0002
#: generic hierarchical (DCF), AccessCapability 0x0000 read-write
_STORAGE_TYPE, _FS_TYPE, _ACCESS_RW = 0x0004, 0x0002, 0x0000
ASSOCIATION_GENERIC_FOLDER = 0x0001
DCIM_HANDLE, FOLDER_HANDLE = 1, 2
ROOT_PARENT = 0x00000000  # ObjectInfo.parent_object of objects in the storage root
ALL_HANDLES = 0xFFFFFFFF


@dataclasses.dataclass
class CardObject:
    """One object on the card (a folder or a file)."""

    handle: int
    parent: int
    filename: str
    object_format: int
    data: bytes = b""
    thumbnail: bytes | None = None
    captured_at: str = ""
    sequence_number: int = 0
    #: 0 for an object held in camera RAM (Canon PC transfer, Nikon SDRAM)
    storage_id: int = STORAGE_ID

    @property
    def is_folder(self) -> bool:
        """True for an association (folder)."""
        return self.object_format == ObjectFormat.ASSOCIATION

    def info(self) -> ObjectInfo:
        """The ObjectInfo dataset the camera reports for this object."""
        width, height, depth = image_size(self.data, self.object_format)
        tw, th, _ = image_size(self.thumbnail or b"", ObjectFormat.EXIF_JPEG)
        return ObjectInfo(
            storage_id=self.storage_id,
            object_format=self.object_format,
            protection_status=0,
            object_compressed_size=min(len(self.data), 0xFFFFFFFF),
            thumb_format=ObjectFormat.EXIF_JPEG if self.thumbnail else 0,
            thumb_compressed_size=len(self.thumbnail or b""),
            thumb_pix_width=tw,
            thumb_pix_height=th,
            image_pix_width=width,
            image_pix_height=height,
            image_bit_depth=depth,
            parent_object=self.parent,
            association_type=ASSOCIATION_GENERIC_FOLDER if self.is_folder else 0,
            association_desc=0,
            sequence_number=self.sequence_number,
            filename=self.filename,
            capture_date=self.captured_at,
            modification_date=self.captured_at,
            keywords="",
        )


def image_size(data: bytes, object_format: int) -> tuple[int, int, int]:
    """Width, height and bit depth read from a JPEG SOF or a TIFF/DNG IFD0 (0s if unknown)."""
    try:
        if object_format == ObjectFormat.EXIF_JPEG and data[:2] == b"\xff\xd8":
            return _jpeg_size(data)
        if object_format in (ObjectFormat.TIFF, ObjectFormat.DNG) and data[:2] in (b"II", b"MM"):
            return _tiff_size(data)
    except (struct.error, IndexError):
        pass
    return 0, 0, 0


def _jpeg_size(data: bytes) -> tuple[int, int, int]:
    i = 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:
            return 0, 0, 0
        marker = data[i + 1]
        seg = struct.unpack_from(">H", data, i + 2)[0]
        if marker in (0xC0, 0xC1, 0xC2):  # SOF0/1/2: precision, height, width, components
            precision, height, width, comps = struct.unpack_from(">BHHB", data, i + 4)
            return width, height, precision * comps
        i += 2 + seg
    return 0, 0, 0


def _tiff_size(data: bytes) -> tuple[int, int, int]:
    end = "<" if data[:2] == b"II" else ">"
    ifd = struct.unpack_from(end + "I", data, 4)[0]
    n = struct.unpack_from(end + "H", data, ifd)[0]
    found: dict[int, int] = {}
    for k in range(n):
        tag, typ, count = struct.unpack_from(end + "HHI", data, ifd + 2 + 12 * k)
        if tag in (256, 257, 258):
            fmt = "H" if typ == 3 else "I"
            found[tag] = struct.unpack_from(end + fmt, data, ifd + 2 + 12 * k + 8)[0]
            if tag == 258 and count > 1:  # BitsPerSample per channel, stored elsewhere
                off = struct.unpack_from(end + "I", data, ifd + 2 + 12 * k + 8)[0]
                found[tag] = sum(struct.unpack_from(end + f"{count}H", data, off))
    return found.get(256, 0), found.get(257, 0), found.get(258, 0)


class Card:
    """The camera's one storage (thread-safe).

    Parameters
    ----------
    capacity_bytes : int
        Card size; a capture that does not fit is refused with StoreFull.
    label : str
        Volume label.
    """

    def __init__(self, capacity_bytes: int = 32 * 1024**3, *, label: str = "HDRIG_SIM") -> None:
        self.capacity_bytes = int(capacity_bytes)
        self.label = label
        self._lock = threading.Lock()
        self._objects: dict[int, CardObject] = {
            DCIM_HANDLE: CardObject(DCIM_HANDLE, ROOT_PARENT, "DCIM", ObjectFormat.ASSOCIATION),
            FOLDER_HANDLE: CardObject(
                FOLDER_HANDLE, DCIM_HANDLE, "100HDRIG", ObjectFormat.ASSOCIATION
            ),
        }
        self._next_handle = FOLDER_HANDLE + 1

    @property
    def used_bytes(self) -> int:
        """Bytes taken by files."""
        with self._lock:
            return sum(len(o.data) for o in self._objects.values())

    @property
    def free_bytes(self) -> int:
        """Bytes still free."""
        return max(0, self.capacity_bytes - self.used_bytes)

    def storage_info(self, typical_file_bytes: int) -> StorageInfo:
        """The StorageInfo dataset (free images estimated from ``typical_file_bytes``)."""
        free = self.free_bytes
        return StorageInfo(
            storage_type=_STORAGE_TYPE,
            filesystem_type=_FS_TYPE,
            access_capability=_ACCESS_RW,
            max_capacity=self.capacity_bytes,
            free_space_in_bytes=free,
            free_space_in_images=min(0xFFFFFFFF, free // max(1, typical_file_bytes)),
            storage_description="SD card (simulated)",
            volume_label=self.label,
        )

    def add_file(
        self,
        filename: str,
        data: bytes,
        object_format: int,
        *,
        thumbnail: bytes | None = None,
        captured_at: str = "",
    ) -> CardObject:
        """Write a file into ``DCIM/100HDRIG`` and return its object."""
        with self._lock:
            handle = self._next_handle
            self._next_handle += 1
            obj = CardObject(
                handle,
                FOLDER_HANDLE,
                filename,
                object_format,
                bytes(data),
                thumbnail,
                captured_at,
                sequence_number=0,
            )
            self._objects[handle] = obj
            return obj

    def get(self, handle: int) -> CardObject | None:
        """The object with ``handle``, or None."""
        with self._lock:
            return self._objects.get(handle)

    def handles(self, object_format: int = 0, parent: int = 0) -> list[int]:
        """Handles as GetObjectHandles lists them (ISO 15740 10.4.7 parameter rules).

        ``parent`` 0 means every object in the storage, 0xFFFFFFFF the root level only,
        anything else the children of that folder. ``object_format`` 0 means any format.
        """
        with self._lock:
            out = []
            for h, o in sorted(self._objects.items()):
                if object_format and o.object_format != object_format:
                    continue
                if parent == ALL_HANDLES and o.parent != ROOT_PARENT:
                    continue
                if parent not in (0, ALL_HANDLES) and o.parent != parent:
                    continue
                out.append(h)
            return out

    def delete(self, handle: int, object_format: int = 0) -> int:
        """Delete one file, or every file when ``handle`` is 0xFFFFFFFF; return how many."""
        with self._lock:
            if handle == ALL_HANDLES:
                doomed = [
                    h
                    for h, o in self._objects.items()
                    if not o.is_folder and (not object_format or o.object_format == object_format)
                ]
            else:
                doomed = [handle] if handle in self._objects else []
            for h in doomed:
                del self._objects[h]
            return len(doomed)


def sha256_hex(data: bytes) -> str:
    """Hex SHA-256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


def ptp_datetime(when: _dt.datetime) -> str:
    """PTP date-time string ``YYYYMMDDThhmmss`` (ISO 15740 5.3.5)."""
    return when.strftime("%Y%m%dT%H%M%S")


__all__ = [
    "ALL_HANDLES",
    "DCIM_HANDLE",
    "FOLDER_HANDLE",
    "STORAGE_ID",
    "Card",
    "CardObject",
    "image_size",
    "ptp_datetime",
    "sha256_hex",
]

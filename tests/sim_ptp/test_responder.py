"""The responder's state machine, transport aside (``SimulatedCamera.execute``)."""

import hashlib
import struct
import threading

import pytest

from drivers.ptp.codec import (
    DeviceInfo,
    DevicePropDesc,
    EnumForm,
    ObjectInfo,
    StorageInfo,
    unpack_value,
)
from drivers.ptp.constants import DataType
from simulators.clock import Clock
from simulators.ptp import SimulatedCamera, TestPatternSource
from simulators.ptp.exposure import SHUTTER_CODES, shutter_code
from simulators.ptp.storage import FOLDER_HANDLE, STORAGE_ID
from simulators.world import World

OK, BUSY = 0x2001, 0x2019


class Session:
    def __init__(self, cam):
        self.cam, self.tid = cam, 0
        assert cam.execute(0x1002, 0, (1,)).code == OK

    def __call__(self, op, *params, data=None):
        self.tid += 1
        return self.cam.execute(op, self.tid, params, data)


@pytest.fixture
def s(cam):
    return Session(cam)


def events_until_complete(cam, limit=10):
    out = []
    for _ in range(limit):
        ev = cam.next_event(5.0)
        assert ev is not None, "the camera never sent CaptureComplete"
        out.append(ev)
        if ev[0] == 0x400D:
            return out
    raise AssertionError(out)


def test_device_info_outside_a_session(cam):
    r = cam.execute(0x1001, 0)
    info = DeviceInfo.unpack(r.data)
    assert r.code == OK
    assert (info.manufacturer, info.model, info.serial_number) == ("hdrig", "SimCam 1", "SIM0001")
    assert {0x1009, 0x100E, 0x101B, 0x100A, 0x100B} <= set(info.operations_supported)
    assert {0x4002, 0x400D} <= set(info.events_supported)
    assert {0x500D, 0x5007, 0x500F, 0x500E, 0x5004} <= set(info.device_properties_supported)


def test_session_rules(cam):
    assert cam.execute(0x1004, 1).code == 0x2003  # SessionNotOpen
    assert cam.execute(0x1002, 0, (0,)).code == 0x201D  # session id 0 is invalid
    assert cam.execute(0x1002, 0, (7,)).code == OK
    again = cam.execute(0x1002, 0, (9,))
    assert (again.code, again.params) == (0x201E, (7,))  # SessionAlreadyOpen, open id
    assert cam.execute(0x1004, 1).code == OK
    assert cam.execute(0x1004, 1).code == 0x2004  # repeated transaction id
    assert cam.execute(0x1004, 5).code == OK  # a gap is fine
    assert cam.execute(0x9999, 6).code == 0x2005  # OperationNotSupported
    assert cam.execute(0x1003, 7).code == OK
    assert not cam.session_open


def test_storage(s):
    ids = s(0x1004)
    assert unpack_value(DataType.AUINT32, ids.data)[0] == (STORAGE_ID,)
    info = StorageInfo.unpack(s(0x1005, STORAGE_ID).data)
    assert info.max_capacity == 32 * 1024**3 and info.free_space_in_bytes == info.max_capacity
    assert s(0x1005, 0x20001).code == 0x2008  # InvalidStorageID


def test_property_descs_are_real_enumerations(s):
    d = DevicePropDesc.unpack(s(0x1014, 0x500D).data)
    assert (d.datatype, d.get_set, d.current_value) == (DataType.UINT32, 1, shutter_code("1/125"))
    assert isinstance(d.form, EnumForm) and d.form.values == SHUTTER_CODES
    iso = DevicePropDesc.unpack(s(0x1014, 0x500F).data)
    assert iso.form.values[0] == 100 and iso.form.values[-1] == 12800
    mode = DevicePropDesc.unpack(s(0x1014, 0x500E).data)
    assert (mode.get_set, mode.current_value, mode.form.values) == (0, 1, (1,))
    assert s(0x1014, 0x5999).code == 0x200A  # DevicePropNotSupported


def test_set_property_value(s, cam):
    assert s(0x1016, 0x500D, data=struct.pack("<I", 40)).code == OK
    assert cam.settings.exposure_time_s == 0.004
    assert unpack_value(DataType.UINT32, s(0x1015, 0x500D).data)[0] == 40
    assert s(0x1016, 0x500D, data=struct.pack("<I", 41)).code == 0x201C  # not in the enum
    assert s(0x1016, 0x500D, data=b"\x01\x00").code == 0x201B  # wrong size
    assert s(0x1016, 0x500E, data=struct.pack("<H", 1)).code == 0x200F  # read-only
    assert s(0x1016, 0x5007, data=struct.pack("<H", 560)).code == OK
    assert s(0x1016, 0x500F, data=struct.pack("<H", 3200)).code == OK
    assert cam.settings.f_number == 5.6 and cam.settings.iso == 3200
    assert s(0x1017, 0x500D).code == OK
    assert cam.property_value(0x500D) == shutter_code("1/125")


def test_capture_events_files_and_hashes(s, cam):
    assert s(0x1016, 0x5004, data=b"\x07").code == OK  # RAW+JPEG
    assert s(0x1016, 0x500D, data=struct.pack("<I", 167)).code == OK
    r = s(0x100E, 0, 0)
    assert r.code == OK
    tid = s.tid
    events = events_until_complete(cam)
    assert [e[0] for e in events] == [0x4002, 0x4002, 0x400D]
    assert all(e[1] == tid for e in events)
    handles = [e[2][0] for e in events[:2]]
    assert [c.handle for c in cam.captured] == handles
    for rec in cam.captured:
        assert rec.settings.exposure_time_s == 0.0167
        data = s(0x1009, rec.handle).data
        assert hashlib.sha256(data).hexdigest() == rec.sha256 and len(data) == rec.size
        info = ObjectInfo.unpack(s(0x1008, rec.handle).data)
        assert info.filename == rec.filename and info.parent_object == FOLDER_HANDLE
        assert info.object_compressed_size == rec.size
        assert (info.image_pix_width, info.image_pix_height) == (64, 48)
    assert {c.filename for c in cam.captured} == {"IMG_0001.DNG", "IMG_0001.JPG"}


def test_second_capture_while_busy_is_refused():
    cam = SimulatedCamera(
        World(clock=Clock(0.05)), frame_source=TestPatternSource(32, 32), processing_s=1.0
    )
    s = Session(cam)
    assert s(0x100E, 0, 0).code == OK
    assert cam.capturing
    assert s(0x100E, 0, 0).code == BUSY
    events_until_complete(cam)
    cam.wait_idle()
    assert not cam.capturing
    assert s(0x100E, 0, 0).code == OK
    events_until_complete(cam)
    cam.wait_idle()


def test_object_operations(s, cam):
    assert s(0x100E, 0, 0x3801).code == OK
    events_until_complete(cam)
    (rec,) = cam.captured
    whole = s(0x1009, rec.handle).data
    part = s(0x101B, rec.handle, 10, 100)
    assert part.code == OK and part.params == (100,) and bytes(part.data) == whole[10:110]
    tail = s(0x101B, rec.handle, len(whole) - 5, 100)
    assert tail.params == (5,) and bytes(tail.data) == whole[-5:]
    assert s(0x101B, rec.handle, len(whole) + 1, 1).code == 0x201D
    assert s(0x100A, rec.handle).data[:2] == b"\xff\xd8"
    assert s(0x1006, 0xFFFFFFFF, 0, 0).params == (3,)  # DCIM, 100HDRIG, the file
    root = unpack_value(DataType.AUINT32, s(0x1007, 0xFFFFFFFF, 0, 0xFFFFFFFF).data)[0]
    assert root == (1,)
    inside = unpack_value(DataType.AUINT32, s(0x1007, 0xFFFFFFFF, 0, FOLDER_HANDLE).data)[0]
    assert inside == (rec.handle,)
    assert s(0x1007, 0xFFFFFFFF, 0, rec.handle).code == 0x201A  # not a folder
    assert s(0x100B, FOLDER_HANDLE).code == 0x200D  # folders stay
    assert s(0x100B, rec.handle).code == OK
    assert s(0x1008, rec.handle).code == 0x2009  # handles are never reused
    assert s(0x1009, 12345).code == 0x2009
    assert s(0x100E, 0, 0x3000).code == 0x200B  # InvalidObjectFormatCode


def test_store_full():
    cam = SimulatedCamera(
        World(clock=Clock(0)), frame_source=TestPatternSource(32, 32), card_capacity_bytes=1000
    )
    s = Session(cam)
    assert s(0x100E, 0, 0).code == 0x200C
    assert cam.next_event(1.0)[0] == 0x400A  # StoreFull event


def test_busy_fault_is_counted_exactly_across_threads(cam):
    cam.faults.busy(50, op=0x1001)
    codes = []
    lock = threading.Lock()

    def worker():
        for _ in range(20):
            c = cam.execute(0x1001, 0).code
            with lock:
                codes.append(c)

    threads = [threading.Thread(target=worker) for _ in range(5)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert codes.count(BUSY) == 50 and codes.count(OK) == 50
    assert cam.execute(0x1002, 0, (1,)).code == OK  # other operations were never busy


def test_a_dial_turned_on_the_body_posts_device_prop_changed(cam):
    cam.turn_dial(0x500F, 800)
    assert cam.settings.iso == 800
    assert cam.next_event(1.0) == (0x4006, 0, (0x500F,))
    with pytest.raises(ValueError, match="not an allowed value"):
        cam.turn_dial(0x500F, 801)
    with pytest.raises(ValueError, match="no dial"):
        cam.turn_dial(0x5999, 1)

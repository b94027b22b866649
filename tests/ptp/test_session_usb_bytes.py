"""Byte-exact tests of the PTP session over the real USB transport on a scripted wire."""

from __future__ import annotations

import contextlib
import struct
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.ptp.constants import OperationCode as Op
from drivers.ptp.constants import ResponseCode as RC  # noqa: N817
from drivers.ptp.errors import PTPProtocolError, PTPResponseError
from drivers.ptp.session import (
    RESPONSE_ERRORS,
    PTPBusy,
    PTPInvalidValue,
    PTPSessionError,
    Session,
    Timeouts,
    response_error,
)
from drivers.ptp.transport import BytesSink, Response, TransportStall
from drivers.ptp.usb import UsbTransport, parse_selector
from rig.errors import ConfigError, DeviceInUse, DeviceNotFound, Disconnected, RigError
from tests.ptp.scripted_usb import MPS, ScriptedUsb, data, response, usb_error

OPEN_SESSION_1 = bytes.fromhex("10000000 0100 0210 00000000 01000000")
OK_TID0 = bytes.fromhex("0c000000 0300 0120 00000000")
T = Timeouts(open=1.0, operation=1.0, capture=1.0, busy=1.0)


def make(wire: ScriptedUsb | None = None) -> tuple[ScriptedUsb, Session]:
    wire = wire or ScriptedUsb()
    return wire, Session(UsbTransport.open("", backend=wire), timeouts=T, events=False)


def opened() -> tuple[ScriptedUsb, Session]:
    wire, s = make()
    wire.reads.append(OK_TID0)
    s.open()
    wire.writes.clear()
    return wire, s


def test_open_session_sends_tid_0_then_counts_from_1() -> None:
    wire, s = make()
    wire.reads.append(OK_TID0)
    s.open()
    assert wire.writes == [OPEN_SESSION_1]
    assert s.is_open and s.next_transaction_id == 1
    wire.reads += [data(Op.GET_DEVICE_PROP_VALUE, 1, b"\x64\x00"), response(RC.OK, 1)]
    assert s.get_prop_value(0x500F, 4) == 100
    assert wire.writes[-1] == bytes.fromhex("10000000 0100 1510 01000000 0f500000")
    wire.reads += [data(Op.GET_DEVICE_PROP_VALUE, 2, b"\xc8\x00"), response(RC.OK, 2)]
    assert s.get_prop_value(0x500F, 4) == 200
    assert wire.writes[-1] == bytes.fromhex("10000000 0100 1510 02000000 0f500000")


def test_session_already_open_counts_as_open() -> None:
    wire, s = make()
    wire.reads.append(response(RC.SESSION_ALREADY_OPEN, 0, 1))
    s.open()
    assert s.is_open and s.next_transaction_id == 1


def test_open_session_failure_is_typed() -> None:
    wire, s = make()
    wire.reads.append(response(RC.INVALID_PARAMETER, 0))
    with pytest.raises(PTPInvalidValue, match="OpenSession"):
        s.open()
    assert not s.is_open


def test_data_phase_to_the_device_is_command_then_data_container() -> None:
    wire, s = opened()
    wire.reads.append(response(RC.OK, 1))
    s.set_prop_value(0x500D, 6, 40)
    assert wire.writes == [
        bytes.fromhex("10000000 0100 1610 01000000 0d500000"),
        bytes.fromhex("10000000 0200 1610 01000000 28000000"),
    ]


def test_zlp_follows_a_write_that_fills_its_last_packet() -> None:
    wire, s = opened()
    wire.reads.append(response(RC.OK, 1))
    s.transact(Op.SET_DEVICE_PROP_VALUE, (0x5011,), data=bytes(MPS - 12))
    assert [len(w) for w in wire.writes] == [16, MPS, 0]
    wire.reads.append(response(RC.OK, 2))
    s.transact(Op.SET_DEVICE_PROP_VALUE, (0x5011,), data=bytes(MPS - 11))
    assert [len(w) for w in wire.writes[3:]] == [16, MPS + 1]  # no ZLP needed


def test_trailing_zlp_after_a_data_phase_is_tolerated() -> None:
    wire, s = opened()
    payload = bytes(i % 251 for i in range(2 * MPS - 12))  # container = 2 full packets
    wire.reads += [data(Op.GET_THUMB, 1, payload), b"", response(RC.OK, 1)]
    assert s.get_thumb(5) == payload


def test_large_data_phase_is_read_in_big_packet_multiple_chunks() -> None:
    wire, s = opened()
    payload = bytes(i % 253 for i in range(3 * (1 << 20) + 100))
    whole = data(Op.GET_OBJECT, 1, payload)
    chunk = 1 << 20
    wire.reads += [whole[i : i + chunk] for i in range(0, len(whole), chunk)]
    wire.reads.append(response(RC.OK, 1))
    sink = BytesSink(limit=8 << 20)
    s.get_object(9, sink, size=len(payload))
    assert sink.data == payload
    assert all(n % MPS == 0 and n <= chunk for n in wire.read_sizes)
    assert wire.read_sizes[:4] == [chunk] * 4  # full 1 MiB reads, then the tail


def test_device_busy_is_retried_with_new_transaction_ids() -> None:
    wire, s = opened()
    wire.reads += [response(RC.DEVICE_BUSY, 1), response(RC.DEVICE_BUSY, 2), response(RC.OK, 3)]
    s.transact(Op.DELETE_OBJECT, (7, 0))
    tids = [struct.unpack_from("<I", w, 8)[0] for w in wire.writes]
    assert tids == [1, 2, 3]


def test_device_busy_past_the_deadline_raises_ptpbusy() -> None:
    wire = ScriptedUsb()
    s = Session(
        UsbTransport.open("", backend=wire),
        timeouts=Timeouts(open=1, operation=1, busy=0.15),
        events=False,
    )
    wire.reads.append(OK_TID0)
    s.open()
    wire.reads += [response(RC.DEVICE_BUSY, t) for t in range(1, 50)]
    t0 = time.monotonic()
    with pytest.raises(PTPBusy) as err:
        s.transact(Op.DELETE_OBJECT, (7, 0))
    assert time.monotonic() - t0 < 1.0
    assert isinstance(err.value, TimeoutError) and err.value.operation == Op.DELETE_OBJECT


def test_transaction_ids_wrap_past_0xfffffffe_to_1() -> None:
    wire, s = opened()
    s._tid = 0xFFFFFFFE
    wire.reads += [response(RC.OK, 0xFFFFFFFE), response(RC.OK, 1)]
    s.transact(Op.DELETE_OBJECT, (7, 0))
    s.transact(Op.DELETE_OBJECT, (8, 0))
    tids = [struct.unpack_from("<I", w, 8)[0] for w in wire.writes]
    assert tids == [0xFFFFFFFE, 1]


def _recovery_control(wire: ScriptedUsb) -> list[tuple[int, int]]:
    return [(rt, req) for rt, req, _, _ in wire.control]


def test_short_data_phase_triggers_reset_reopen_and_retry() -> None:
    wire, s = opened()
    lie = bytearray(data(Op.GET_DEVICE_PROP_DESC, 1, bytes(100)))
    lie[0:4] = struct.pack("<I", 2000)  # length field claims 2000, 112 bytes come
    desc = bytes.fromhex("0f50 0400 01 6400 6400 00")
    wire.reads += [bytes(lie), response(RC.OK, 1)]  # a stale response left in the pipe
    wire.reads += [usb_error("timeout")]  # the drain after DeviceReset stops here
    wire.reads += [OK_TID0]  # OpenSession again
    wire.reads += [data(Op.GET_DEVICE_PROP_DESC, 1, desc), response(RC.OK, 1)]  # the retry
    result = s.get_prop_desc(0x500F)
    assert result.current_value == 100
    assert s.recoveries == 1
    assert sorted(set(wire.halts_cleared)) == [0x02, 0x81, 0x83]
    assert (0x21, 0x66) in _recovery_control(wire) and (0xA1, 0x67) in _recovery_control(wire)
    # after the reset: OpenSession with tid 0 again, then the retry with tid 1
    assert wire.writes[-2] == OPEN_SESSION_1
    assert wire.writes[-1] == bytes.fromhex("10000000 0100 1410 01000000 0f500000")


def test_stale_response_transaction_id_is_never_accepted() -> None:
    wire, s = opened()
    wire.reads += [response(RC.OK, 41), usb_error("timeout"), OK_TID0, response(RC.OK, 1)]
    s.transact(Op.DELETE_OBJECT, (7, 0), idempotent=True)
    assert s.recoveries == 1
    assert wire.writes[-1] == bytes.fromhex("14000000 0100 0b10 01000000 07000000 00000000")


def test_stall_without_retry_raises_the_stall_after_recovering() -> None:
    wire, s = opened()
    wire.reads += [usb_error("pipe"), usb_error("timeout"), OK_TID0]
    with pytest.raises(TransportStall, match="session was reset and works again"):
        s.initiate_capture()
    assert s.is_open and s.next_transaction_id == 1
    wire.reads.append(response(RC.OK, 1))
    s.transact(Op.DELETE_OBJECT, (7, 0))


def test_device_gone_for_good_is_disconnected() -> None:
    wire, s = opened()
    wire.reads.append(usb_error("no_device"))
    wire.present = False
    s.transport.reconnect_wait = 0.1
    with pytest.raises(Disconnected, match=r"replug|plug it"):
        s.transact(Op.DELETE_OBJECT, (7, 0))


def test_sink_failure_mid_phase_resets_the_link_before_raising() -> None:
    wire, s = opened()
    wire.reads += [data(Op.GET_OBJECT, 1, bytes(5000)), usb_error("timeout"), OK_TID0]

    class Full(BytesSink):
        def write(self, chunk):
            raise OSError(28, "No space left on device")

    with pytest.raises(OSError, match="No space"):
        s.get_object(3, Full())
    assert s.recoveries == 1 and s.is_open


def test_session_not_open_response_reopens() -> None:
    wire, s = opened()
    wire.reads += [response(RC.SESSION_NOT_OPEN, 1), usb_error("timeout"), OK_TID0]
    wire.reads += [response(RC.OK, 1)]
    s.transact(Op.GET_DEVICE_PROP_VALUE, (0x500F,))
    assert s.recoveries == 1


@pytest.mark.parametrize("code", sorted(RESPONSE_ERRORS))
def test_every_mapped_response_code_is_a_typed_rig_error(code: int) -> None:
    cls, hint = RESPONSE_ERRORS[code]
    err = response_error(Response(code, 3), Op.GET_OBJECT, "SimCam at usb:001.002")
    assert type(err) is cls and isinstance(err, PTPResponseError) and isinstance(err, RigError)
    assert err.code == code and err.operation == Op.GET_OBJECT
    assert "SimCam at usb:001.002" in str(err) and hint in str(err)


def test_unmapped_response_code_is_the_base_response_error() -> None:
    err = response_error(Response(0x2002, 3), Op.GET_OBJECT, "cam")
    assert type(err) is PTPResponseError and "GeneralError" in str(err)
    assert issubclass(PTPSessionError, ValueError)


def test_events_wait_returns_every_queued_event() -> None:
    wire = ScriptedUsb()
    s = Session(UsbTransport.open("", backend=wire), timeouts=T)
    wire.reads.append(OK_TID0)
    wire.events += [
        bytes.fromhex("10000000 0400 0240 05000000 01000000"),
        bytes.fromhex("10000000 0400 0240 05000000 02000000"),
        bytes.fromhex("0c000000 0400 0d40 05000000"),
    ]
    s.open()
    try:
        events = s.wait_events({0x400D}, timeout=2.0)
        assert [(e.code, e.params) for e in events] == [
            (0x4002, (1,)),
            (0x4002, (2,)),
            (0x400D, ()),
        ]
        assert s.wait_events(timeout=0.05) == []
    finally:
        wire.reads.append(response(RC.OK, 1))
        s.close()


def test_per_class_timeouts() -> None:
    t = Timeouts()
    assert (t.for_operation(Op.OPEN_SESSION), t.for_operation(Op.GET_OBJECT)) == (8.0, 20.0)
    assert t.for_operation(Op.INITIATE_CAPTURE) == 100.0
    assert t.transfer(100_000_000) == pytest.approx(120.0)


def test_claim_refused_names_the_usual_culprits() -> None:
    wire = ScriptedUsb()
    wire.claim_error = usb_error("busy")
    with pytest.raises(DeviceInUse, match=r"gvfs-gphoto2-volume-monitor.*ptpcamerad"):
        UsbTransport.open("", backend=wire)
    wire.claim_error = usb_error("access")
    with pytest.raises(DeviceInUse, match="udev"):
        UsbTransport.open("", backend=wire)


def test_finding_is_by_interface_class_not_device_class() -> None:
    assert UsbTransport.open("1209:0002", backend=ScriptedUsb()).url == "usb:002.007"
    assert UsbTransport.open("2.7", backend=ScriptedUsb()).url == "usb:002.007"
    with pytest.raises(DeviceNotFound, match="1209:0003"):
        UsbTransport.open("1209:0003", backend=ScriptedUsb())
    with pytest.raises(DeviceNotFound, match="PTP"):
        UsbTransport.open("", backend=ScriptedUsb(interface_class=(8, 6, 80)))  # mass storage


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("", {}),
        ("04a9:3218", {"vid": 0x04A9, "pid": 0x3218}),
        ("001.004", {"bus": 1, "address": 4}),
    ],
)
def test_parse_selector(text: str, expected: dict) -> None:
    assert parse_selector(text) == expected


@pytest.mark.parametrize("text", ["canon", "1:2:3", "12345:1", "1.2.3"])
def test_parse_selector_rejects_garbage(text: str) -> None:
    with pytest.raises(ConfigError):
        parse_selector(text)


def test_protocol_error_on_wrong_container_type() -> None:
    wire, s = opened()
    wire.reads += [bytes.fromhex("0c000000 0100 0110 01000000"), usb_error("timeout"), OK_TID0]
    with pytest.raises(PTPProtocolError, match="session was reset"):
        s.initiate_capture()


def test_data_phase_of_unknown_length_is_read_to_the_short_packet() -> None:
    wire, s = opened()
    chunk = 1 << 20
    payload = bytes(i % 249 for i in range(2 * chunk + 88))
    whole = bytearray(data(Op.GET_OBJECT, 1, payload))
    whole[0:4] = b"\xff\xff\xff\xff"  # >= 4 GiB objects: the u32 length cannot say
    wire.reads += [bytes(whole[i : i + chunk]) for i in range(0, len(whole), chunk)]
    wire.reads.append(response(RC.OK, 1))
    sink = BytesSink(limit=8 << 20)
    s.get_object(9, sink)
    assert sink.data == payload and sink.total_length is None


def test_real_libusb_from_libusb_package_loads_and_enumerates() -> None:
    from drivers.ptp.usb import default_backend, find_cameras

    backend = default_backend()
    assert type(backend).__module__ == "usb.backend.libusb1"
    cameras = find_cameras(backend=backend)  # none on a build machine, but no error
    assert all(hasattr(c, "idVendor") for c in cameras)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    replies=st.lists(
        st.one_of(
            st.binary(min_size=0, max_size=80),
            st.builds(
                lambda t, c, tid, body: struct.pack("<IHHI", 12 + len(body), t, c, tid) + body,
                st.integers(1, 4),
                st.sampled_from([0x1014, 0x2001, 0x2019, 0x201E, 0x4002]),
                st.integers(0, 3),
                st.binary(max_size=40),
            ),
        ),
        max_size=6,
    )
)
def test_random_bytes_from_the_device_only_raise_rig_errors(replies: list[bytes]) -> None:
    wire, s = opened()
    s.transport.reconnect_wait = 0.0
    wire.reads += replies
    # typed errors only (protocol error, timeout, disconnected): never IndexError/struct.error
    with contextlib.suppress(RigError):
        s.get_prop_desc(0x500F)

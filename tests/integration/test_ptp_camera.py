"""The real PTP driver against the simulated camera, over its USB backend and PTP/IP.

Nothing of ours is mocked: the camera API, session and transports run unchanged
against ``simulators.ptp`` (a pyusb ``IBackend`` with real endpoint rules, and a TCP
PTP/IP responder on loopback). Every downloaded file's SHA-256 is checked against the
simulator's own record of what it wrote, and every fault knob ends either in recovery
(the session keeps working) or in a clear typed error.
"""

from __future__ import annotations

import hashlib
from fractions import Fraction
from pathlib import Path

import pytest

from drivers.ptp.camera import Camera
from drivers.ptp.constants import OperationCode as Op
from drivers.ptp.constants import PropertyCode
from drivers.ptp.errors import PTPProtocolError
from drivers.ptp.ptpip import PtpIpTransport
from drivers.ptp.session import PTPBusy, PTPInvalidValue, Timeouts
from drivers.ptp.usb import UsbTransport
from rig.errors import DeviceInUse, DeviceTimeout, Disconnected, LimitError
from simulators.clock import Clock
from simulators.ptp import SimulatedCamera
from simulators.ptp.ptpip import PtpIpServer

FAST = Timeouts(open=5.0, operation=5.0, capture=10.0, busy=5.0)


class Link:
    """A simulated camera and the driver connected to it over one transport."""

    def __init__(self, kind: str, **sim_kwargs: object) -> None:
        self.kind = kind
        sim_kwargs.setdefault("clock", Clock(0.0))
        self.sim = SimulatedCamera(**sim_kwargs)
        self.server: PtpIpServer | None = None
        if kind == "ptpip":
            self.server = PtpIpServer(self.sim, host="127.0.0.1", port=0).start()

    def transport(self) -> UsbTransport | PtpIpTransport:
        if self.kind == "usb":
            return UsbTransport.open("", backend=self.sim.usb_backend(), reconnect_wait=1.0)
        assert self.server is not None
        host, port = self.server.address
        return PtpIpTransport(host, port, connect_timeout=5.0)

    def camera(self, timeouts: Timeouts = FAST) -> Camera:
        return Camera.open(self.transport(), timeouts=timeouts)

    def close(self) -> None:
        if self.server is not None:
            self.server.stop()


@pytest.fixture(params=["usb", "ptpip"])
def link(request: pytest.FixtureRequest):
    lk = Link(request.param)
    yield lk
    lk.close()


@pytest.fixture
def cam(link: Link):
    c = link.camera()
    yield c
    c.close()


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _check_against_simulator(files, sim: SimulatedCamera) -> None:
    records = {r.handle: r for r in sim.captured}
    for f in files:
        rec = records[f.handle]
        assert f.camera_filename == rec.filename
        assert f.size == rec.size == f.path.stat().st_size
        assert f.sha256 == rec.sha256 == _sha(f.path)


# --------------------------------------------------------------------------- identity


def test_open_identifies_the_camera(cam: Camera, link: Link) -> None:
    assert cam.info.model == link.sim.model
    assert cam.info.serial_number == link.sim.serial
    assert cam.vendor.name == "generic PTP"
    assert cam.session.is_open
    assert cam.session.next_transaction_id > 1  # OpenSession was 0, then counting up
    ids = [sid for sid, _ in cam.storages()]
    assert ids == [0x00010001]
    desc = cam.describe()
    assert desc["serial_number"] == link.sim.serial and desc["url"] == cam.url


# --------------------------------------------------------------------------- properties


@pytest.mark.parametrize(
    ("name", "code", "decode"),
    [
        ("exposure_time", PropertyCode.EXPOSURE_TIME, lambda c: Fraction(c, 10000)),
        ("f_number", PropertyCode.F_NUMBER, lambda c: round(c / 100, 2)),
        ("iso", PropertyCode.EXPOSURE_INDEX, int),
    ],
)
def test_list_and_set_each_exposure_property(cam: Camera, link: Link, name, code, decode) -> None:
    state = cam.read_property(name)
    desc = cam.session.get_prop_desc(code)
    assert state.allowed == tuple(decode(v) for v in desc.form.values)
    assert state.writable
    assert state.value == decode(link.sim.property_value(code))
    # every allowed value can be set exactly and the camera really holds it
    for value in (state.allowed[0], state.allowed[len(state.allowed) // 2], state.allowed[-1]):
        result = cam.set(name, value)
        assert result.exact and result.applied == value
        assert decode(link.sim.property_value(code)) == value
        assert cam.get(name) == value


def test_set_snaps_to_the_nearest_allowed_value_and_says_so(cam: Camera, link: Link) -> None:
    iso = cam.set("iso", 150)  # between 125 and 160: 160 is 0.09 stop away, 125 0.26
    assert (iso.requested, iso.applied, iso.raw) == (150, 160, 160)
    assert not iso.exact and iso.stops_off == pytest.approx(0.0931, abs=1e-3)
    f = cam.set("f_number", "f/7")
    assert f.applied == 7.1 and link.sim.property_value(PropertyCode.F_NUMBER) == 710
    t = cam.set("exposure_time", "1/250")
    assert t.requested == Fraction(1, 250) and t.applied == Fraction(40, 10000) and t.exact
    t = cam.set("exposure_time", "1/60")  # the camera's exact value is 167 x 0.1 ms
    assert t.applied == Fraction(167, 10000) and t.raw == 167 and not t.exact
    t = cam.set("exposure_time", 100)  # beyond 30 s: the nearest is the longest
    assert t.applied == 30 and t.stops_off > 1.7
    results = cam.set_exposure(exposure_time="1/125", f_number=8, iso=100)
    assert [r.applied for r in results] == [Fraction(80, 10000), 8.0, 100]


def test_named_value_not_offered_is_a_limit_error(cam: Camera) -> None:
    with pytest.raises(LimitError, match="bulb"):
        cam.set("exposure_time", "bulb")
    with pytest.raises(PTPInvalidValue):
        cam.session.set_prop_value(PropertyCode.EXPOSURE_TIME, 6, 12345)
    assert cam.get("exposure_time") == Fraction(80, 10000)  # unchanged, session fine


# --------------------------------------------------------------------------- capture


def test_five_frame_bracket_downloads_every_file_intact(cam: Camera, link: Link, tmp_path) -> None:
    times = ["1/1000", "1/250", "1/60", "1/15", "1/4"]
    progress: list[tuple[int, int | None]] = []
    shots = []
    for t in times:
        applied = cam.set("exposure_time", t).applied
        files = cam.capture(tmp_path, progress=lambda d, n: progress.append((d, n)))
        assert len(files) == 1
        shots.append((applied, files[0]))
    assert len(link.sim.captured) == 5
    _check_against_simulator([f for _, f in shots], link.sim)
    for (applied, f), rec in zip(shots, link.sim.captured, strict=True):
        assert rec.settings.exposure_time_s == float(applied)  # the exact camera value
        assert f.path.parent == tmp_path and not f.path.name.startswith(".")
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"IMG_000{i}.JPG" for i in range(1, 6)]
    assert progress[-1][0] == progress[-1][1] == shots[-1][1].size


def test_raw_plus_jpeg_pair_waits_for_capture_complete(cam: Camera, link: Link, tmp_path) -> None:
    assert cam.set_raw_property(PropertyCode.COMPRESSION_SETTING, 7) == 7
    files = cam.capture(tmp_path)
    assert sorted(f.path.suffix for f in files) == [".DNG", ".JPG"]
    _check_against_simulator(files, link.sim)
    raw_only = cam.capture(tmp_path, raw=True)  # InitiateCapture ObjectFormat = DNG
    assert [f.path.suffix for f in raw_only] == [".DNG"]
    _check_against_simulator(raw_only, link.sim)


def test_delete_after_download(cam: Camera, link: Link, tmp_path) -> None:
    files = cam.capture(tmp_path, delete=True)
    assert files[0].path.exists()
    assert files[0].handle not in cam.session.get_object_handles()
    _check_against_simulator(files, link.sim)


def test_existing_files_are_never_overwritten(cam: Camera, link: Link, tmp_path) -> None:
    (tmp_path / "IMG_0001.JPG").write_bytes(b"an earlier frame")
    files = cam.capture(tmp_path)
    assert files[0].path.name == "IMG_0001-1.JPG"
    assert (tmp_path / "IMG_0001.JPG").read_bytes() == b"an earlier frame"
    _check_against_simulator(files, link.sim)


# --------------------------------------------------------------------------- faults


def test_device_busy_is_retried_until_it_clears(cam: Camera, link: Link, tmp_path) -> None:
    link.sim.faults.busy(4)
    assert cam.set("iso", 400).applied == 400
    assert sum(f.startswith("busy") for f in link.sim.faults.fired) == 4
    link.sim.faults.busy(3, op=Op.INITIATE_CAPTURE)
    files = cam.capture(tmp_path)
    _check_against_simulator(files, link.sim)


def test_device_busy_past_the_deadline_is_a_typed_error(link: Link) -> None:
    cam = link.camera(Timeouts(open=5.0, operation=5.0, capture=10.0, busy=0.3))
    try:
        link.sim.faults.busy(10_000)
        with pytest.raises(PTPBusy, match="DeviceBusy") as err:
            cam.get("iso")
        assert isinstance(err.value, TimeoutError) and err.value.code == 0x2019
        link.sim.faults.clear()
        assert cam.get("iso") == 100  # the session still works
    finally:
        cam.close()


def test_stall_in_the_data_phase_recovers_and_the_download_completes(
    cam: Camera, link: Link, tmp_path
) -> None:
    cam.set_raw_property(PropertyCode.COMPRESSION_SETTING, 4)  # DNG: a bigger object
    link.sim.faults.stall_data_phase(Op.GET_OBJECT, after_bytes=3000)
    if link.kind == "ptpip":
        # a silent responder is only noticed by the timeout
        cam.session.timeouts = Timeouts(open=5.0, operation=0.5, capture=10.0, busy=5.0)
    files = cam.capture(tmp_path)
    assert cam.session.recoveries == 1
    assert any(f.startswith("stall") for f in link.sim.faults.fired)
    _check_against_simulator(files, link.sim)
    assert [p.name for p in tmp_path.iterdir()] == [files[0].path.name]  # no .part left
    assert cam.set("iso", 200).applied == 200  # and the session keeps working


def test_lying_length_field_recovers(cam: Camera, link: Link, tmp_path) -> None:
    link.sim.faults.lying_length(Op.GET_OBJECT, extra=1000)
    files = cam.capture(tmp_path)
    assert cam.session.recoveries == 1
    _check_against_simulator(files, link.sim)
    link.sim.faults.lying_length(Op.GET_DEVICE_PROP_DESC, extra=-3)
    assert cam.get("iso") == 100
    assert cam.session.recoveries == 2


def test_lying_length_without_retry_is_a_protocol_error_and_the_session_works(
    cam: Camera, link: Link, tmp_path
) -> None:
    from drivers.ptp.transport import BytesSink

    handles = cam.trigger()
    link.sim.faults.lying_length(Op.GET_OBJECT, extra=1000)
    with pytest.raises(PTPProtocolError, match="session was reset") as err:
        cam.session.transact(Op.GET_OBJECT, (handles[0],), sink=BytesSink(), idempotent=False)
    assert "length" in err.value.field
    assert cam.session.recoveries == 1
    files = [cam.download(h, tmp_path) for h in handles]
    _check_against_simulator(files, link.sim)


def test_dropped_connection_reconnects_when_the_device_comes_back(
    cam: Camera, link: Link, tmp_path
) -> None:
    handles = cam.trigger()
    link.sim.faults.drop_connection(after_bytes=2000, reappear_after_s=0.0)
    files = [cam.download(h, tmp_path) for h in handles]
    assert cam.session.recoveries == 1
    _check_against_simulator(files, link.sim)
    assert cam.get("f_number") == 8.0


def test_dropped_connection_for_good_is_a_disconnected_error(link: Link, tmp_path) -> None:
    cam = link.camera()
    try:
        handles = cam.trigger()
        link.sim.faults.drop_connection(after_bytes=100)
        if link.server is not None:
            link.server.stop()  # the camera left the network
        with pytest.raises(Disconnected, match="camera"):
            cam.download(handles[0], tmp_path)
        assert list(tmp_path.iterdir()) == []
    finally:
        cam.close()


def test_slow_link_beyond_the_transfer_timeout_is_a_timeout_then_works(link: Link, tmp_path):
    lk = Link(link.kind, clock=Clock(1.0), processing_s=0.0)
    try:
        cam = lk.camera(Timeouts(open=5.0, operation=0.3, capture=10.0, transfer_floor=1e12))
        handles = cam.trigger()
        lk.sim.faults.slow_link(8000.0)  # a 6 kB JPEG now takes 0.75 s
        with pytest.raises(DeviceTimeout):
            cam.download(handles[0], tmp_path)
        assert list(tmp_path.iterdir()) == []
        lk.sim.faults.slow_link(None)
        # the responder may still be pushing the abandoned slow transfer: allow for it
        cam.session.timeouts = FAST
        files = [cam.download(h, tmp_path) for h in handles]
        _check_against_simulator(files, lk.sim)
        cam.close()
    finally:
        lk.close()


def test_interface_held_by_another_process_names_the_culprits() -> None:
    sim = SimulatedCamera(clock=Clock(0.0))
    sim.faults.claimed_elsewhere(True)
    with pytest.raises(DeviceInUse, match="gvfs-gphoto2-volume-monitor") as err:
        UsbTransport.open("", backend=sim.usb_backend())
    assert "ptpcamerad" in str(err.value) and "gphoto2" in str(err.value)
    sim.faults.claimed_elsewhere(False)
    cam = Camera.open(UsbTransport.open("", backend=sim.usb_backend()), timeouts=FAST)
    assert cam.info.serial_number == sim.serial
    cam.close()


def test_kernel_driver_is_detached_and_selectors_find_the_device() -> None:
    sim = SimulatedCamera(clock=Clock(0.0))
    backend = sim.usb_backend(kernel_driver_active=True)
    t = UsbTransport.open("1209:0001", backend=backend)
    url = t.url
    cam = Camera.open(t, timeouts=FAST)
    assert cam.info.model == sim.model
    cam.close()
    bus_addr = url.removeprefix("usb:")
    cam = Camera.open(UsbTransport.open(bus_addr, backend=backend), timeouts=FAST)
    assert cam.url == url
    cam.close()


def test_camera_urls_open_the_same_simulated_camera() -> None:
    from rig.camera_url import open_camera

    sim = SimulatedCamera(clock=Clock(0.0))
    with open_camera("sim:", simulator=sim, timeouts=FAST) as cam:
        assert cam.info.serial_number == sim.serial and cam.url.startswith("usb:")
    with open_camera("usb:1209:0001", backend=sim.usb_backend(), timeouts=FAST) as cam:
        assert cam.info.serial_number == sim.serial
    with PtpIpServer(sim, host="127.0.0.1", port=0) as srv:
        host, port = srv.address
        with open_camera(f"ptpip://{host}:{port}", timeouts=FAST) as cam:
            assert cam.info.serial_number == sim.serial
            assert cam.url == f"ptpip://{host}:{port}"

"""The real driver's vendor modules against the vendor personalities of the simulator.

Each personality (``simulators.ptp.personalities``) follows its maker's protocol as
libgphoto2 records it; the driver picks its module from DeviceInfo alone. Over the
simulated USB bus and over PTP/IP on loopback, a 5-frame bracket must come back byte
for byte (SHA-256 equal to the simulator's record of what it wrote), with no shot lost
and none downloaded twice.
"""

from __future__ import annotations

import hashlib
from fractions import Fraction
from pathlib import Path

import pytest

from drivers.ptp.camera import Camera
from drivers.ptp.ptpip import PtpIpTransport
from drivers.ptp.session import Timeouts
from drivers.ptp.usb import UsbTransport
from simulators.clock import Clock
from simulators.ptp.personalities import make_camera
from simulators.ptp.ptpip import PtpIpServer

FAST = Timeouts(open=5.0, operation=5.0, capture=10.0, busy=10.0)
VENDORS = ["canon-eos", "nikon", "sony"]
MODULE_KEYS = {"canon-eos": "canon-eos", "nikon": "nikon", "sony": "sony"}
BRACKET = ["1/250", "1/125", "1/60", "1/30", "1/15"]


class Link:
    """A vendor personality and the driver connected to it over one transport."""

    def __init__(self, vendor: str, kind: str, **sim_kwargs: object) -> None:
        sim_kwargs.setdefault("clock", Clock(0.0))
        self.sim = make_camera(vendor, **sim_kwargs)
        self.kind = kind
        self.server: PtpIpServer | None = None
        if kind == "ptpip":
            self.server = PtpIpServer(self.sim, host="127.0.0.1", port=0).start()

    def camera(self, **kw: object) -> Camera:
        if self.kind == "usb":
            t = UsbTransport.open("", backend=self.sim.usb_backend(), reconnect_wait=1.0)
        else:
            assert self.server is not None
            t = PtpIpTransport(*self.server.address, connect_timeout=5.0)
        kw.setdefault("timeouts", FAST)
        return Camera.open(t, **kw)

    def close(self) -> None:
        self.sim.wait_idle()
        if self.server is not None:
            self.server.stop()


@pytest.fixture(params=[(v, k) for v in VENDORS for k in ("usb", "ptpip")], ids=str)
def link(request: pytest.FixtureRequest):
    lk = Link(*request.param)
    yield lk
    lk.close()


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_the_module_is_chosen_from_device_info(link: Link) -> None:
    with link.camera() as cam:
        assert cam.vendor.key == MODULE_KEYS[link.sim.personality]
        assert cam.vendor.unsupported is None
        caps = cam.capabilities()
        assert caps["capture"] and {"exposure_time", "f_number", "iso"} <= set(caps["exposure"])


def test_five_frame_bracket_is_byte_exact(link: Link, tmp_path: Path) -> None:
    with link.camera() as cam:
        cam.set("f_number", 8)
        cam.set("iso", 100)
        files = []
        for t in BRACKET:
            assert cam.set("exposure_time", t).applied == Fraction(t)
            shot = cam.capture(tmp_path)
            assert len(shot) == 1
            files += shot
    sim = link.sim
    assert sim.frame_count == 5
    records = {r.filename: r for r in sim.captured}
    assert len(records) == len(sim.captured) == 5  # one record per shot
    assert len({f.path for f in files}) == 5 and len({f.sha256 for f in files}) == 5
    for f, t in zip(files, BRACKET, strict=True):
        rec = records[f.camera_filename]
        assert f.sha256 == rec.sha256 == _sha(f.path)
        assert f.size == rec.size
        assert rec.settings.exposure_time_s == pytest.approx(float(Fraction(t)))
        assert rec.settings.f_number == 8.0 and rec.settings.iso == 100


def test_raw_plus_jpeg_gives_both_files(link: Link, tmp_path: Path) -> None:
    with link.camera() as cam:
        cam.set("image_format", "raw+jpeg")
        files = cam.capture(tmp_path)
        raw = cam.raw_format()
    assert len(files) == 2
    by_name = {r.filename: r for r in link.sim.captured}
    assert {f.sha256 for f in files} == {r.sha256 for r in by_name.values()}
    assert raw in {f.object_format for f in files}


def test_shots_survive_on_the_card_and_delete_removes_them(link: Link, tmp_path: Path) -> None:
    with link.camera() as cam:
        files = cam.capture(tmp_path)
        on_card = [h for h in link.sim.card.handles() if not link.sim.card.get(h).is_folder]
        if link.sim.personality == "canon-eos":  # destination "both": a card copy stays
            assert len(on_card) == 1
        for f in files:
            cam.delete(f.handle)
    left = [h for h in link.sim.card.handles() if not link.sim.card.get(h).is_folder]
    assert left == []
    assert not link.sim.ram


@pytest.mark.parametrize("link", [("canon-eos", "usb"), ("canon-eos", "ptpip")], indirect=True,
                         ids=str)  # fmt: skip
def test_exposure_longer_than_30_s_is_bulb_timed_by_the_host(link: Link, tmp_path: Path):
    """Bulb by BulbStart/BulbEnd is the EOS module's (the only vendor path that has it)."""
    with link.camera(clock=link.sim.clock) as cam:
        result = cam.set("exposure_time", 45)
        assert result.applied == 45 and result.raw in (0x0C, 0x04)
        files = cam.capture(tmp_path)
    assert len(files) == 1
    assert link.sim.captured[-1].settings.exposure_time_s == pytest.approx(45.0, abs=0.5)


@pytest.mark.parametrize("kind", ["usb", "ptpip"])
@pytest.mark.parametrize("silent", [False, True], ids=["status-events", "busy-replies"])
def test_eos_busy_for_2_s_after_each_shot_loses_nothing(kind: str, silent: bool, tmp_path):
    """An EOS body busy for 2 s after each shot (card write): every shot, once, in time.

    With CameraStatusChanged the module polls GetEvent until the status clears; without
    it (``silent_status``) the release meets DeviceBusy and the session retries. Either
    way the bracket's simulated duration stays within 1.10x of the bound
    sum(exposure + processing + card write + link transfer) + 2 s between shots.
    """
    lk = Link("canon-eos", kind)
    sim = lk.sim
    sim.faults.busy_after_shot_s = 2.0
    sim.faults.silent_status = silent
    times = ["1/4", "1/2", "1", "2", "4"]
    try:
        with lk.camera(clock=sim.clock) as cam:
            cam.set("exposure_time", times[0])
            t0 = sim.clock.now()
            files = []
            for t in times:
                cam.set("exposure_time", t)
                files += cam.capture(tmp_path)
            elapsed = sim.clock.now() - t0
    finally:
        lk.close()
    assert len(files) == len(times) == sim.frame_count
    assert len({f.sha256 for f in files}) == len(times)  # no duplicate
    records = {r.filename: r for r in sim.captured}
    for f, t in zip(files, times, strict=True):
        assert f.sha256 == records[f.camera_filename].sha256
        assert records[f.camera_filename].settings.exposure_time_s == float(Fraction(t))
    bound = sum(
        r.settings.exposure_time_s
        + sim.processing_s
        + r.size / sim.card_write_bytes_per_s
        + r.size / sim.link.bytes_per_s
        for r in sim.captured
    ) + 2.0 * (len(times) - 1)
    print(f"busy bracket: {elapsed:.3f} s of a {bound:.3f} s bound ({elapsed / bound:.3f}x)")
    assert elapsed <= 1.10 * bound, (elapsed, bound)
    assert elapsed >= bound - 0.05  # the busy windows were really there
    if silent:
        assert sim.busy_answers > 0  # the releases met DeviceBusy and were retried


@pytest.mark.parametrize("kind", ["usb", "ptpip"])
def test_sony_protocol_200_body_is_stepped_to_each_value(kind: str, tmp_path: Path) -> None:
    """A pre-2020 Sony ignores absolute exposure writes; the module steps by notches."""
    lk = Link("sony", kind, protocol=200)
    try:
        with lk.camera() as cam:
            assert cam.vendor.version == 0xC8
            for name, value in (("f_number", 5.6), ("iso", 400), ("exposure_time", "1/60")):
                result = cam.set(name, value)
                assert result.stops_off == 0.0
            files = cam.capture(tmp_path)
    finally:
        lk.close()
    steps = [p for op, p in lk.sim.log if op == 0x9207 and p and p[0] in (0x5007, 0xD21E, 0xD20D)]
    assert {p[0] for p in steps} == {0x5007, 0xD21E, 0xD20D}
    rec = lk.sim.captured[-1]
    assert (rec.settings.f_number, rec.settings.iso) == (5.6, 400)
    assert rec.settings.exposure_time_s == pytest.approx(1 / 60)
    assert files[0].sha256 == rec.sha256


def test_eos_block_download_passes_a_failing_sink_on(tmp_path: Path) -> None:
    """A sink that fails (a full disk) mid-object stops the download with its own error."""
    from simulators.ptp import TestPatternSource

    class FullDisk:
        def __init__(self) -> None:
            self.count = 0

        def start(self, total: int | None) -> None:
            self.count = 0

        def write(self, chunk: memoryview) -> None:
            if self.count > 1 << 20:
                raise OSError(28, "No space left on device")
            self.count += len(chunk)

    lk = Link("canon-eos", "usb", frame_source=TestPatternSource(1600, 1200))
    try:
        with lk.camera() as cam:
            cam.set("image_format", "raw")  # a DNG of several MiB: several blocks
            (handle,) = cam.trigger()
            size = cam.object_info(handle).object_compressed_size
            assert size > 3 << 20
            with pytest.raises(OSError, match="No space left"):
                cam.read(handle, FullDisk(), size=size)
            f = cam.download(handle, tmp_path)  # still held by the body: a retry works
        assert f.sha256 == lk.sim.captured[-1].sha256
    finally:
        lk.close()

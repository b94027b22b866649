"""PTP download throughput, driver CPU and memory against the modelled link.

    python bench/ptp_transfer.py [--quick] [--size-mb N] [--runs N]

The simulated camera writes one object of ``--size-mb`` random bytes per run; the
driver downloads it with GetObject over the simulated USB 2.0 link (35 MB/s modelled,
real time: clock scale 1) and, for comparison in the same run on the same data, with
smaller chunks, into memory the way ptpy does (``read`` of the whole object), and over
PTP/IP on loopback. Columns:

- time from the GetObject request to the last byte in the sink (median), and with the
  fsync + rename that make the frame durable; throughput and its share of the
  modelled bandwidth from the first (goal >= 95 % for the streamed USB download);
- driver CPU seconds per 100 MB: process CPU time minus the CPU spent inside the
  simulator's backend (``bulk_read`` is timed with ``time.thread_time``); for PTP/IP the
  responder runs in other threads, so the driver thread's own CPU time is used;
- peak memory growth during the download (tracemalloc peak over the baseline, and
  ru_maxrss growth; goal < 32 MB while streaming 100 MB), from one extra download per
  case. tracemalloc hooks every allocation in the process (the simulator's too) and
  slows both sides, so the timed downloads run without it. ru_maxrss is a high-water
  mark the simulator's own copy of the object has already raised, so it shows only
  growth beyond that (the in-memory download does);
- error against ground truth: the file's SHA-256 equals the simulator's record.

Vendor rows run the same object through each vendor personality's own download path
over simulated USB: Canon EOS (held for the PC, read by GetPartialObject in 1 MiB
blocks, released with TransferComplete), Nikon (GetObject from SDRAM, then
DeleteObject) and Sony (GetObject of 0xFFFFC001). They time the download the same way
(the release and the wait for the shot are not in the time). For the EOS rows the
cost of one GetPartialObject round trip apart from its bytes (ten 1-byte reads) is
measured too, and the bound it puts on a download of 1 MiB blocks is printed; what is
lost beyond it is the host's gap between one block's response and the next request,
which the link model charges as idle time (it grows with the machine's load).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import resource
import statistics
import sys
import tempfile
import threading
import time
import tracemalloc
from pathlib import Path

from drivers.ptp.camera import Camera
from drivers.ptp.constants import ObjectFormat
from drivers.ptp.ptpip import PtpIpTransport
from drivers.ptp.session import Timeouts
from drivers.ptp.transport import BytesSink
from drivers.ptp.usb import DEFAULT_CHUNK, UsbTransport
from simulators.clock import Clock
from simulators.frames import SimFile
from simulators.ptp import SimulatedCamera
from simulators.ptp.personalities import make_camera
from simulators.ptp.ptpip import PtpIpServer

LINK = 35e6


class RandomObject:
    """Frame source: one JPEG-format object of ``size`` random bytes per shot."""

    formats = ("jpeg",)

    def __init__(self, size: int) -> None:
        self.size = size

    def capture(self, settings, world, *, frame_index, formats):
        head = b"\xff\xd8\xff\xe0"  # looks like a JPEG start; the rest is random
        data = head + os.urandom(self.size - len(head))
        return [SimFile(f"BIG_{frame_index:04d}.JPG", data, ObjectFormat.EXIF_JPEG)]


class BackendTimer:
    """Accumulates the CPU the simulator spends inside ``bulk_read`` (instrumentation)."""

    def __init__(self, backend) -> None:
        self.cpu = 0.0
        inner = backend.bulk_read

        def timed(*args, **kwargs):
            t0 = time.thread_time()
            try:
                return inner(*args, **kwargs)
            finally:
                self.cpu += time.thread_time() - t0

        backend.bulk_read = timed


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux


def run_once(
    cam: Camera, sim: SimulatedCamera, out: Path, mode: str, timer, *, trace_memory: bool
) -> dict:
    handle = cam.trigger(timeout=120)[0]
    info = cam.object_info(handle)
    rec = sim.captured[-1]
    block_s = None
    if cam.vendor.key == "canon-eos" and not trace_memory:
        # the cost of one GetPartialObject round trip apart from its bytes: the bound on
        # a download made of 1 MiB blocks
        t = time.perf_counter()
        for _ in range(10):
            cam.session.get_partial_object(handle, 0, 1)
        block_s = (time.perf_counter() - t) / 10
    if trace_memory:
        tracemalloc.start()
    base, _ = tracemalloc.get_traced_memory()
    rss0 = rss_mb()
    sim_cpu0 = timer.cpu if timer else 0.0
    cpu0 = time.process_time() if timer else time.thread_time()
    t0 = time.perf_counter()
    last_byte = [0.0]

    def progress(done: int, total: int | None) -> None:
        if done == total:
            last_byte[0] = time.perf_counter()

    if mode == "memory":
        sink = BytesSink(limit=info.object_compressed_size + 1)
        cam.session.get_object(handle, sink, size=info.object_compressed_size)
        last_byte[0] = time.perf_counter()
        digest = hashlib.sha256(sink.data).hexdigest()
        del sink
    else:
        f = cam.download(handle, out, info=info, progress=progress)
        digest = f.sha256
        f.path.unlink()
    done = time.perf_counter()
    wall = last_byte[0] - t0
    cpu = (time.process_time() if timer else time.thread_time()) - cpu0
    if timer:
        cpu -= timer.cpu - sim_cpu0
    _, peak = tracemalloc.get_traced_memory()
    if trace_memory:
        tracemalloc.stop()
    cam.delete(handle)
    size = info.object_compressed_size
    return {
        "wall": wall,
        "total": done - t0,
        "cpu_per_100mb": cpu * 100e6 / size,
        "peak_mb": (peak - base) / 1e6,
        "rss_mb": rss_mb() - rss0,
        "ok": digest == rec.sha256,
        "size": size,
        "block_s": block_s,
    }


def bench(size: int, runs: int) -> list[dict]:
    rows = []
    timeouts = Timeouts(capture=120.0)
    cases = [
        ("hdrig USB, streamed to disk, 4 MiB reads", "usb", 4 << 20, "disk", "generic"),
        ("hdrig USB, streamed to disk, 1 MiB reads", "usb", 1 << 20, "disk", "generic"),
        ("hdrig USB, streamed to disk, 64 KiB reads", "usb", 64 << 10, "disk", "generic"),
        ("ptpy-style: whole object in memory", "usb", 1 << 20, "memory", "generic"),
        ("hdrig PTP/IP loopback, streamed to disk", "ptpip", 0, "disk", "generic"),
        ("Canon EOS USB: 1 MiB GetPartialObject", "usb", DEFAULT_CHUNK, "disk", "canon-eos"),
        ("Canon EOS PTP/IP: 1 MiB GetPartialObject", "ptpip", 0, "disk", "canon-eos"),
        ("Nikon USB: GetObject from SDRAM", "usb", DEFAULT_CHUNK, "disk", "nikon"),
        ("Sony USB: GetObject 0xFFFFC001", "usb", DEFAULT_CHUNK, "disk", "sony"),
    ]
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        for label, link, chunk, mode, vendor in cases:
            sim = make_camera(
                vendor,
                clock=Clock(1.0),
                frame_source=RandomObject(size),
                link_bytes_per_s=LINK,
                processing_s=0.0,
                card_write_bytes_per_s=1e12,
            )
            server = None
            timer = None
            if link == "usb":
                backend = sim.usb_backend()
                timer = BackendTimer(backend)
                transport = UsbTransport.open("", backend=backend, chunk_size=chunk)
            else:
                server = PtpIpServer(sim, host="127.0.0.1", port=0).start()
                transport = PtpIpTransport(*server.address)
            cam = Camera.open(transport, timeouts=timeouts)
            try:
                results = [
                    run_once(cam, sim, out, mode, timer, trace_memory=False) for _ in range(runs)
                ]
                traced = run_once(cam, sim, out, mode, timer, trace_memory=True)
            finally:
                cam.close()
                if server is not None:
                    server.stop()
            wall = statistics.median(r["wall"] for r in results)
            rows.append(
                {
                    "method": label,
                    "size_mb": size / 1e6,
                    "time": wall,
                    "total": statistics.median(r["total"] for r in results),
                    "mbps": size / wall / 1e6,
                    "link_pct": 100 * size / wall / LINK,
                    "cpu": statistics.median(r["cpu_per_100mb"] for r in results),
                    "peak": traced["peak_mb"],
                    "rss": max(r["rss_mb"] for r in [*results, traced]),
                    "ok": all(r["ok"] for r in [*results, traced]),
                    "block_s": statistics.median(
                        r["block_s"] for r in results if r["block_s"] is not None
                    )
                    if vendor == "canon-eos"
                    else None,
                }
            )
    return rows


def print_table(rows: list[dict], runs: int) -> None:
    head = (
        f"{'method':44} {'MB':>6} {'median s':>9} {'+fsync s':>9} {'MB/s':>7} {'% link':>7} "
        f"{'CPU s/100MB':>11} {'peak MB':>8} {'RSS MB':>7} {'sha256':>7}"
    )
    load = os.getloadavg()[0]
    print(
        f"PTP GetObject download, modelled link {LINK / 1e6:.0f} MB/s, {runs} run(s) each, "
        f"{os.cpu_count()} CPUs, load average {load:.1f} (a loaded machine widens the gaps "
        "between reads)"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        print(
            f"{r['method']:44} {r['size_mb']:6.0f} {r['time']:9.3f} {r['total']:9.3f} "
            f"{r['mbps']:7.1f} "
            f"{r['link_pct']:6.1f}% {r['cpu']:11.3f} {r['peak']:8.2f} {r['rss']:7.1f} "
            f"{'ok' if r['ok'] else 'WRONG':>7}"
        )
    for r in rows:
        if r.get("block_s"):
            blocks = r["size_mb"] * 1e6 / (1 << 20)
            wire = r["size_mb"] * 1e6 / LINK
            bound = 100 * wire / (wire + blocks * r["block_s"])
            print(
                f"bound for {r['method']}: {blocks:.0f} round trips of "
                f"{1e3 * r['block_s']:.2f} ms beside the bytes -> at most {bound:.1f}% of link"
            )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="8 MB, one run (CI smoke test)")
    ap.add_argument("--size-mb", type=float, default=100.0)
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args(argv)
    size = int((8 if args.quick else args.size_mb) * 1e6)
    runs = 1 if args.quick else args.runs
    rows = bench(size, runs)
    print_table(rows, runs)
    return 0 if all(r["ok"] for r in rows) else 1


if __name__ == "__main__":
    threading.current_thread().name = "bench"
    sys.exit(main())

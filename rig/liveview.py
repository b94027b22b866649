"""Live view served as MJPEG on 127.0.0.1, for framing the ball from a browser.

``rig camera liveview`` starts the camera's live view (Canon EOS GetViewFinderData,
Nikon GetLiveViewImg, Sony object 0xFFFFC002; a standard PTP body has none and says
so), pulls frames at up to ``fps`` per second on one thread and serves them:

``/``             a page showing the stream
``/stream.mjpg``  ``multipart/x-mixed-replace`` of JPEG parts (MJPEG over HTTP, as
                  browsers and ``ffplay`` read it)
``/frame.jpg``    the latest frame

The server binds to 127.0.0.1 only: live view shows the room, and nothing on the
network should see it unasked.
"""

from __future__ import annotations

import contextlib
import http.server
import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rig.errors import RigError

log = logging.getLogger("rig.liveview")

BOUNDARY = "hdrigframe"
PAGE = (
    "<!doctype html><meta charset=utf-8><title>hdrig live view</title>"
    "<style>body{margin:0;background:#111}img{display:block;margin:auto;max-width:100vw;"
    "max-height:100vh}</style><img src=/stream.mjpg alt='live view'>"
)


class LiveView:
    """Pull live-view frames from a driver camera on a thread, keep the latest.

    Parameters
    ----------
    camera : drivers.ptp.camera.Camera
        An open camera whose module has live view.
    fps : float
        Frames per second to pull at most.
    on_frame : callable, optional
        Called with each JPEG (saving frames, counting them).
    """

    def __init__(
        self, camera: Any, *, fps: float = 10.0, on_frame: Callable[[bytes], None] | None = None
    ) -> None:
        if not fps > 0:
            raise ValueError(f"fps must be > 0, got {fps}")
        self.camera = camera
        self.interval = 1.0 / fps
        self.on_frame = on_frame
        self.frames = 0
        self.error: BaseException | None = None
        self._latest: bytes | None = None
        self._cv = threading.Condition()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> LiveView:
        """Start live view on the camera (raising its one-line error) and the puller."""
        self.camera.liveview_start()
        first = self.camera.liveview_frame()  # fail here, not in the thread
        self._publish(first)
        self._thread = threading.Thread(target=self._run, name="liveview", daemon=True)
        self._thread.start()
        return self

    def _publish(self, jpeg: bytes) -> None:
        with self._cv:
            self._latest = jpeg
            self.frames += 1
            self._cv.notify_all()
        if self.on_frame is not None:
            self.on_frame(jpeg)

    def _run(self) -> None:
        while not self._stop.is_set():
            t0 = time.monotonic()
            try:
                self._publish(self.camera.liveview_frame())
            except RigError as exc:
                self.error = exc
                log.debug("live view stopped: %s", exc)
                with self._cv:
                    self._cv.notify_all()
                return
            self._stop.wait(max(0.0, self.interval - (time.monotonic() - t0)))

    def wait_frame(self, after: int, timeout: float) -> tuple[int, bytes | None]:
        """The frame numbered above ``after`` (waits up to ``timeout`` s): (number, JPEG)."""
        with self._cv:
            self._cv.wait_for(
                lambda: self.frames > after or self.error is not None or self._stop.is_set(),
                timeout=timeout,
            )
            return self.frames, self._latest

    @property
    def latest(self) -> bytes | None:
        """The newest JPEG."""
        with self._cv:
            return self._latest

    def stop(self) -> None:
        """Stop pulling and end live view on the camera."""
        self._stop.set()
        with self._cv:
            self._cv.notify_all()
        if self._thread is not None:
            self._thread.join(5.0)
        with contextlib.suppress(RigError):
            self.camera.liveview_stop()


class _Handler(http.server.BaseHTTPRequestHandler):
    server: MjpegServer

    def log_message(self, format: str, *args: Any) -> None:
        log.debug("%s " + format, self.address_string(), *args)

    def do_GET(self) -> None:
        live = self.server.live
        if self.path in ("/", "/index.html"):
            body = PAGE.encode()
            self._head(200, "text/html; charset=utf-8", len(body))
            self.wfile.write(body)
        elif self.path == "/frame.jpg":
            jpeg = live.latest or b""
            self._head(200 if jpeg else 503, "image/jpeg", len(jpeg))
            self.wfile.write(jpeg)
        elif self.path == "/stream.mjpg":
            self.send_response(200)
            self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            seen = 0
            with contextlib.suppress(BrokenPipeError, ConnectionResetError, TimeoutError):
                while not self.server.closing.is_set():
                    seen, jpeg = live.wait_frame(seen, timeout=1.0)
                    if live.error is not None:
                        return
                    if jpeg is None:
                        continue
                    self.wfile.write(
                        f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\n"
                        f"Content-Length: {len(jpeg)}\r\n\r\n".encode()
                        + jpeg
                        + b"\r\n"
                    )
                    self.wfile.flush()
        else:
            self._head(404, "text/plain", 9)
            self.wfile.write(b"not found")

    def _head(self, code: int, ctype: str, length: int) -> None:
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(length))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()


class MjpegServer(http.server.ThreadingHTTPServer):
    """HTTP server of one :class:`LiveView` on 127.0.0.1 (port 0 picks a free one)."""

    daemon_threads = True

    def __init__(self, live: LiveView, port: int = 0) -> None:
        self.live = live
        self.closing = threading.Event()
        super().__init__(("127.0.0.1", int(port)), _Handler)
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        """``http://127.0.0.1:PORT/``."""
        return f"http://127.0.0.1:{self.server_address[1]}/"

    def start(self) -> MjpegServer:
        """Serve on a thread."""
        self._thread = threading.Thread(target=self.serve_forever, name="mjpeg", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving and close the socket."""
        self.closing.set()
        self.shutdown()
        self.server_close()


def frame_saver(directory: Path, every: int = 1) -> Callable[[bytes], None]:
    """An ``on_frame`` that writes every ``every``-th frame as ``lv_NNNNN.jpg``."""
    directory.mkdir(parents=True, exist_ok=True)
    count = [0]

    def save(jpeg: bytes) -> None:
        count[0] += 1
        if (count[0] - 1) % every == 0:
            (directory / f"lv_{count[0]:05d}.jpg").write_bytes(jpeg)

    return save


__all__ = ["BOUNDARY", "LiveView", "MjpegServer", "frame_saver"]

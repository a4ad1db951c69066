"""The simulated rig's camera: the renderer's composite frames of the true pose, as MJPEG over HTTP.

``SimCamera(pose_source, calib, fps, host, port, seed)`` renders ``pose_source()`` (``(t_ns, HandConfig)``,
the plant's latest true state) at ``fps`` in its own thread, with the frame index drawn in the frame-code
strip (so a reader can recover each frame's capture time), JPEG-encodes each frame once for all clients
with its exposure (the pose's time, ``time.monotonic_ns``) in a comment segment (hal.jpeg_stamp), and
serves:

* ``GET /stream.mjpg``: ``multipart/x-mixed-replace`` JPEG parts, one per rendered frame (what
  OpenCV's FFmpeg backend opens);
* ``GET /frame.jpg``: the latest frame;
* ``GET /truth/<frame>`` (or ``/truth/latest``): the ground truth of a frame as JSON: ``frame``,
  ``time_ns`` (capture, ``time.monotonic_ns``), ``encoded_ns`` (drawn and JPEG-encoded, ready to send), ``pose_time_ns``, ``angles_deg`` (``F1_theta_deg``…),
  ``tips_mm`` (F1..F6 → [x, y, z]); kept for the last ``truth_frames`` frames (404 after that).

A pose is drawn once: while the hand holds still, every frame is the same drawing (its sensor noise
too) with its own frame index, so a still hand costs one JPEG encoding per frame and no drawing.

It renders only while someone looks: a client on the stream, or any request in the last ``idle_s``
seconds. An idle camera costs no CPU (the simulated rig runs it beside its Modbus server, on a machine
the controller's reconstruction shares); the first request after an idle spell waits for a fresh frame
rather than getting a stale one, so frame indexes stay consecutive but their capture times jump.

Faults (:meth:`SimCamera.set_fault`): ``"frozen"`` — no new frames are sent (the connection stays open,
as a hung camera does); ``"corrupt"`` — each part carries a damaged JPEG (truncated, bytes flipped).
"""

from __future__ import annotations

import json
import sys
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import cv2
import numpy as np

from hal.jpeg_stamp import stamp_jpeg
from kinematics.model import HandConfig, HandModel
from kinematics.names import FINGERS
from sim.render import Renderer
from vision.calib import Calibration, sim_calib
from vision.errors import VisionError
from vision.framecode import draw_frame_code

FAULTS = ("frozen", "corrupt")
BOUNDARY = "softhandframe"


class SimCamera:
    """An MJPEG camera over HTTP that renders the pose it is given. Start it, read the URL, stop it."""

    def __init__(
        self,
        pose_source: Callable[[], tuple[int, HandConfig]],
        calib: Calibration | None = None,
        fps: float = 30.0,
        host: str = "127.0.0.1",
        port: int = 8081,
        seed: int = 0,
        jpeg_quality: int = 90,
        truth_frames: int = 900,
        model: HandModel | None = None,
        idle_s: float = 2.0,
    ) -> None:
        if not fps > 0:
            raise VisionError(f"camera fps must be positive, got {fps}")
        self.pose_source = pose_source
        self.calib = calib or sim_calib()
        if self.calib.frame_code is None:
            raise VisionError(f"{self.calib.source}: the simulated camera needs a [frame_code] strip")
        self.fps = float(fps)
        self.host = host
        self.port = port
        self.jpeg_quality = int(jpeg_quality)
        self._jpeg_params = [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality]
        # the last pose drawn: its angles (degrees, as the truth gives them), image and tips (6, 3) mm
        self._drawn: tuple[dict[str, float], np.ndarray, np.ndarray] | None = None
        self.renderer = Renderer(self.calib, model, seed=seed)
        self._truth: OrderedDict[int, dict[str, Any]] = OrderedDict()
        self._truth_frames = truth_frames
        self._cond = threading.Condition()
        self._jpeg: bytes | None = None
        self._index = -1
        self._fault: str | None = None
        self._stop = threading.Event()
        self._server: ThreadingHTTPServer | None = None
        self._threads: list[threading.Thread] = []
        self._rng = np.random.default_rng(seed + 1)
        self.url = ""
        self._reported = False
        self.idle_s = float(idle_s)
        self._clients = 0  # stream clients connected
        self._wanted_until = 0.0  # time.monotonic() until which a request keeps the camera rendering
        self._wake = threading.Event()  # set by a request, wakes an idle render loop

    # -- lifecycle ---------------------------------------------------------------------------------

    def start(self) -> str:
        """Bind, start rendering and serving; returns the stream URL ``http://HOST:PORT/stream.mjpg``."""
        camera = self

        class Handler(_Handler):
            cam = camera

        try:
            self._server = ThreadingHTTPServer((self.host, self.port), Handler)
        except OSError as exc:
            raise VisionError(f"simulated camera: cannot listen on {self.host}:{self.port}: {exc}") from None
        self._server.daemon_threads = True
        self.port = int(self._server.server_address[1])
        self.url = f"http://{self.host}:{self.port}/stream.mjpg"
        self._render_one()  # a frame exists before the first client arrives
        for target in (self._render_loop, self._server.serve_forever):
            t = threading.Thread(target=target, daemon=True, name=f"simcam-{target.__name__}")
            t.start()
            self._threads.append(t)
        return self.url

    def stop(self) -> None:
        """Stop rendering and serving, and wait for the threads."""
        self._stop.set()
        self._wake.set()
        with self._cond:
            self._cond.notify_all()
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
        for t in self._threads:
            t.join(timeout=5.0)
        self._threads.clear()

    def set_fault(self, name: str | None) -> None:
        """Switch a fault on (``"frozen"``, ``"corrupt"``) or all off (``None``)."""
        if name is not None and name not in FAULTS:
            raise VisionError(f"unknown camera fault {name!r}; expected one of {', '.join(FAULTS)} or None")
        self._fault = name

    @property
    def fault(self) -> str | None:
        return self._fault

    @property
    def frame_index(self) -> int:
        return self._index

    def truth(self, frame: int) -> dict[str, Any] | None:
        """The ground truth of a recent frame, or None when it is not (or no longer) kept."""
        with self._cond:
            return self._truth.get(frame)

    # -- demand ------------------------------------------------------------------------------------

    @property
    def wanted(self) -> bool:
        """Whether the camera renders: a stream client is connected or a request came within ``idle_s``."""
        return self._clients > 0 or time.monotonic() < self._wanted_until

    def want(self) -> bool:
        """Note a request: keep rendering for ``idle_s`` more. True when the camera was idle (its latest
        frame may be old: wait for the next one with :meth:`wait_frame`)."""
        idle = not self.wanted
        self._wanted_until = time.monotonic() + self.idle_s
        self._wake.set()
        return idle

    def _attach(self) -> bool:
        """A stream client arrives; True when the camera was idle (see :meth:`want`)."""
        idle = self.want()
        with self._cond:
            self._clients += 1
        return idle

    def _detach(self) -> None:
        with self._cond:
            self._clients -= 1
        self.want()  # linger ``idle_s``: a client that reconnects finds the stream running

    # -- rendering ---------------------------------------------------------------------------------

    def _render_loop(self) -> None:
        period = 1.0 / self.fps
        next_t = time.monotonic() + period
        while not self._stop.is_set():
            if not self.wanted:
                self._wake.clear()
                if not self.wanted:  # checked again after clearing: a request in between sets it
                    self._wake.wait(self.idle_s)
                    next_t = time.monotonic()  # woken by a request: a frame now
                    continue
            delay = next_t - time.monotonic()
            if delay > 0 and self._stop.wait(delay):
                break
            next_t += period
            if next_t < time.monotonic() - period:  # fell behind (a loaded machine): do not try to catch up
                next_t = time.monotonic() + period
            if self._fault == "frozen":
                continue
            try:
                self._render_one()
            except Exception as exc:  # a pose source that fails must not silently end the stream
                if not self._reported:
                    print(
                        f"simulated camera: frame not rendered: {type(exc).__name__}: {exc}", file=sys.stderr
                    )
                    self._reported = True

    def _render_one(self) -> None:
        index = self._index + 1
        captured = time.monotonic_ns()
        made = self._frame(index)
        if made is None:  # pragma: no cover - OpenCV always encodes a uint8 image
            return
        self._publish(index, captured, *made)

    def _frame(self, index: int) -> tuple[int, dict[str, float], np.ndarray, bytes] | None:
        """Frame ``index`` of the pose the source gives now: (the pose's time ns, its angles in degrees as
        the truth gives them, the tips (6, 3) mm, the JPEG bytes), or None when it could not be encoded."""
        pose_time_ns, config = self.pose_source()
        angles = config.as_degrees()
        if self._drawn is None or self._drawn[0] != angles:
            # a new pose: drawn once; while the hand holds still, each frame is that drawing with its
            # own frame code (the renderer writes the strip last, over everything, as done here)
            result = self.renderer.render(config)
            self._drawn = (angles, result.image, result.pose.tips)
        _, image, tips = self._drawn
        draw_frame_code(image, self.calib.frame_code, index)  # type: ignore[arg-type]
        ok, buf = cv2.imencode(".jpg", image, self._jpeg_params)
        # the exposure is the pose's time: the frame shows the plant as it was then (hal.jpeg_stamp)
        return (int(pose_time_ns), angles, tips, stamp_jpeg(buf.tobytes(), pose_time_ns)) if ok else None

    def _publish(
        self,
        index: int,
        captured: int,
        pose_time_ns: int,
        angles: dict[str, float],
        tips: np.ndarray,
        data: bytes,
    ) -> None:
        """Make frame ``index`` (captured at ``captured`` ns) the latest, with its truth."""
        encoded = time.monotonic_ns()
        if self._fault == "corrupt":
            data = self._corrupt(data)
        truth = {
            "frame": index,
            "time_ns": captured,
            "encoded_ns": encoded,
            "pose_time_ns": pose_time_ns,
            "angles_deg": angles,
            "tips_mm": {f: [float(v) for v in tips[i]] for i, f in enumerate(FINGERS)},
        }
        with self._cond:
            self._jpeg = data
            self._index = index
            self._truth[index] = truth
            while len(self._truth) > self._truth_frames:
                self._truth.popitem(last=False)
            self._cond.notify_all()

    def _corrupt(self, data: bytes) -> bytes:
        arr = bytearray(data[: max(200, int(len(data) * self._rng.uniform(0.3, 0.7)))])
        for k in self._rng.integers(200, len(arr), 40):
            arr[int(k)] ^= 0xFF
        return bytes(arr)

    def wait_frame(self, after: int, timeout: float) -> tuple[int, bytes] | None:
        """The first frame newer than ``after`` (index, JPEG), or None at timeout or stop."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._index <= after and not self._stop.is_set():
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)
            if self._stop.is_set() or self._jpeg is None:
                return None
            return self._index, self._jpeg


class _Handler(BaseHTTPRequestHandler):
    cam: SimCamera
    protocol_version = "HTTP/1.0"

    def log_message(self, format: str, *args: Any) -> None:
        pass

    def do_GET(self) -> None:
        path = self.path.split("?", 1)[0]
        if path == "/stream.mjpg":
            self._stream()
            return
        # an idle camera's latest frame is old: a snapshot or the latest truth waits for a fresh one
        after = self.cam.frame_index if self.cam.want() else -1
        if path == "/frame.jpg":
            got = self.cam.wait_frame(after, 1.0) or self.cam.wait_frame(-1, 0.0)  # frozen: the last one
            if got is None:
                self._send(503, "text/plain", b"no frame yet\n")
            else:
                self._send(200, "image/jpeg", got[1])
        elif path.startswith("/truth/"):
            key = path[len("/truth/") :]
            if key == "latest" and after >= 0:
                self.cam.wait_frame(after, 1.0)
            frame = self.cam.frame_index if key == "latest" else (int(key) if key.isdigit() else None)
            truth = self.cam.truth(frame) if frame is not None else None
            if truth is None:
                self._send(
                    404, "application/json", json.dumps({"error": f"no truth kept for frame {key}"}).encode()
                )
            else:
                self._send(200, "application/json", json.dumps(truth).encode())
        else:
            self._send(404, "text/plain", b"try /stream.mjpg, /frame.jpg or /truth/<frame>\n")

    def _send(self, code: int, ctype: str, body: bytes) -> None:
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def _stream(self) -> None:
        self.send_response(200)
        self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
        self.send_header("Cache-Control", "no-cache")
        self.end_headers()
        # the latest frame at once, unless the camera was idle and it is old: then the next one
        last = self.cam.frame_index - (0 if self.cam._attach() else 1)
        try:
            while True:
                got = self.cam.wait_frame(last, 0.5)
                if got is None:
                    if self.cam._stop.is_set():
                        return
                    continue
                last, jpeg = got
                head = f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(jpeg)}\r\n\r\n"
                self.wfile.write(head.encode() + jpeg + b"\r\n")
                self.wfile.flush()
        except (BrokenPipeError, ConnectionResetError):
            return
        finally:
            self.cam._detach()

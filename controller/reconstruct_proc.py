"""The Reconstructor in its own process, so the control loop never competes with it for the GIL; at lower
priority (``nice``, :data:`NICE`) unless the loop runs real-time and preempts it anyway
(:func:`reconstruction_nice`).

:class:`ProcessReconstructor` has the :meth:`reconstruct` of :class:`vision.reconstruct.Reconstructor`:
the frame goes to a child process over a pipe (raw pixels, or the camera's JPEG bytes with
:meth:`~ProcessReconstructor.reconstruct_jpeg`, decoded there), its :class:`~vision.frame_record.FrameRecord`
comes back pickled. The calling thread blocks in the pipe (GIL released) while the child works, so only
the camera's own thread and this one wait for the reconstruction; the control loop keeps its schedule.

The child is started with multiprocessing's ``spawn``: a script that makes one must guard its entry point
with ``if __name__ == "__main__":`` (the ``softhand`` command does). It ignores SIGINT: the operator's
Ctrl-C is the controller's to handle, and the child ends when the pipe closes.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import threading
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from controller.errors import ControllerError
from controller.online import reconstruct_jpeg
from hal.realtime import realtime_permitted
from kinematics import HandModel
from vision.calib import load_calib
from vision.frame_record import FrameRecord
from vision.reconstruct import Reconstructor
from vision.store import load_workspace

#: The header's dtype of a frame sent as JPEG bytes.
JPEG = "jpeg"


def _serve(conn: Any, calib_path: str, points: int, nice: int) -> None:
    import os
    import signal

    # the operator's Ctrl-C is for the controller (pause, then abort); this process ends when the
    # parent closes the pipe
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    # best effort: the control loop and the rig come first; a slow reconstruction only drops frames
    with contextlib.suppress(OSError):
        os.nice(nice)
    # one frame at a time on one core: OpenCV's own thread pool would only spin against the control loop
    # and the camera for the other core (and on 2 cores it cost more CPU than it saved)
    cv2.setNumThreads(1)

    try:
        calib = load_calib(calib_path)
        model = HandModel()
        database, _, _ = load_workspace(model, points)
        reconstructor = Reconstructor(calib, model, database)
    except Exception as exc:  # reported to the parent, which raises it as a ControllerError
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    conn.send(("ready", None))
    while True:
        try:
            header = conn.recv()
        except (EOFError, OSError):
            return
        if header is None:
            return
        data = conn.recv_bytes()
        received_ns, cpu = time.monotonic_ns(), time.thread_time()
        try:
            result = _work(reconstructor, header, data)
            result.timings_ms["child_cpu_ms"] = (time.thread_time() - cpu) * 1e3
            conn.send(("ok", result, received_ns, time.monotonic_ns()))
        except Exception as exc:  # the pipeline should not raise; if it does, say so for this frame
            conn.send(("error", f"{type(exc).__name__}: {exc}"))


def _work(reconstructor: Reconstructor, header: tuple, data: bytes) -> FrameRecord:
    """One frame's record: ``header`` ``(index, shape, dtype)`` of raw pixels in ``data``, or ``(index,
    None, "jpeg")`` for a camera's JPEG bytes, decoded here (and its frame code read) so the process that
    receives the stream never decodes."""
    index, shape, dtype = header
    if dtype == JPEG:
        result = reconstruct_jpeg(reconstructor, data, index, reconstructor.calib.frame_code)
    else:
        result = reconstructor.reconstruct(np.frombuffer(data, dtype=dtype).reshape(shape), index)
    if result.detections is not None:
        # the per-view masks are for the detector; leaving them out keeps the reply small
        for vd in result.detections.views.values():
            vd.body = None
            vd.marker = None
    return result


#: The reconstruction's niceness beside a control loop without real-time scheduling: the loop and the
#: rig come first, a slow reconstruction only drops frames.
NICE = 5


def reconstruction_nice(loop_realtime_priority: int) -> int:
    """The niceness for the reconstruction's process beside a loop asking for ``loop_realtime_priority``
    (rig.toml): 0 when the loop will get it (a real-time loop preempts the reconstruction whatever its
    niceness, and the poses angle control waits for, decoding included, should not wait behind the UI or
    a simulator), else :data:`NICE`."""
    return 0 if realtime_permitted(loop_realtime_priority) else NICE


class ProcessReconstructor:
    """A Reconstructor for ``calib_path`` running in a child process; :meth:`close` stops it."""

    def __init__(
        self, calib_path: str | Path, points: int = 4000, start_timeout_s: float = 120.0, nice: int = NICE
    ) -> None:
        self.calib = load_calib(calib_path)  # fails here, in the caller, for a bad calib.toml
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(
            target=_serve,
            args=(child, str(calib_path), points, nice),
            name="softhand-reconstruct",
            daemon=True,
        )
        self._proc.start()
        child.close()
        self._lock = threading.Lock()
        if not self._conn.poll(start_timeout_s):
            self.close()
            raise ControllerError(f"the reconstruction process did not start within {start_timeout_s:g} s")
        kind, detail = self._conn.recv()
        if kind != "ready":
            self.close()
            raise ControllerError(f"the reconstruction process failed to start: {detail}")

    def reconstruct(self, image: np.ndarray, index: int | None = None) -> Any:
        """:meth:`vision.reconstruct.Reconstructor.reconstruct` of ``image`` (H, W, 3) uint8 BGR."""
        image = np.ascontiguousarray(image)
        return self._call((index, image.shape, image.dtype.str), image.reshape(-1).view(np.uint8).data)

    def reconstruct_jpeg(self, jpeg: bytes, index: int | None = None) -> Any:
        """The same for a camera's JPEG bytes, decoded in the child (a frame that does not decode gives a
        failed record, ``hal.camera.CORRUPT``); the record's ``code`` is the frame code read there. A
        twentieth of the pixels' bytes go through the pipe, and the caller's process never decodes."""
        return self._call((index, None, JPEG), jpeg)

    def _call(self, header: tuple, data: Any) -> Any:
        index = header[0]
        with self._lock:
            sent_ns = time.monotonic_ns()
            self._conn.send(header)
            self._conn.send_bytes(data)
            kind, value, *stamps = self._conn.recv()
            back_ns = time.monotonic_ns()
        if kind != "ok":
            raise ControllerError(f"reconstruction of frame {index} failed in the child process: {value}")
        received_ns, done_ns = stamps  # the one machine's monotonic clock, shared by both processes
        value.timings_ms["to_child_ms"] = (received_ns - sent_ns) / 1e6
        value.timings_ms["from_child_ms"] = (back_ns - done_ns) / 1e6
        return value

    @property
    def pid(self) -> int | None:
        """The reconstruction process's id."""
        return self._proc.pid

    def close(self) -> None:
        with contextlib.suppress(OSError, ValueError):
            self._conn.send(None)
        self._proc.join(5.0)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(5.0)
        self._conn.close()

    def __enter__(self) -> ProcessReconstructor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

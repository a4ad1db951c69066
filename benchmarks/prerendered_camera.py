"""A camera that costs the measured host nothing per frame: the simulated camera's frames of a moving hand
rendered and JPEG-encoded before the measurement, then served over HTTP (MJPEG, the simulated camera's own
server and ``/truth/<frame>``) at the camera's rate from a process of its own.

A real camera encodes its frames in its own hardware; the simulated one renders them on the host, beside
the instrument, and on two cores takes the core the reconstruction needs. With this camera the benchmark
measures softhand's own camera path (receive, decode, reconstruct, record) against issue 14's targets.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import time
from typing import Any

import numpy as np

from sim.camera import SimCamera

#: A new random reachable pose every this many frames; the frames between are interpolated (a moving hand).
KEYFRAME_EVERY = 10


class PrerenderedCamera(SimCamera):
    """:class:`~sim.camera.SimCamera` serving ``frames`` (from :func:`render_frames`) in turn: frame ``k``
    carries frame code ``k`` (they repeat after the last one)."""

    def __init__(self, frames: list[tuple[dict[str, float], np.ndarray, bytes]], **kw: Any) -> None:
        super().__init__(pose_source=lambda: (0, None), **kw)
        self._frames = frames

    def _frame(self, index: int) -> tuple[int, dict[str, float], np.ndarray, bytes]:
        angles, tips, jpeg = self._frames[index % len(self._frames)]
        return time.monotonic_ns(), angles, tips, jpeg


def render_frames(
    n: int, seed: int = 0, jpeg_quality: int = 90
) -> list[tuple[dict[str, float], np.ndarray, bytes]]:
    """``n`` frames (angles in degrees, tips (6, 3) mm, JPEG bytes with frame code k) of a hand moving
    between random reachable poses, drawn by the simulated camera's renderer."""
    import cv2

    from kinematics import HandModel
    from kinematics.model import HandConfig
    from sim.render import Renderer
    from vision.calib import sim_calib
    from vision.framecode import draw_frame_code

    calib = sim_calib()
    model = HandModel()
    renderer = Renderer(calib, model, seed=seed)
    rng = np.random.default_rng(seed)
    keys = [model.random_config(rng, margin=0.1) for _ in range(n // KEYFRAME_EVERY + 2)]
    frames = []
    for k in range(n):
        a, b = keys[k // KEYFRAME_EVERY], keys[k // KEYFRAME_EVERY + 1]
        w = (k % KEYFRAME_EVERY) / KEYFRAME_EVERY
        config = HandConfig(
            *(x + w * (y - x) for x, y in ((a.palm, b.palm), (a.phi, b.phi), (a.theta, b.theta)))
        )
        result = renderer.render(config)
        draw_frame_code(result.image, calib.frame_code, k)
        ok, buf = cv2.imencode(".jpg", result.image, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
        assert ok
        frames.append((config.as_degrees(), result.pose.tips, buf.tobytes()))
    return frames


def _serve(conn: Any, n: int, fps: float, seed: int) -> None:
    camera = PrerenderedCamera(render_frames(n, seed), fps=fps, port=0, seed=seed)
    conn.send(camera.start())
    try:
        conn.recv()  # until the parent says stop or goes away
    except EOFError:
        pass
    finally:
        camera.stop()


class PrerenderedCameraProcess:
    """The camera in a spawned process: ``with PrerenderedCameraProcess(n) as url:`` renders ``n`` frames
    there (about 25 ms each), then serves them at ``fps`` until the block ends."""

    def __init__(self, n: int, fps: float = 30.0, seed: int = 0) -> None:
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(child, n, fps, seed), daemon=True)

    def __enter__(self) -> str:
        self._proc.start()
        if not self._conn.poll(300):
            raise RuntimeError("the prerendered camera did not start within 300 s")
        return self._conn.recv()

    def __exit__(self, *exc: object) -> None:
        with contextlib.suppress(OSError):
            self._conn.send("stop")
        self._proc.join(10)
        if self._proc.is_alive():
            self._proc.kill()

"""The online reconstruction with undecoded camera frames (a live MJPEG source opened with decode=False):
decoded where they are reconstructed, logged as the bytes that came, and every frame counted."""

from __future__ import annotations

import time

import cv2
import numpy as np

from controller.online import OVERWRITTEN, OnlineReconstruction
from controller.recorder import Recorder
from controller.sync import SampleHistory
from hal.camera import CORRUPT, CameraEnded, Frame
from tests.polling import poll
from vision.calib import sim_calib
from vision.frame_record import FrameRecord, frame_columns
from vision.framecode import draw_frame_code

CALIB = sim_calib()


def _jpeg(code: int) -> bytes:
    """A frame of the calibration's size with ``code`` in its frame-code strip, as JPEG bytes."""
    image = np.full((CALIB.height, CALIB.width, 3), 40, np.uint8)
    draw_frame_code(image, CALIB.frame_code, code)
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    return buf.tobytes()


class _Camera:
    """Undecoded frames with the given source indexes (a gap: frames the source overwrote), then the end;
    each frame's bytes carry the frame code ``100 + index``, or are damaged where ``corrupt`` says."""

    def __init__(self, indexes: list[int], corrupt: set[int] = frozenset()) -> None:
        self.indexes, self.corrupt, self.k = list(indexes), corrupt, 0

    def read(self, timeout_s: float | None = None) -> Frame:
        if self.k >= len(self.indexes):
            time.sleep(0.05)
            raise CameraEnded("end")
        i = self.indexes[self.k]
        self.k += 1
        time.sleep(0.02)  # slower than the reconstruction: no frame is dropped for being busy
        jpeg = _jpeg(100 + i)
        if i in self.corrupt:
            jpeg = jpeg[:2] + bytes(1000)  # a JPEG's start, then nothing a decoder can read
        return Frame(i, time.monotonic_ns(), None, jpeg=jpeg)


class _Reconstructor:
    """Reconstructs nothing; keeps the shapes of the images it was given."""

    calib = CALIB

    def __init__(self) -> None:
        self.shapes: list[tuple[int, ...]] = []

    def reconstruct(self, image: np.ndarray, index: int | None = None) -> FrameRecord:
        self.shapes.append(image.shape)
        return FrameRecord.failed(index, "nothing to find", {"total_ms": 0.1})


class _Recorder:
    """The recorder's producer side: what it was handed."""

    def __init__(self) -> None:
        self.frames: list[tuple[FrameRecord, object]] = []
        self.raw: list[int] = []

    def expect(self, frame: int) -> None:
        pass

    def raw_frame(self, frame: int, time_s: float, jpeg: bytes, exposure_s: float = float("nan")) -> None:
        self.raw.append(frame)

    def frame(self, record: FrameRecord, image: object = None) -> None:
        self.frames.append((record, image))


def _history(now: int) -> SampleHistory:
    history = SampleHistory()
    for k in range(-50, 600):  # the control loop's cycles around the frames
        history.append(now + k * 10_000_000, np.full(9, 1.0), np.full(9, 2.0))
    return history


def _run(camera: _Camera, recorder, done, reconstructor=None) -> OnlineReconstruction:
    """Runs ``camera``'s frames through until ``done(online)``."""
    now = time.monotonic_ns()
    online = OnlineReconstruction(camera, reconstructor or _Reconstructor(), _history(now), lambda r: None)
    online.start()
    online.activate(recorder, now)
    assert poll(lambda: done(online), timeout_s=10.0)
    online.deactivate()
    online.stop()
    return online


def test_undecoded_frames_are_decoded_where_reconstructed_and_logged_as_they_came():
    recorder, recon = _Recorder(), _Reconstructor()
    online = _run(_Camera([0, 1, 2], corrupt={1}), recorder, lambda o: len(recorder.frames) == 3, recon)
    by_frame = {r.frame: (r, image) for r, image in recorder.frames}
    assert sorted(by_frame) == [0, 1, 2] and recorder.raw == [0, 1, 2]
    # decoded here (no reconstruct_jpeg on this reconstructor), at the full size, the code read from it
    assert recon.shapes == [(CALIB.height, CALIB.width, 3)] * 2
    for k in (0, 2):
        record, image = by_frame[k]
        assert record.code == 100 + k and "decode_ms" in record.timings_ms
        assert isinstance(image, bytes) and image == _jpeg(100 + k)  # the camera's bytes, not encoded again
    # a frame that does not decode has failed (not dropped), and no image goes to the recording
    record, image = by_frame[1]
    assert record.failure == CORRUPT and image is None
    assert online.stats.dropped == 0
    assert len(online.stats.stages_ms["decode"]) == 3 and len(online.stats.stages_ms["latency"]) == 3


def test_frames_the_camera_source_overwrote_are_dropped_with_a_row(tmp_path):
    """Source indexes 0, 1, 4, 5: frames 2 and 3 arrived and were overwritten before the reader took
    them; they are counted and have their rows (time unknown: empty), in frame order."""
    rec = Recorder(tmp_path / "run", rrd=False, flush_interval_s=0.01).open()
    online = _run(_Camera([0, 1, 4, 5]), rec, lambda o: len(o.outcomes) == 4)
    rec.close()
    rows = [line.split(",") for line in (tmp_path / "run" / "frames.csv").read_text().splitlines()[1:]]
    assert [int(r[0]) for r in rows] == list(range(6))
    failure = frame_columns().index("failure")
    assert [r[failure] for r in rows if r[failure] == OVERWRITTEN] == [OVERWRITTEN] * 2
    assert rows[2][failure] == OVERWRITTEN and rows[2][1] == rows[2][2] == "" and rows[4][1] != ""
    assert online.stats.dropped == 2 and online.stats.frames == 6


def test_the_recording_keeps_the_camera_bytes_as_they_came(tmp_path):
    """FrameLogger logs given JPEG bytes unchanged (read back with rerun's reader), and encodes pixels."""
    from rerun.chunk import RrdReader

    from vision.rerun_log import FrameLogger, open_recording

    jpeg = _jpeg(7)
    rec = open_recording(tmp_path / "t.rrd", calib=CALIB)
    logger = FrameLogger(rec, CALIB)
    for k, image in enumerate((jpeg, cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR))):
        record = FrameRecord.failed(k, "nothing to find")
        record.time_s = k / 30
        logger.log(record, image)
    rec.flush()
    rec.disconnect()
    blobs = []
    for chunk in RrdReader(tmp_path / "t.rrd").stream():
        if chunk.entity_path == "/camera/image":
            batch = chunk.to_record_batch()
            frames, data = batch["frame"].to_pylist(), batch["EncodedImage:blob"].to_pylist()
            blobs += [(frame, bytes(blob[0])) for frame, blob in zip(frames, data, strict=True)]
    blobs.sort()
    assert [f for f, _ in blobs] == [0, 1]
    assert blobs[0][1] == jpeg  # as it came: not decoded, not encoded again
    assert blobs[1][1] != jpeg and blobs[1][1].startswith(b"\xff\xd8")  # pixels: encoded here

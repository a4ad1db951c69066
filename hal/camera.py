"""Camera sources, all through OpenCV: a device index, a video file, a folder of images, an HTTP/RTSP URL.

Every frame is stamped with ``time.monotonic_ns()`` the moment it arrives (the controller's one clock), and
with its exposure where the camera wrote one into its JPEG (:mod:`hal.jpeg_stamp`): on that clock, or on
the camera's own, mapped to it by the frames' least delay (:mod:`hal.clock_map`).
Live sources (a device, a URL) are read in a background thread that keeps only the newest frames, so a
slow consumer sees the latest picture and a camera that hangs inside OpenCV never blocks the caller:
:meth:`CameraSource.read` raises :class:`CameraStalled` when no frame arrives within its timeout (the
reader keeps reconnecting a stream that hung or closed, and the message says so) and
:class:`CameraEnded` when a file or folder is finished or the source was closed.

A frame that cannot be decoded (an unreadable image in a folder) is still delivered, with
``image = None`` and the reason in ``problem``, so the pipeline can log it and go on.

:func:`check_frame_size` is the guard of a file source before anything is reconstructed from it: every
image of a folder (by its header) and a video (by its stream) must be the size a calibration is for,
else one :class:`CameraError` line names the first file that is not and both sizes.

A Motion-JPEG stream over HTTP is read in OpenCV's raw mode (``CAP_PROP_FORMAT = -1``): each frame's JPEG
bytes exactly as the camera sent them (``Frame.jpeg``, which the run folder keeps, hal.raw_stream), decoded
with ``cv2.imdecode`` — the same decoder an offline re-reconstruction of those bytes uses, so both see the
same pixels. A stream whose packets are not JPEG (H.264 over RTSP) is decoded by FFmpeg as before.
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from hal.clock_map import ClockMap
from hal.errors import HalError
from hal.jpeg_stamp import CAMERA_PREFIX, jpeg_exposure_ns
from hal.raw_stream import FOLDER as RAW_FOLDER
from hal.raw_stream import INDEX as RAW_INDEX
from hal.raw_stream import RawStream

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
URL_SCHEMES = ("http://", "https://", "rtsp://", "rtsps://")
_EXIF_ORIENTATION = 0x0112  # the EXIF tag of how to turn the stored image for display


class CameraError(HalError):
    """A camera source that cannot be opened or read; the message names the source and what to check."""


class CameraStalled(CameraError):
    """No frame arrived within the timeout: the camera hangs, the stream stopped or the link is slow."""


class CameraEnded(CameraError):
    """The source has no more frames (end of a video file or folder, a stream that closed)."""


#: The problem of a frame whose JPEG bytes do not decode.
CORRUPT = "frame could not be decoded (corrupt)"


def decode_jpeg(jpeg: bytes | np.ndarray) -> np.ndarray | None:
    """A JPEG's image (H, W, 3) uint8 BGR, or None when it does not decode: the one decoder of camera bytes
    (live, stored and in the reconstruction's process), so all of them see the same pixels."""
    data = np.frombuffer(jpeg, np.uint8) if isinstance(jpeg, bytes | bytearray | memoryview) else jpeg
    return cv2.imdecode(data, cv2.IMREAD_COLOR)


@dataclass(frozen=True)
class Frame:
    """One camera frame: ``index`` counts the source's frames from 0, ``time_ns`` is ``time.monotonic_ns()``
    at arrival, ``image`` (H, W, 3) uint8 BGR or None (``problem`` says why); ``name`` the file, if any.

    A live Motion-JPEG source opened with ``decode=False`` leaves ``image`` None with no ``problem``: its
    ``jpeg`` is for the consumer to decode (:func:`decode_jpeg`), where the frame is used (the
    reconstruction's own process), not in the thread that receives the stream."""

    index: int
    time_ns: int
    image: np.ndarray | None
    problem: str = ""
    name: str = ""
    jpeg: bytes | None = None  # the encoded bytes as they arrived (Motion-JPEG streams), else None
    #: ``time.monotonic_ns()`` once ``image`` was decoded from ``jpeg`` (0: not decoded here)
    decoded_ns: int = 0
    #: the exposure the camera wrote into ``jpeg`` (hal.jpeg_stamp) on ``time.monotonic_ns()`` of this
    #: machine (one stamped on the camera's own clock mapped to it, hal.clock_map), 0 when it wrote none
    exposure_ns: int = 0


class CameraSource:
    """Common iteration and context handling; subclasses implement :meth:`read` and :meth:`close`."""

    description = "camera"
    live = False
    #: frame count when known (files and folders), else None
    length: int | None = None

    def read(self, timeout_s: float | None = None) -> Frame:  # pragma: no cover - abstract
        raise NotImplementedError

    def close(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def __iter__(self) -> Iterator[Frame]:
        while True:
            try:
                yield self.read()
            except CameraEnded:
                return

    def __enter__(self) -> CameraSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class ImageFolderSource(CameraSource):
    """The images of a folder in name order (png, jpg, bmp, tif)."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.files = sorted(p for p in self.folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not self.files:
            raise CameraError(f"{self.folder}: no images ({', '.join(IMAGE_SUFFIXES)}) in this folder")
        self.description = f"image folder {self.folder} ({len(self.files)} images)"
        self.length = len(self.files)
        self._next = 0

    def read(self, timeout_s: float | None = None) -> Frame:
        if self._next >= len(self.files):
            raise CameraEnded(f"{self.folder}: all {len(self.files)} images read")
        path = self.files[self._next]
        index = self._next
        self._next += 1
        image = imread_quiet(path)
        stamp = time.monotonic_ns()
        if image is None:
            return Frame(
                index, stamp, None, f"{path.name}: not a readable image (truncated or corrupt?)", path.name
            )
        return Frame(index, stamp, image, "", path.name)

    def close(self) -> None:
        self._next = len(self.files)

    def sizes(self) -> Iterator[tuple[Path, tuple[int, int] | None]]:
        """Each image's (width, height) px in name order, from its header (Pillow, without decoding the
        pixels); a file Pillow cannot place is decoded by OpenCV, and None if that fails too."""
        from PIL import Image, UnidentifiedImageError  # lazy: only the offline check reads headers

        for path in self.files:
            try:
                with Image.open(path) as im:
                    w, h = int(im.width), int(im.height)
                    # OpenCV turns an image as its EXIF orientation says: a quarter turn swaps the sides.
                    # Only what precedes the pixels is read: Pillow's getexif() of a PNG without an eXIf
                    # chunk before its image data decodes the whole image to look for one after it (OpenCV
                    # reads the chunks before the data only, too)
                    exif = im.getexif() if "exif" in im.info or im.format in ("JPEG", "MPO", "TIFF") else {}
                    turned = exif.get(_EXIF_ORIENTATION) in (5, 6, 7, 8)
                yield path, (h, w) if turned else (w, h)
                continue
            except (OSError, UnidentifiedImageError, Image.DecompressionBombError, ValueError):
                pass
            image = imread_quiet(path)
            yield path, None if image is None else (image.shape[1], image.shape[0])


_IMREAD_LOCK = threading.Lock()


def imread_quiet(path: Path) -> np.ndarray | None:
    """``cv2.imread`` (BGR) without OpenCV's own log lines on stderr for a damaged file: the caller says
    what is wrong with it, once, where it belongs (a frame's problem, a counted warning)."""
    log = cv2.utils.logging
    with _IMREAD_LOCK:  # the log level is process-wide
        level = log.getLogLevel()
        log.setLogLevel(log.LOG_LEVEL_SILENT)
        try:
            return cv2.imread(str(path), cv2.IMREAD_COLOR)
        finally:
            log.setLogLevel(level)


class VideoFileSource(CameraSource):
    """A video file, read frame by frame through OpenCV's FFmpeg backend."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise CameraError(f"{self.path}: no such video file")
        self.cap = cv2.VideoCapture(str(self.path), cv2.CAP_FFMPEG)
        if not self.cap.isOpened():
            raise CameraError(
                f"{self.path}: OpenCV cannot open this video (unsupported codec or not a video)"
            )
        n = int(self.cap.get(cv2.CAP_PROP_FRAME_COUNT))
        self.length = n if n > 0 else None
        self.fps = float(self.cap.get(cv2.CAP_PROP_FPS)) or None
        self.description = f"video file {self.path}"
        self._index = 0

    def frame_size(self) -> tuple[int, int] | None:
        """The stream's (width, height) px as the container says, or None when it does not say."""
        w, h = int(self.cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(self.cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        return (w, h) if w > 0 and h > 0 else None

    def read(self, timeout_s: float | None = None) -> Frame:
        ok, image = self.cap.read()
        if not ok:
            raise CameraEnded(f"{self.path}: end of video after {self._index} frames")
        frame = Frame(self._index, time.monotonic_ns(), image)
        self._index += 1
        return frame

    def close(self) -> None:
        self.cap.release()


class LiveSource(CameraSource):
    """A device index or a stream URL, read in a background thread that keeps the newest ``buffer`` frames.

    ``timeout_s`` is how long :meth:`read` waits for a frame before raising :class:`CameraStalled`;
    ``dropped`` counts frames overwritten before anyone read them, ``reconnects`` how often the stream
    was opened again after it stopped. ``decode=False``: a Motion-JPEG stream's frames are handed out
    undecoded (``Frame.jpeg``, ``image`` None): the thread only receives, so it keeps up with the stream
    however busy the process is; other streams are decoded by FFmpeg as always.
    """

    live = True

    def __init__(
        self,
        target: int | str,
        timeout_s: float = 2.0,
        buffer: int = 2,
        open_timeout_s: float = 10.0,
        decode: bool = True,
    ):
        self.target = target
        self.decode = decode
        self.timeout_s = float(timeout_s)
        self.description = f"camera device {target}" if isinstance(target, int) else f"camera stream {target}"
        params = [
            cv2.CAP_PROP_OPEN_TIMEOUT_MSEC,
            int(open_timeout_s * 1000),
            cv2.CAP_PROP_READ_TIMEOUT_MSEC,
            int(max(self.timeout_s, 0.5) * 1000),
        ]
        self._api = cv2.CAP_FFMPEG if isinstance(target, str) else cv2.CAP_ANY
        self._params = params
        # raw packets for http(s) streams (Motion JPEG); turned off if the first packet is not a JPEG
        self._raw = isinstance(target, str) and target.lower().startswith(("http://", "https://"))
        self.cap = self._open()
        if not self.cap.isOpened():
            raise CameraError(
                f"{self.description}: cannot open it through OpenCV (is the camera connected / the URL serving?)"
            )
        self._frames: collections.deque[Frame] = collections.deque(maxlen=max(1, buffer))
        self._cond = threading.Condition()
        self._closed = threading.Event()
        self._problem = ""
        self._count = 0
        self.dropped = 0
        self.reconnects = 0
        self.clock = ClockMap()  # the camera's own clock, where it stamps its exposures on it
        self._thread = threading.Thread(target=self._run, daemon=True, name="camera-reader")
        self._thread.start()

    def _open(self) -> cv2.VideoCapture:
        cap = cv2.VideoCapture(self.target, self._api, self._params)
        if self._raw and cap.isOpened() and not cap.set(cv2.CAP_PROP_FORMAT, -1):
            self._raw = False  # this OpenCV build cannot hand out packets: let FFmpeg decode
        return cap

    def _retrieve(self, cap: cv2.VideoCapture) -> tuple[np.ndarray | None, bytes | None]:
        """The grabbed frame: (image or None, its JPEG bytes in raw mode)."""
        ok, data = cap.retrieve()
        if not ok or data is None:
            return None, None
        if not self._raw:
            return data, None
        packet = np.ascontiguousarray(data).reshape(-1)
        jpeg = packet.tobytes()
        if not jpeg.startswith(b"\xff\xd8"):  # not Motion JPEG: reopen, decoded by FFmpeg from now on
            self._raw = False
            cap.release()
            self.cap = self._open()
            return None, None
        return (decode_jpeg(packet) if self.decode else None), jpeg

    def _run(self) -> None:
        cap = self.cap
        while not self._closed.is_set():
            ok = cap.grab()
            stamp = time.monotonic_ns()
            if self._closed.is_set():
                break
            if not ok:
                # a hung or closed stream: say so to readers and keep trying to get it back
                with self._cond:
                    self._problem = "the stream stopped delivering frames; reconnecting"
                    self._cond.notify_all()
                cap.release()
                if self._closed.wait(0.2):
                    break
                cap = self._open()
                self.cap = cap
                self.reconnects += 1
                continue
            image, jpeg = self._retrieve(cap)
            decoded = time.monotonic_ns() if image is not None and jpeg is not None else 0
            if cap is not self.cap:  # reopened out of raw mode: that packet was not a frame we can show
                cap = self.cap
                continue
            undecoded = image is None and jpeg is not None and not self.decode
            problem = "" if image is not None or undecoded else CORRUPT
            exposure = self._exposure_ns(jpeg, stamp)
            frame = Frame(
                self._count, stamp, image, problem, jpeg=jpeg, decoded_ns=decoded, exposure_ns=exposure
            )
            with self._cond:
                self._problem = ""
                if len(self._frames) == self._frames.maxlen:
                    self.dropped += 1
                self._frames.append(frame)
                self._count += 1
                self._cond.notify_all()

    def _exposure_ns(self, jpeg: bytes | None, arrival_ns: int) -> int:
        """The exposure a frame's JPEG was stamped with, on this machine's clock (0: none): as stamped, or
        from the camera's own clock through :attr:`clock`."""
        exposure = jpeg_exposure_ns(jpeg)
        if exposure is not None:
            return exposure
        own = jpeg_exposure_ns(jpeg, CAMERA_PREFIX)
        return 0 if own is None else self.clock.map(own, arrival_ns)

    def read(self, timeout_s: float | None = None) -> Frame:
        timeout = self.timeout_s if timeout_s is None else float(timeout_s)
        deadline = time.monotonic() + timeout
        with self._cond:
            while not self._frames:
                if self._closed.is_set():
                    raise CameraEnded(f"{self.description}: closed")
                left = deadline - time.monotonic()
                if left <= 0:
                    why = self._problem or "camera hung or stream stalled"
                    raise CameraStalled(f"{self.description}: no frame for {timeout:.1f} s ({why})")
                self._cond.wait(left)
            return self._frames.popleft()

    def close(self) -> None:
        self._closed.set()
        with self._cond:
            self._cond.notify_all()
        self._thread.join(timeout=max(3.0, self.timeout_s + 1.0))
        self.cap.release()


class RawStreamSource(CameraSource):
    """A stored camera stream (hal.raw_stream: a run folder's ``camera/``), positions ``start``..``stop``.
    Frames carry their stored JPEG bytes and ``time_ns`` = their arrival since the trial's start, ns."""

    def __init__(self, folder: str | Path, start: int = 0, stop: int | None = None) -> None:
        self.stream = RawStream(folder)
        self.description = f"raw camera stream {self.stream.folder} ({len(self.stream)} frames)"
        self.start = max(0, start)
        self.stop = len(self.stream) if stop is None else min(stop, len(self.stream))
        self.length = max(0, self.stop - self.start)
        self._frames = self.stream.range(self.start, self.stop)

    def read(self, timeout_s: float | None = None) -> Frame:
        raw = next(self._frames, None)
        if raw is None:
            raise CameraEnded(f"{self.stream.folder}: all {self.length} frames read")
        image = decode_jpeg(raw.jpeg)
        stamp = round(raw.time_s * 1e9) if np.isfinite(raw.time_s) else 0
        problem = "" if image is not None else f"frame {raw.frame}: not a decodable JPEG (corrupt)"
        return Frame(
            raw.frame, stamp, image, problem, jpeg=raw.jpeg, exposure_ns=jpeg_exposure_ns(raw.jpeg) or 0
        )

    def close(self) -> None:
        self._frames = iter(())


def raw_stream_folder(path: Path) -> Path | None:
    """The raw-stream folder of ``path`` (a run folder or its ``camera/``), or None."""
    for folder in (path / RAW_FOLDER, path):
        if (folder / RAW_INDEX).is_file():
            return folder
    return None


#: Frames a live source opened with ``decode=False`` keeps for its reader: undecoded frames are small
#: (~170 kB), and a reader that takes every frame (the online reconstruction) should never lose one to a
#: moment's stall; a second at 30 fps.
UNDECODED_BUFFER = 30


def open_source(spec: int | str | Path, timeout_s: float = 2.0, decode: bool = True) -> CameraSource:
    """Open a camera source from its description: an int (or digits) is a device index, an http(s)/rtsp
    URL a stream, a run folder (or its ``camera/``) its stored stream, a folder a folder of images, a file a
    video. ``timeout_s`` applies to live sources; ``decode=False`` leaves a live Motion-JPEG stream's frames
    undecoded for the consumer (:class:`LiveSource`), with a buffer of :data:`UNDECODED_BUFFER` frames."""
    live = {} if decode else {"decode": False, "buffer": UNDECODED_BUFFER}
    if isinstance(spec, int) or (isinstance(spec, str) and spec.isdigit()):
        return LiveSource(int(spec), timeout_s, **live)
    text = str(spec)
    if text.lower().startswith(URL_SCHEMES):
        return LiveSource(text, timeout_s, **live)
    path = Path(text)
    if path.is_dir():
        raw = raw_stream_folder(path)
        return RawStreamSource(raw) if raw is not None else ImageFolderSource(path)
    if path.is_file():
        return VideoFileSource(path)
    raise CameraError(
        f"camera source {text!r}: not a device index, an http/rtsp URL, a folder of images or a video file"
    )


def check_frame_size(source: CameraSource, width: int, height: int, expected_by: str) -> list[Path]:
    """Before any frame is read: raise :class:`CameraError` naming the first image of a folder (or the
    video) that is not ``width``×``height`` px, the size ``expected_by`` (e.g. the calibration file) is for.
    Returns the images of a folder that cannot be read at all (each still gives a frame whose ``problem``
    says so); a folder with no readable image is refused. Live sources are checked frame by frame
    downstream (their size can only be known from a frame)."""
    want = f"{width}×{height}"
    fix = f"give the frames of the camera {expected_by} was made for, or that camera's calibration"
    if isinstance(source, VideoFileSource):
        size = source.frame_size()
        if size is not None and size != (width, height):
            raise CameraError(
                f"{source.path}: its frames are {size[0]}×{size[1]} but {expected_by} is for {want}; {fix}"
            )
        return []
    if not isinstance(source, ImageFolderSource):
        return []
    unreadable = []
    for path, size in source.sizes():
        if size is None:
            unreadable.append(path)
        elif size != (width, height):
            raise CameraError(f"{path}: {size[0]}×{size[1]} but {expected_by} is for {want}; {fix}")
    if len(unreadable) == len(source.files):
        raise CameraError(
            f"{source.folder}: none of its {len(source.files)} images can be read (first: {unreadable[0].name})"
        )
    return unreadable

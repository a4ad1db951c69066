"""Camera sources on real files through OpenCV: folders, videos, bad specs, a URL nobody serves."""

from __future__ import annotations

import itertools
import socket

import cv2
import numpy as np
import pytest

from hal.camera import CameraEnded, CameraError, ImageFolderSource, VideoFileSource, open_source


def _img(k: int) -> np.ndarray:
    img = np.zeros((96, 128, 3), np.uint8)
    cv2.putText(img, str(k), (20, 70), cv2.FONT_HERSHEY_SIMPLEX, 2.0, (255, 255, 255), 3)
    return img


def test_image_folder_in_name_order_with_a_bad_file(tmp_path):
    for k in (2, 0, 1):
        cv2.imwrite(str(tmp_path / f"img_{k}.png"), _img(k))
    (tmp_path / "img_3.jpg").write_bytes(b"\xff\xd8 truncated")
    (tmp_path / "notes.txt").write_text("not an image")
    src = open_source(tmp_path)
    assert isinstance(src, ImageFolderSource) and src.length == 4
    frames = list(src)
    assert [f.name for f in frames] == ["img_0.png", "img_1.png", "img_2.png", "img_3.jpg"]
    assert [f.index for f in frames] == [0, 1, 2, 3]
    assert all(b.time_ns > a.time_ns for a, b in itertools.pairwise(frames))
    assert frames[3].image is None and "not a readable image" in frames[3].problem
    with pytest.raises(CameraEnded):
        src.read()


def test_video_file_reads_to_its_end(tmp_path):
    path = tmp_path / "v.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 10.0, (128, 96))
    for k in range(5):
        w.write(_img(k))
    w.release()
    with open_source(str(path)) as src:
        assert isinstance(src, VideoFileSource)
        frames = list(src)
    assert len(frames) == 5
    assert frames[0].image.shape == (96, 128, 3)
    with pytest.raises(CameraEnded, match="end of video after 5 frames"):
        src.read()


def test_bad_sources_are_named(tmp_path):
    with pytest.raises(CameraError, match="not a device index"):
        open_source(str(tmp_path / "missing.mp4"))
    with pytest.raises(CameraError, match="no images"):
        open_source(tmp_path)
    bad = tmp_path / "bad.avi"
    bad.write_bytes(b"garbage" * 100)
    with pytest.raises(CameraError, match="cannot open this video"):
        open_source(str(bad))


@pytest.mark.timeout(30)
def test_a_url_nobody_serves_fails_to_open(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(CameraError, match="cannot open it"):
        open_source(f"http://127.0.0.1:{port}/stream.mjpg", timeout_s=1.0)

"""The guard of a file source: every image (by its header) or the video must be the calibration's size."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from PIL import Image

from hal.camera import CameraError, ImageFolderSource, VideoFileSource, check_frame_size


def _png(path, w, h):
    cv2.imwrite(str(path), np.full((h, w, 3), 90, np.uint8))


def test_the_first_image_of_another_size_is_named_with_both_sizes(tmp_path):
    _png(tmp_path / "a.png", 64, 48)
    _png(tmp_path / "b.png", 32, 24)
    _png(tmp_path / "c.png", 32, 24)
    with pytest.raises(CameraError) as info:
        check_frame_size(ImageFolderSource(tmp_path), 64, 48, "calib.toml")
    assert str(info.value).startswith(f"{tmp_path / 'b.png'}: 32×24 but calib.toml is for 64×48; ")
    assert "\n" not in str(info.value)


def test_unreadable_images_are_returned_and_a_folder_of_nothing_else_refused(tmp_path):
    _png(tmp_path / "a.png", 64, 48)
    (tmp_path / "b.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")
    assert check_frame_size(ImageFolderSource(tmp_path), 64, 48, "calib.toml") == [tmp_path / "b.png"]
    (tmp_path / "a.png").write_bytes(b"")
    with pytest.raises(CameraError, match=r"none of its 2 images can be read \(first: a.png\)"):
        check_frame_size(ImageFolderSource(tmp_path), 64, 48, "calib.toml")


def test_the_size_from_the_header_is_the_size_opencv_decodes(tmp_path):
    # a camera that stores its pictures on their side with an EXIF "turn a quarter" tag: OpenCV turns
    # them on reading, so the header's sizes swap
    exif = Image.Exif()
    exif[0x0112] = 6
    Image.new("RGB", (48, 64), (90, 90, 90)).save(tmp_path / "turned.jpg", exif=exif)
    decoded = cv2.imread(str(tmp_path / "turned.jpg"), cv2.IMREAD_COLOR)
    sizes = dict(ImageFolderSource(tmp_path).sizes())
    assert sizes[tmp_path / "turned.jpg"] == (decoded.shape[1], decoded.shape[0]) == (64, 48)
    assert check_frame_size(ImageFolderSource(tmp_path), 64, 48, "calib.toml") == []


def test_a_png_header_gives_its_size_without_decoding_the_pixels(tmp_path, monkeypatch):
    from PIL import ImageFile

    _png(tmp_path / "plain.png", 64, 48)
    # a PNG whose eXIf chunk (before its pixels) says "turn a quarter": OpenCV turns it, so must the check
    exif = Image.Exif()
    exif[0x0112] = 6
    Image.new("RGB", (48, 64), (90, 90, 90)).save(tmp_path / "turned.png", exif=exif)
    decoded = cv2.imread(str(tmp_path / "turned.png"), cv2.IMREAD_COLOR)

    def no_decoding(self):
        raise AssertionError(f"{self.filename}: its pixels were decoded to read its size")

    # Pillow's getexif() of a PNG with no eXIf chunk before its pixels decodes the image to look after them
    monkeypatch.setattr(ImageFile.ImageFile, "load", no_decoding)
    sizes = dict(ImageFolderSource(tmp_path).sizes())
    assert sizes[tmp_path / "plain.png"] == (64, 48)
    assert sizes[tmp_path / "turned.png"] == (decoded.shape[1], decoded.shape[0]) == (64, 48)


def test_a_video_of_another_size_is_named(tmp_path):
    video = tmp_path / "v.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"MJPG"), 25.0, (64, 48))
    for _ in range(2):
        writer.write(np.full((48, 64, 3), 90, np.uint8))
    writer.release()
    src = VideoFileSource(video)
    try:
        assert src.frame_size() == (64, 48)
        assert check_frame_size(src, 64, 48, "calib.toml") == []
        with pytest.raises(CameraError, match=r"v.avi: its frames are 64×48 but calib.toml is for 128×96"):
            check_frame_size(src, 128, 96, "calib.toml")
    finally:
        src.close()

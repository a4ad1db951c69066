"""A frame's exposure stamp in its JPEG (hal.jpeg_stamp): written, read back, the image unchanged, and
nothing made up from a JPEG that does not carry one."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from hal.camera import decode_jpeg
from hal.jpeg_stamp import PREFIX, jpeg_exposure_ns, stamp_jpeg


def _jpeg() -> bytes:
    img = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    return buf.tobytes()


def test_a_stamp_is_read_back_and_the_pixels_are_the_same():
    plain = _jpeg()
    stamped = stamp_jpeg(plain, 1_234_567_890_123)
    assert jpeg_exposure_ns(stamped) == 1_234_567_890_123
    np.testing.assert_array_equal(decode_jpeg(stamped), decode_jpeg(plain))


def test_a_jpeg_without_a_stamp_or_with_a_foreign_comment_has_none():
    plain = _jpeg()
    assert jpeg_exposure_ns(plain) is None
    assert jpeg_exposure_ns(None) is None
    assert jpeg_exposure_ns(b"not a jpeg") is None
    other = b"\xff\xd8\xff\xfe\x00\x07hello" + plain[2:]
    assert jpeg_exposure_ns(other) is None
    # a stamp whose number is damaged is no stamp
    bad = b"\xff\xd8\xff\xfe" + (len(PREFIX) + 5).to_bytes(2, "big") + PREFIX + b"12x" + plain[2:]
    assert jpeg_exposure_ns(bad) is None


@pytest.mark.parametrize("cut", [3, 5, 9, 20])
def test_a_truncated_header_reads_as_no_stamp_without_raising(cut):
    assert jpeg_exposure_ns(stamp_jpeg(_jpeg(), 42)[:cut]) is None


def test_a_stamp_after_other_header_segments_is_found():
    plain = _jpeg()  # OpenCV writes an APP0 (JFIF) segment first: put the comment after it
    app0 = 2 + 2 + int.from_bytes(plain[4:6], "big")
    payload = PREFIX + b"77"
    com = b"\xff\xfe" + (len(payload) + 2).to_bytes(2, "big") + payload
    assert jpeg_exposure_ns(plain[:app0] + com + plain[app0:]) == 77

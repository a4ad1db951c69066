"""The stored camera stream: frames come back byte for byte by position, and a folder cut off by a crash
reads up to its last whole frame."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from hal.camera import RawStreamSource, open_source
from hal.raw_stream import INDEX, STREAM, RawStream, RawStreamError, RawStreamWriter


def _jpeg(k: int) -> bytes:
    img = np.full((24, 32, 3), 10 * k % 256, np.uint8)
    ok, buf = cv2.imencode(".jpg", img)
    assert ok
    return buf.tobytes()


def _write(folder: Path, n: int = 6) -> list[bytes]:
    frames = [_jpeg(k) for k in range(n)]
    w = RawStreamWriter(folder, "calib text")
    for k, data in enumerate(frames):
        w.write(k + 3, 0.1 * k, data)
    w.close()
    return frames


def test_frames_come_back_by_position_byte_for_byte(tmp_path: Path) -> None:
    frames = _write(tmp_path)
    s = RawStream(tmp_path)
    assert len(s) == 6 and s.skipped == 0
    assert [f.jpeg for f in s.range(0, 6)] == frames
    assert s[4].frame == 7 and s[4].time_s == pytest.approx(0.4) and s[4].jpeg == frames[4]
    assert [f.frame for f in s.range(2, 4)] == [5, 6]
    assert (tmp_path / "calib.toml").read_text() == "calib text"


def test_exposures_come_back_and_an_index_without_the_column_still_reads(tmp_path: Path) -> None:
    w = RawStreamWriter(tmp_path)
    w.write(0, 0.5, _jpeg(1), exposure_s=0.375)
    w.write(1, 0.6, _jpeg(2))  # a camera that did not stamp this frame
    w.close()
    s = RawStream(tmp_path)
    assert s[0].exposure_s == pytest.approx(0.375) and np.isnan(s[1].exposure_s)
    index = tmp_path / INDEX
    lines = index.read_text().splitlines()
    old = ["frame,time_s,offset,size"] + [",".join(line.split(",")[:4]) for line in lines[1:]]
    index.write_text("\n".join(old) + "\n")  # a folder written before exposures were kept
    s = RawStream(tmp_path)
    assert len(s) == 2 and s.skipped == 0 and np.isnan(s.exposures_s).all()
    assert s[1].time_s == pytest.approx(0.6)


def test_a_last_row_cut_mid_write_is_left_out_even_where_it_parses(tmp_path: Path) -> None:
    frames = _write(tmp_path, n=3)
    index = tmp_path / INDEX
    # a whole row would be "3,0.3,<offset>,<size>,": cut after two digits of its size it still parses
    offset = sum(map(len, frames))
    (tmp_path / STREAM).write_bytes((tmp_path / STREAM).read_bytes() + _jpeg(9))
    index.write_text(index.read_text() + f"3,0.3,{offset},{str(len(_jpeg(9)))[:2]}")
    s = RawStream(tmp_path)
    assert len(s) == 3 and s.skipped == 1 and "cut off" in s.problems[0]


def test_a_frame_number_beyond_64_bits_is_an_unreadable_row_not_an_overflow(tmp_path: Path) -> None:
    _write(tmp_path, n=2)
    index = tmp_path / INDEX
    lines = index.read_text().splitlines()
    lines[1] = "9" * 30 + "," + ",".join(lines[1].split(",")[1:])
    index.write_text("\n".join(lines) + "\n")
    s = RawStream(tmp_path)
    assert len(s) == 1 and s.skipped == 1 and "out of range" in s.problems[0]


def test_a_stream_cut_mid_frame_keeps_the_whole_frames(tmp_path: Path) -> None:
    frames = _write(tmp_path)
    stream = tmp_path / STREAM
    stream.write_bytes(stream.read_bytes()[: sum(map(len, frames[:4])) + 10])
    index = tmp_path / INDEX
    index.write_text(index.read_text() + "9,0.9,12")  # and an index row cut off mid-line
    s = RawStream(tmp_path)
    assert len(s) == 4 and s.skipped == 3
    assert any("past the end" in p for p in s.problems) and any("cut off" in p for p in s.problems)


def test_a_folder_without_a_stream_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(RawStreamError, match="missing"):
        RawStream(tmp_path)
    (tmp_path / STREAM).write_bytes(b"")
    (tmp_path / INDEX).write_text("a,b\n")
    with pytest.raises(RawStreamError, match="header"):
        RawStream(tmp_path)


def test_a_run_folder_opens_as_its_stored_stream(tmp_path: Path) -> None:
    frames = _write(tmp_path / "camera")
    src = open_source(tmp_path)
    assert isinstance(src, RawStreamSource) and src.length == 6
    got = list(src)
    assert [f.jpeg for f in got] == frames and all(f.image is not None for f in got)
    assert got[1].index == 4 and got[1].time_ns == 100_000_000

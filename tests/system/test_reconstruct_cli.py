"""``softhand reconstruct`` in its own process on a folder of images and on a video file:
frames.csv with docs/run-folder.md's columns, bad frames named, a recording read back by rerun's reader."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from rerun.chunk import RrdReader

from analysis.runfolder import frame_columns as analysis_columns
from kinematics.model import HandModel
from kinematics.names import FINGERS
from sim.render import Renderer
from vision.calib import default_calib_path, load_calib, ortho_calib_path, pinhole_calib_path, sim_calib
from vision.frame_record import frame_columns

ROOT = Path(__file__).resolve().parents[2]


def _frames(n: int, seed: int = 5, calib=None):
    model = HandModel()
    renderer = Renderer(calib or sim_calib(), model, seed=seed)
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        cfg = model.random_config(rng, margin=0.15)
        out.append((cfg, renderer.render(cfg, frame_index=k).image))
    return out


def _run(source: Path, out: Path, env_cache: Path, calib: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "softhand",
            "reconstruct",
            str(source),
            "--calib",
            str(calib or default_calib_path()),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
        env={"SOFTHAND_CACHE": str(env_cache), "PATH": "/usr/bin:/bin"},
    )


def _read_rows(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with path.open(newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        return list(reader.fieldnames or []), list(reader)


def test_columns_are_the_contract():
    assert frame_columns() == analysis_columns()


@pytest.mark.timeout(120)
def test_reconstruct_a_folder_of_images(tmp_path):
    folder = tmp_path / "images"
    folder.mkdir()
    frames = _frames(5)
    for k, (_, img) in enumerate(frames):
        cv2.imwrite(str(folder / f"frame_{k:03d}.png"), img)
    (folder / "frame_005.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")  # a damaged file
    cv2.imwrite(str(folder / "frame_006.png"), np.zeros((960, 1280, 3), np.uint8))  # lights off
    out = tmp_path / "run"
    proc = _run(folder, out, tmp_path / "cache")
    assert proc.returncode == 4, proc.stderr  # finished, but a frame could not be read
    assert "7 frames" in proc.stdout
    # the damaged file is skipped and counted, its row says why
    assert "softhand: warning: 1 of 7 images could not be read and were skipped" in proc.stderr
    assert "first: frame_005.png" in proc.stderr
    cols, rows = _read_rows(out / "frames.csv")
    assert cols == analysis_columns()
    assert [int(r["frame"]) for r in rows] == list(range(7))
    for (cfg, _), row in zip(frames, rows[:5], strict=True):
        assert row["failure"] == "" and row["ok"] == "1", row["failure"]
        got = [float(row[f"{f}_theta_deg"]) for f in FINGERS]
        assert got == pytest.approx(np.degrees(cfg.theta), abs=3.0)
        assert row["F1_pressure_kpa"] == "" and row["P3_setpoint_kpa"] == ""  # unknown offline: empty
        # each finger's quality: a residual in mm and at least the two views a 3D tip needs
        assert all(float(row[f"{f}_residual_mm"]) >= 0.0 and int(row[f"{f}_views"]) >= 2 for f in FINGERS)
    assert [r["source"] for r in rows] == [f"frame_{k:03d}.png" for k in range(7)]
    assert "not a readable image" in rows[5]["failure"]
    assert "black frame" in rows[6]["failure"]
    for row in rows[5:]:
        assert row["ok"] == "0" and row["F1_theta_deg"] == "" and row["F1_tip_x_mm"] == ""

    verify = subprocess.run(
        [str(Path(sys.executable).with_name("rerun")), "rrd", "verify", str(out / "trial.rrd")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert verify.returncode == 0, verify.stderr
    reader = RrdReader(out / "trial.rrd")
    assert reader.recordings()
    entities = {c.entity_path for c in reader.stream()}
    for e in (
        "/camera/image",
        "/camera/tips",
        "/hand/pose/tips",
        "/hand/pose/fingers",
        "/hand/F1/theta_deg",
        "/hand/P2/phi_deg",
        "/hand/frame",
    ):
        assert e in entities, (e, sorted(entities))
    assert reader.blueprints()
    thetas = []
    for chunk in reader.stream():
        if chunk.entity_path == "/hand/F2/theta_deg":
            rb = chunk.to_record_batch()
            thetas += [x[0] for x in rb.column("Scalars:scalars").to_pylist()]
    assert thetas == pytest.approx([float(r["F2_theta_deg"]) for r in rows[:5]], abs=1e-3)


@pytest.mark.timeout(120)
def test_reconstruct_a_video_file(tmp_path):
    video = tmp_path / "trial.avi"
    frames = _frames(4, seed=9)
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"MJPG"), 25.0, (1280, 960))
    assert writer.isOpened()
    for _, img in frames:
        writer.write(img)
    writer.release()
    out = tmp_path / "run"
    proc = _run(video, out, tmp_path / "cache")
    assert proc.returncode == 0, proc.stderr
    _, rows = _read_rows(out / "frames.csv")
    assert len(rows) == 4
    assert all(r["source"] == "" for r in rows)  # one file: no per-frame source
    assert [float(r["time_s"]) for r in rows] == pytest.approx([0.0, 0.04, 0.08, 0.12])
    ok = [r for r in rows if r["ok"] == "1"]
    assert len(ok) >= 3
    for (cfg, _), row in zip(frames, rows, strict=True):
        if row["ok"] == "1":
            assert float(row["F3_theta_deg"]) == pytest.approx(np.degrees(cfg.theta[2]), abs=3.0)


def test_a_file_opencv_cannot_read_is_one_line_without_opencv_warnings(tmp_path):
    bad = tmp_path / "noise.avi"
    bad.write_bytes(np.random.default_rng(0).integers(0, 256, 20_000, dtype=np.uint8).tobytes())
    proc = _run(bad, tmp_path / "run", tmp_path / "cache")
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"softhand: error: {bad}: OpenCV cannot open this video (unsupported codec or not a video)"
    ], proc.stderr


def test_an_earlier_reconstruction_is_not_overwritten_silently(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "frames.csv").write_text("frame\n0\n", encoding="utf-8")
    (tmp_path / "images").mkdir()
    proc = _run(tmp_path / "images", out, tmp_path / "cache")
    assert proc.returncode == 2 and "already holds frames.csv" in proc.stderr and "--force" in proc.stderr
    assert (out / "frames.csv").read_text(encoding="utf-8") == "frame\n0\n"


def test_a_missing_source_is_one_clear_line(tmp_path):
    proc = _run(tmp_path / "nothing.avi", tmp_path / "run", tmp_path / "cache")
    assert proc.returncode == 2
    assert "no such video file or folder" in proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.timeout(120)
def test_frames_of_another_size_are_refused_before_anything_is_reconstructed(tmp_path):
    """Images (or a video) of another camera than the calibration's: exit 2, one line naming the first
    file that does not fit and both sizes; no output written."""
    folder = tmp_path / "images"
    folder.mkdir()
    for k in range(3):
        cv2.imwrite(str(folder / f"small_{k}.png"), np.full((480, 640, 3), 90, np.uint8))
    proc = _run(folder, tmp_path / "run", tmp_path / "cache")
    assert proc.returncode == 2, proc.stdout + proc.stderr
    line = f"softhand: error: {folder / 'small_0.png'}: 640×480 but {default_calib_path()} is for 1280×960"
    assert proc.stderr.startswith(line) and proc.stderr.count("\n") == 1, proc.stderr
    assert not (tmp_path / "run").exists()
    # one misfit in a folder of the right size is named the same way
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    for k, (_, img) in enumerate(_frames(2)):
        cv2.imwrite(str(mixed / f"frame_{k}.png"), img)
    cv2.imwrite(str(mixed / "frame_1a.jpg"), np.full((600, 800, 3), 90, np.uint8))
    proc = _run(mixed, tmp_path / "run", tmp_path / "cache")
    assert proc.returncode == 2 and f"{mixed / 'frame_1a.jpg'}: 800×600 but" in proc.stderr, proc.stderr
    video = tmp_path / "small.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"MJPG"), 25.0, (640, 480))
    assert writer.isOpened()
    for _ in range(3):
        writer.write(np.full((480, 640, 3), 90, np.uint8))
    writer.release()
    proc = _run(video, tmp_path / "run", tmp_path / "cache")
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert proc.stderr.startswith(f"softhand: error: {video}: its frames are 640×480 but ") and (
        proc.stderr.count("\n") == 1
    ), proc.stderr


def test_a_folder_of_unreadable_images_is_refused(tmp_path):
    folder = tmp_path / "images"
    folder.mkdir()
    for k in range(2):
        (folder / f"frame_{k}.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")
    proc = _run(folder, tmp_path / "run", tmp_path / "cache")
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "none of its 2 images can be read (first: frame_0.png)" in proc.stderr


@pytest.mark.timeout(180)
def test_pinhole_frames_reconstruct_through_the_pinhole_calibration(tmp_path):
    """JPEG frames drawn through the rig's pinhole optics, reconstructed in another process with the pinhole
    calib.toml (rays, triangulation) and with the orthographic one: the pinhole model places the tips, the
    orthographic model misplaces them by millimetres."""
    folder = tmp_path / "images"
    folder.mkdir()
    model = HandModel()
    renderer = Renderer(load_calib(pinhole_calib_path()), model, seed=4)
    rng = np.random.default_rng(4)
    truths = []
    for k in range(3):
        cfg = model.random_config(rng, margin=0.15)
        truth = renderer.render(cfg, frame_index=k)
        truths.append((cfg, truth.pose.tips))
        cv2.imwrite(str(folder / f"frame_{k:03d}.jpg"), truth.image, [cv2.IMWRITE_JPEG_QUALITY, 90])
    tip_err = {}
    for name, calib in (("pinhole", pinhole_calib_path()), ("ortho", ortho_calib_path())):
        out = tmp_path / name
        proc = _run(folder, out, tmp_path / "cache", calib)
        assert proc.returncode == 0, proc.stderr
        _, rows = _read_rows(out / "frames.csv")
        assert len(rows) == 3
        errs = []
        for (cfg, tips), row in zip(truths, rows, strict=True):
            if name == "pinhole":
                assert row["ok"] == "1", row["failure"]
                got = [float(row[f"{f}_theta_deg"]) for f in FINGERS]
                assert got == pytest.approx(np.degrees(cfg.theta), abs=2.0)
            for i, f in enumerate(FINGERS):
                cell = row[f"{f}_tip_x_mm"]
                if cell:
                    p = np.array([float(row[f"{f}_tip_{a}_mm"]) for a in "xyz"])
                    errs.append(float(np.linalg.norm(p - tips[i])))
        tip_err[name] = float(np.median(errs))
    assert tip_err["pinhole"] < 0.3
    assert tip_err["ortho"] > 3 * tip_err["pinhole"]


def test_a_rig_file_given_as_calib_is_refused_before_any_work(tmp_path):
    (tmp_path / "images").mkdir()
    rig = ROOT / "examples" / "rigs" / "sim.toml"
    proc = _run(tmp_path / "images", tmp_path / "run", tmp_path / "cache", calib=rig)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    line = proc.stderr.strip()
    assert line.startswith(f"softhand: error: --calib: {rig}: this is a rig file") and "\n" not in line, line
    assert "[image]" in line and "examples/calib/sim.toml" in line, "it says what a calibration looks like"
    assert not (tmp_path / "run").exists()

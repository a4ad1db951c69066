"""``softhand reconstruct`` on stored camera streams, in its own process: on a real LocalCluster (two worker
processes) byte-identical to the serial result, a worker killed mid-batch recovered by Dask, a killed batch
resumed redoing only what was unfinished, and bad inputs named in their rows while the batch goes on."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rerun.chunk import RrdReader

from hal.raw_stream import RawStream
from sim.raw_run import write_raw_run

pytestmark = pytest.mark.system
ROOT = Path(__file__).resolve().parents[2]
FRAMES = 12  # per run; six chunks of four over the two runs, as few frames as the chunk logic needs
CHUNK = "4"


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    base = tmp_path_factory.mktemp("runs")
    out = []
    for seed in (1, 2):
        run = base / f"run-{seed}"
        write_raw_run(run, FRAMES, seed=seed)
        out.append(run)
    return out


def _cmd(*args: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "softhand",
        "reconstruct",
        *args,
        "--chunk-frames",
        CHUNK,
        "--quiet",
        "--json",
    ]


def _run(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run(_cmd(*args), capture_output=True, text=True, cwd=ROOT, timeout=timeout)


@pytest.fixture(scope="module")
def serial(runs: list[Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("serial")
    proc = _run(*map(str, runs), "--out", str(out), "--workers", "0")
    assert proc.returncode == 0, proc.stderr
    return out


def _logged_images(rrd: Path) -> list[bytes]:
    """The blobs of ``camera/image`` in a recording, read back with rerun's own reader."""
    blobs = []
    for chunk in RrdReader(rrd).stream():
        if chunk.entity_path == "/camera/image":
            for cell in chunk.to_record_batch().column("EncodedImage:blob").to_pylist():
                blobs.extend(bytes(b) for b in cell)
    return blobs


def _frames(out: Path, key: str) -> bytes:
    return (out / key / "frames.csv").read_bytes()


def _descendants(pid: int) -> list[int]:
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            children.setdefault(ppid, []).append(int(entry))
    out, todo = [], [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out.append(c)
            todo.append(c)
    return out


def _wait_for(predicate, timeout_s: float, proc: subprocess.Popen) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert proc.poll() is None, proc.communicate()[1]
        assert time.monotonic() < deadline, "timed out waiting"
        time.sleep(0.05)


def _chunks_done(out: Path) -> int:
    return len(list(out.glob("**/chunks/*.csv")))


# one batch on two workers, one of them killed mid-batch, shows both: the result of a parallel batch is
# byte-identical to the serial one, and Dask recovers a lost worker (a batch of its own for each: ~15 s more)
@pytest.mark.timeout(300)
def test_two_workers_one_killed_mid_batch_are_byte_identical_to_serial_and_load_once_each(
    runs: list[Path], serial: Path, tmp_path: Path
) -> None:
    proc = subprocess.Popen(
        _cmd(*map(str, runs), "--out", str(tmp_path), "--workers", "2"),
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        _wait_for(lambda: _chunks_done(tmp_path) >= 1, 200, proc)
        # the worker processes are the leaves of the tree under the command (client → nanny → worker)
        tree = _descendants(proc.pid)
        leaves = [p for p in tree if not _descendants(p)]
        workers = [p for p in leaves if b"python" in Path(f"/proc/{p}/cmdline").read_bytes()]
        assert workers, "no worker process found"
        os.kill(workers[0], signal.SIGKILL)
        out, err = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    report = json.loads(out)
    assert report["frames"] == 2 * FRAMES and report["chunks"] == 6
    assert report["worker_processes"] >= 2
    assert report["state_loads"] <= report["worker_processes"]  # once per worker, not per chunk
    for key in ("run-1", "run-2"):
        assert _frames(tmp_path, key) == _frames(serial, key)
        rows = _frames(tmp_path, key).decode().splitlines()
        assert len(rows) == FRAMES + 1
    # the recording's camera images are the stored stream's own JPEG bytes, not a second encoding
    stored = [raw.jpeg for raw in RawStream(runs[0] / "camera").range(0, FRAMES)]
    logged = _logged_images(tmp_path / "run-1" / "trial.rrd")
    assert len(logged) == FRAMES and sorted(logged) == sorted(stored)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["status"] == "complete"
    assert [i["key"] for i in manifest["fingerprint"]["inputs"]] == ["run-1", "run-2"]
    assert manifest["fingerprint"]["inputs"][0]["calib_sha256"]
    check = subprocess.run(
        [
            str(Path(sys.executable).with_name("rerun")),
            "rrd",
            "verify",
            str(tmp_path / "run-1" / "trial.rrd"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert check.returncode == 0, check.stderr


@pytest.mark.timeout(300)
def test_a_killed_batch_resumes_with_only_the_unfinished_chunks(
    runs: list[Path], serial: Path, tmp_path: Path
) -> None:
    proc = subprocess.Popen(
        _cmd(*map(str, runs), "--out", str(tmp_path), "--workers", "0"),
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        _wait_for(lambda: _chunks_done(tmp_path) >= 2, 200, proc)
        proc.kill()
        proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    done = _chunks_done(tmp_path)
    assert 2 <= done < 6
    again = _run(*map(str, runs), "--out", str(tmp_path), "--workers", "0")
    assert again.returncode == 0, again.stderr
    report = json.loads(again.stdout)
    assert report["chunks_reused"] == done and report["chunks"] == 6
    for key in ("run-1", "run-2"):
        assert _frames(tmp_path, key) == _frames(serial, key)
    other = _run(str(runs[0]), "--out", str(tmp_path), "--workers", "0")
    assert other.returncode == 2 and "--fresh" in other.stderr  # another batch's output is not mixed in


@pytest.mark.timeout(300)
def test_bad_frames_a_cut_stream_and_no_calibration_are_named_and_the_batch_goes_on(
    runs: list[Path], tmp_path: Path
) -> None:
    corrupt, cut, bare = (tmp_path / n for n in ("corrupt", "cut", "bare"))
    for dst in (corrupt, cut, bare):
        shutil.copytree(runs[0], dst)
    stream = corrupt / "camera" / "stream.mjpeg"
    index = (corrupt / "camera" / "index.csv").read_text().splitlines()
    offset, size = (int(x) for x in index[4].split(",")[2:4])  # frame 3
    data = bytearray(stream.read_bytes())
    data[offset : offset + size] = b"\x00" * size
    stream.write_bytes(bytes(data))
    cut_stream = cut / "camera" / "stream.mjpeg"
    cut_stream.write_bytes(cut_stream.read_bytes()[: cut_stream.stat().st_size * 2 // 3])  # a crash mid-write
    (bare / "camera" / "calib.toml").unlink()
    proc = _run(
        str(corrupt), str(cut), str(bare), str(runs[1]), "--out", str(tmp_path / "out"), "--workers", "0"
    )
    assert proc.returncode == 4, proc.stderr  # finished, but some frames could not be read
    outputs = json.loads(proc.stdout)["outputs"]
    assert outputs["corrupt"]["unreadable"] == 1 and outputs["corrupt"]["reconstructed"] == FRAMES - 1
    rows = (tmp_path / "out" / "corrupt" / "frames.csv").read_text().splitlines()
    assert "corrupt frame" in rows[4]
    assert outputs["cut"]["frames"] < FRAMES and outputs["cut"]["reconstructed"] == outputs["cut"]["frames"]
    assert outputs["bare"]["unreadable"] == FRAMES
    assert "no calibration" in (tmp_path / "out" / "bare" / "frames.csv").read_text()
    assert outputs["run-2"]["reconstructed"] == FRAMES  # the good input alongside is whole


@pytest.mark.timeout(120)
def test_frames_of_another_size_than_the_calibration_are_refused_before_any_work(
    runs: list[Path], tmp_path: Path
) -> None:
    calib = tmp_path / "small.toml"
    text = (runs[0] / "camera" / "calib.toml").read_text()
    calib.write_text(text.replace("width = 1280", "width = 1300"))
    proc = _run(str(runs[0]), "--calib", str(calib), "--out", str(tmp_path / "out"))
    assert proc.returncode == 2
    assert "1280×960" in proc.stderr and "1300×960" in proc.stderr and len(proc.stderr.splitlines()) == 1
    assert not (tmp_path / "out" / "frames.csv").exists()

"""Fuzz every file format a user gives: a mutated file either loads or raises the package's error, one line
naming the file; never another exception (a traceback), never a hang.

Mutations of a valid file: flipped bytes, truncation, deleted and duplicated lines, values replaced by ones
of the wrong type, huge numbers (in CSV cells also integers of 30 and 5000 digits), nan/inf, deep nesting, binary data. The example counts are bounded so the
suite runs in well under a minute (6 formats × ``EXAMPLES`` inputs, ``EXAMPLES // 2`` run folders with
one of their tables or summary.json mutated, and as many stored camera streams with their index or bytes
mutated).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hal
from analysis.config import load_config
from analysis.errors import AnalysisError
from analysis.human import generate_human_grasp, load_human, save_human
from controller import TrialError, load_trial
from hal.errors import RigConfigError
from vision.calib import load_calib
from vision.errors import VisionError

ROOT = Path(__file__).resolve().parents[2]
RIG = hal.load_rig(ROOT / "examples" / "rigs" / "sim.toml")
EXAMPLES = 300

_WRONG = [
    '"x"',
    '""',
    "true",
    "[1, 2]",
    "[]",
    "{ a = 1 }",
    "nan",
    "inf",
    "-inf",
    "1e400",
    "-99999999999999999999999",
    "0",
    "-1",
    "1979-05-27",
    '"' + "a" * 300 + '"',
]


def _deep(n: int) -> bytes:
    return (
        ("x = " + "[" * n + "]" * n + "\n").encode()
        if n % 2
        else ("x = " + "{ a = " * n + "1" + " }" * n + "\n").encode()
    )


@st.composite
def mutated(draw, base: bytes) -> bytes:
    """One mutation (sometimes two) of ``base``."""
    data = base
    for _ in range(draw(st.integers(1, 2))):
        lines = data.split(b"\n")
        kind = draw(st.sampled_from(["flip", "truncate", "delete", "duplicate", "value", "deep", "binary"]))
        if kind == "flip" and data:
            i = draw(st.integers(0, len(data) - 1))
            data = data[:i] + bytes([data[i] ^ draw(st.integers(1, 255))]) + data[i + 1 :]
        elif kind == "truncate":
            data = data[: draw(st.integers(0, len(data)))]
        elif kind in ("delete", "duplicate") and lines:
            i = draw(st.integers(0, len(lines) - 1))
            lines[i : i + 1] = [] if kind == "delete" else [lines[i], lines[i]]
            data = b"\n".join(lines)
        elif kind == "value" and lines:
            i = draw(st.integers(0, len(lines) - 1))
            if b"=" in lines[i]:
                key = lines[i].split(b"=", 1)[0]
                lines[i] = key + b"= " + draw(st.sampled_from(_WRONG)).encode()
            elif b"," in lines[i]:  # a CSV row: one cell replaced
                cells = lines[i].split(b",")
                j = draw(st.integers(0, len(cells) - 1))
                cells[j] = draw(
                    st.sampled_from(
                        [
                            b"nan",
                            b"inf",
                            b"x",
                            b"",
                            b"1e400",
                            b'"',
                            b"a" * 200_000,
                            b"9" * 30,
                            b"-1",
                            b"1" * 5000,
                        ]
                    )
                )
                lines[i] = b",".join(cells)
            data = b"\n".join(lines)
        elif kind == "deep":
            data = data + b"\n" + _deep(draw(st.integers(20, 3000)))
        elif kind == "binary":
            data = draw(st.binary(min_size=1, max_size=64)) + data[draw(st.integers(0, len(data))) :]
    return data


def _check(folder: Path, name: str, data: bytes, load, error: type[Exception]) -> None:
    path = folder / name
    path.write_bytes(data)
    try:
        load(path)
    except error as exc:
        message = str(exc)
        assert str(path) in message, message
        assert "\n" not in message, message
        assert getattr(exc, "exit_code", None) == 2


_SETTINGS = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[
        HealthCheck.function_scoped_fixture,
        HealthCheck.too_slow,
        HealthCheck.data_too_large,
    ],
)


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def _read(*parts: str) -> bytes:
    return (ROOT.joinpath(*parts)).read_bytes()


@_SETTINGS
@given(data=mutated(_read("examples", "trials", "bidirectional_grasp.toml")))
def test_trial_files(folder, data):
    _check(folder, "trial.toml", data, lambda p: load_trial(p, RIG), TrialError)


@_SETTINGS
@given(data=mutated(_read("examples", "rigs", "sim.toml")))
def test_rig_files(folder, data):
    _check(folder, "rig.toml", data, hal.load_rig, RigConfigError)


@_SETTINGS
@given(data=mutated(_read("examples", "calib", "sim.toml")))
def test_calib_files(folder, data):
    _check(folder, "calib.toml", data, load_calib, VisionError)


@_SETTINGS
@given(data=mutated(_read("examples", "analysis", "default.toml")))
def test_analysis_config_files(folder, data):
    _check(folder, "analysis.toml", data, load_config, AnalysisError)


def _human_csv() -> bytes:
    with tempfile.TemporaryDirectory() as d:
        return save_human(generate_human_grasp(fps=5.0, seed=1), Path(d) / "h.csv").read_bytes()


@_SETTINGS
@given(data=mutated(_human_csv()))
def test_human_csv_files(folder, data):
    _check(folder, "human.csv", data, load_human, AnalysisError)


def _actuators_toml() -> bytes:
    from actuation import nominal_laws, write_actuators
    from actuation.file import FitStats

    laws = nominal_laws()
    stats = {c: FitStats(0.3, (-40.0, 80.0), 120, 0.02, 1) for c in laws}
    with tempfile.TemporaryDirectory() as d:
        path = write_actuators(
            Path(d) / "actuators.toml", laws, run="runs/sweep", date="2026-12-18T04:00:00+00:00", fits=stats
        )
        return path.read_bytes()


@_SETTINGS
@given(data=mutated(_actuators_toml()))
def test_actuators_files(folder, data):
    from actuation import ActuationError, load_actuators

    _check(folder, "actuators.toml", data, load_actuators, ActuationError)


@pytest.mark.parametrize(
    ("name", "text", "load", "error", "words"),
    [
        (
            "c.toml",
            "[image]\nwidth = 1280\nheight = 960\n[imagee]\n",
            load_calib,
            VisionError,
            ["imagee", "did you mean image?"],
        ),
        (
            "t.toml",
            '[trial]\nname = "t"\n'
            + "".join("[[steps" + ".steps" * i + ']]\nkind = "repeat"\ncount = 1\n' for i in range(500)),
            lambda p: load_trial(p, RIG),
            TrialError,
            ["nests more than"],
        ),
        ("r.toml", "x = " + "[" * 5000 + "]" * 5000, hal.load_rig, RigConfigError, ["nests more than"]),
        ("a.toml", "[human]\nfps = 1e400\n", load_config, AnalysisError, ["finite number"]),
    ],
    ids=["unknown-table", "repeats-500-deep", "arrays-5000-deep", "inf"],
)
def test_the_worst_inputs_are_named(tmp_path, name, text, load, error, words):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    with pytest.raises(error) as info:
        load(path)
    for w in words:
        assert w in str(info.value), str(info.value)


def test_binary_and_huge_fields(tmp_path):
    for name, load, error in (
        ("b.toml", load_calib, VisionError),
        ("b.csv", load_human, AnalysisError),
        ("r.toml", hal.load_rig, RigConfigError),
    ):
        (tmp_path / name).write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe")
        with pytest.raises(error, match="binary data"):
            load(tmp_path / name)
    (tmp_path / "big.csv").write_text("wrist_x_mm\n" + "1" * 200_000 + "\n", encoding="utf-8")
    with pytest.raises(AnalysisError, match=r"big\.csv line \d+"):
        load_human(tmp_path / "big.csv")


# -- run folders ----------------------------------------------------------------------------------
RUN_TABLES = ("frames.csv", "events.csv", "samples.csv", "summary.json")


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory) -> Path:
    """A small valid run folder (tables and summary; no recording) to mutate one file of at a time."""
    from sim.synthetic_run import write_synthetic_run

    return write_synthetic_run(tmp_path_factory.mktemp("run") / "base", duration_s=2.0, fps=10.0, rrd=False)


@settings(_SETTINGS, max_examples=EXAMPLES // 2)  # four files copied per input: half as many inputs
@given(name=st.sampled_from(RUN_TABLES), data=st.data())
def test_run_folders(run_folder, folder, name, data):
    """A run folder with one file mutated: read_run loads it or raises one line naming that file, and the
    first look at the folder (cut off? files missing?) never fails on it."""
    from analysis.recovery import check_run_folder
    from analysis.runfolder import read_run

    run = folder / "run"
    run.mkdir(exist_ok=True)
    for table in RUN_TABLES:
        (run / table).write_bytes((run_folder / table).read_bytes())
    mutation = data.draw(mutated((run_folder / name).read_bytes()))
    (run / name).write_bytes(mutation)
    check_run_folder(run, repair=False)
    try:
        read_run(run)
    except AnalysisError as exc:
        message = str(exc)
        assert str(run / name) in message, message
        assert "\n" not in message, message
        assert exc.exit_code == 2


# -- a run folder's stored camera stream ------------------------------------------------------------


@pytest.fixture(scope="module")
def stream_folder(tmp_path_factory) -> Path:
    """A stored stream of six small JPEG frames, two of them stamped with an exposure."""
    import cv2
    import numpy as np

    from hal.raw_stream import RawStreamWriter

    base = tmp_path_factory.mktemp("stream")
    writer = RawStreamWriter(base)
    for k in range(6):
        ok, buf = cv2.imencode(".jpg", np.full((16, 24, 3), 40 * k, np.uint8))
        assert ok
        writer.write(k, 0.05 * k, buf.tobytes(), 0.05 * k - 0.01 if k % 3 == 0 else float("nan"))
    writer.close()
    return base


@settings(_SETTINGS, max_examples=EXAMPLES // 2)
@given(which=st.sampled_from(["index.csv", "stream.mjpeg"]), data=st.data())
def test_stored_streams(stream_folder, folder, which, data):
    """A stored stream with its index or its bytes mutated: RawStream reads it or raises one line naming the
    index; every frame it keeps lies whole inside the stream file, and each one the index left out is said."""
    from hal.raw_stream import RawStream, RawStreamError

    run = folder / "stream"
    run.mkdir(exist_ok=True)
    for name in ("index.csv", "stream.mjpeg"):
        (run / name).write_bytes((stream_folder / name).read_bytes())
    (run / which).write_bytes(data.draw(mutated((stream_folder / which).read_bytes())))
    try:
        stream = RawStream(run)
    except RawStreamError as exc:
        message = str(exc)
        assert str(run / "index.csv") in message and "\n" not in message, message
        assert exc.exit_code == 2
        return
    size = (run / "stream.mjpeg").stat().st_size
    assert len(stream.problems) == stream.skipped
    for i in range(len(stream)):
        assert stream.offsets[i] >= 0 and stream.sizes[i] > 0 and stream.offsets[i] + stream.sizes[i] <= size
    kept = [f.jpeg for f in stream.range(0, len(stream))]
    assert [len(b) for b in kept] == stream.sizes.tolist()

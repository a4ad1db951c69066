"""A synthetic run folder in the controller's format, for tests without the rig.

The plant is deliberately simple and known: per channel the pressure follows the setpoint as a first-order
lag; the bending follows a play (backlash) operator of the pressure — the textbook hysteresis, of half-width
``HYSTERESIS_KPA`` — times a gain, through a second short lag; the measured angles carry Gaussian noise; the
fingertips are the kinematic model's (:class:`kinematics.model.HandModel`). Some frames fail (short holes and
one long occlusion) so that gap handling is exercised. The trial is a bidirectional grasp marked ``grasp``,
``hold``, ``bidirectional`` and ``release``. ``summary.json`` carries the plant's parameters as ground truth.
Each frame is a :class:`vision.frame_record.FrameRecord` written by :func:`vision.frame_record.frame_row`,
as the controller writes it.
"""

from __future__ import annotations

import csv
import json
import math
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr

from kinematics.model import HandConfig, HandModel
from kinematics.names import CHANNELS, FINGERS, PALM
from vision.frame_record import FingerResult, FrameRecord, frame_row, frames_table
from vision.rerun_log import open_recording

HYSTERESIS_KPA = 6.0
PRESSURE_TAU_S = 0.25
BEND_TAU_S = 0.10
GAIN_DEG_PER_KPA = {
    "F1": 1.5,
    "F2": 1.5,
    "F3": 1.4,
    "F4": 1.4,
    "F5": 1.3,
    "F6": 1.3,
    "P1": 0.4,
    "P2": 0.3,
    "P3": 0.4,
}
#: Stage marks (name, start s) and, per stage, the setpoint (kPa) each channel ramps to during it.
STAGES: tuple[tuple[str, float], ...] = (
    ("grasp", 1.0),
    ("hold", 4.0),
    ("bidirectional", 5.0),
    ("release", 8.0),
)
_TARGETS = {
    "grasp": {"F1": 60, "F2": 60, "F3": 50, "F4": 45, "F5": 60, "P1": 40, "P2": 30},
    "hold": {},
    "bidirectional": {"F3": -40, "F4": -40, "F6": 60, "P3": 40},
    "release": dict.fromkeys(CHANNELS, 0),
}


def _setpoints(time_s: np.ndarray, duration_s: float) -> dict[str, np.ndarray]:
    """Piecewise-linear setpoints (N,) kPa: within each stage a ramp over its first 60 %."""
    starts = [t for _, t in STAGES] + [duration_s]
    out = {}
    for c in CHANNELS:
        knots_t, knots_v, level = [0.0], [0.0], 0.0
        for k, (name, t0) in enumerate(STAGES):
            target = _TARGETS[name].get(c, level)
            t1 = t0 + 0.6 * (starts[k + 1] - t0)
            knots_t += [t0, t1]
            knots_v += [level, target]
            level = target
        out[c] = np.interp(time_s, knots_t, knots_v)
    return out


def _lag(x: np.ndarray, dt: float, tau: float) -> np.ndarray:
    y = np.empty_like(x)
    a = dt / (tau + dt)
    acc = x[0]
    for i, v in enumerate(x):
        acc += a * (v - acc)
        y[i] = acc
    return y


def _play(p: np.ndarray, r: float) -> np.ndarray:
    y = np.empty_like(p)
    prev = 0.0
    for i, v in enumerate(p):
        prev = max(v - r, min(v + r, prev))
        y[i] = prev
    return y


@dataclass
class _Plant:
    """The plant at the control rate: times ``t`` (N,) s, and per channel setpoint, pressure (kPa) and
    angle (deg) (N,)."""

    dt: float
    t: np.ndarray
    setpoint: dict[str, np.ndarray]
    pressure: dict[str, np.ndarray]
    angle: dict[str, np.ndarray]


def _plant(duration_s: float, dt: float = 0.01) -> _Plant:
    t = np.arange(0.0, duration_s + dt / 2, dt)
    setpoint = _setpoints(t, duration_s)
    pressure = {c: _lag(setpoint[c], dt, PRESSURE_TAU_S) for c in CHANNELS}
    angle = {
        c: _lag(GAIN_DEG_PER_KPA[c] * _play(pressure[c], HYSTERESIS_KPA), dt, BEND_TAU_S) for c in CHANNELS
    }
    return _Plant(dt, t, setpoint, pressure, angle)


def _failures(rng: np.random.Generator, n: int, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Frames that fail (N,) bool: short holes and one long occlusion; fingers that fail (N, 6) bool."""
    failed = np.zeros(n, dtype=bool)
    finger_failed = np.zeros((n, 6), dtype=bool)
    for start in rng.choice(n - 3, size=max(1, n // 40), replace=False):
        failed[start : start + rng.integers(1, 3)] = True
    hole = int(4.1 * fps)
    failed[hole : hole + int(0.6 * fps)] = True  # the object hides the fingertips for a while
    finger_failed[rng.random((n, 6)) < 0.02] = True
    return failed, finger_failed


def _record(
    rng: np.random.Generator,
    model: HandModel,
    plant: _Plant,
    i: int,
    k: int,
    time_s: float,
    failed: bool,
    finger_failed: np.ndarray,
) -> FrameRecord:
    """Frame ``i`` at plant step ``k``: the noisy measurement of the plant, as the reconstruction gives it."""
    theta = np.array([plant.angle[f][k] for f in FINGERS]) + rng.normal(0, 1.0, 6)
    palm = np.array([plant.angle[p][k] for p in PALM]) + rng.normal(0, 0.5, 3)
    phi = rng.normal(0, 0.8, 6)
    tips = model.forward(HandConfig.from_degrees(palm=palm, phi=phi, theta=theta)).tips + rng.normal(
        0, 0.5, (6, 3)
    )
    pressures = np.array([plant.pressure[c][k] + rng.normal(0, 0.3) for c in CHANNELS])
    good = ~finger_failed & (not failed)
    fingers = {}
    for j, f in enumerate(FINGERS):
        if good[j]:
            t, p = math.radians(theta[j]), math.radians(phi[j])
            fingers[f] = FingerResult(f, True, t, p, tips[j], tips[j], None, None, 0.0, 0.0, 1.0, (), "")
        else:
            fingers[f] = FingerResult.missing(f, "no tip")
    bad = [f for j, f in enumerate(FINGERS) if finger_failed[j]]
    failure = "fingertips not found" if failed else "; ".join(f"{f}: no tip" for f in bad)
    palm_ok = np.full(len(PALM), not failed)
    config = HandConfig(
        np.where(palm_ok, np.radians(palm), np.nan),
        np.where(good, np.radians(phi), np.nan),
        np.where(good, np.radians(theta), np.nan),
    )
    record = FrameRecord(i, not (failed or bad), failure, config, fingers, palm_ok, time_s=time_s)
    record.pressures_kpa = pressures
    record.setpoints_kpa = np.array([plant.setpoint[c][k] for c in CHANNELS])
    return record


def write_synthetic_run(
    path: str | Path,
    seed: int = 0,
    duration_s: float = 11.0,
    fps: float = 20.0,
    failures: bool = True,
    rrd: bool = True,
) -> Path:
    """Write a run folder (frames, samples, events, summary and, with ``rrd``, trial.rrd) under ``path``."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    model = HandModel()
    plant = _plant(duration_s)  # the plant runs at the control rate; frames sample it
    frame_t = np.arange(0.0, duration_s, 1.0 / fps)
    idx = np.searchsorted(plant.t, frame_t)
    n = frame_t.size
    failed, finger_failed = (
        _failures(rng, n, fps) if failures else (np.zeros(n, bool), np.zeros((n, 6), bool))
    )
    records = [
        _record(rng, model, plant, i, idx[i], float(frame_t[i]), bool(failed[i]), finger_failed[i])
        for i in range(n)
    ]
    with (path / "frames.csv").open("w", newline="", encoding="utf-8") as fh:
        frames_table(fh).writerows(frame_row(r) for r in records)
    _write_samples(path / "samples.csv", plant)
    _write_events(path / "events.csv", duration_s)
    recording_id = str(uuid.UUID(int=int(rng.integers(0, 2**63))))
    summary = {
        "trial": {"name": "synthetic bidirectional grasp", "file": None},
        "rig": {"name": "synthetic plant (sim.synthetic_run)"},
        "versions": {"softhand": "synthetic", "numpy": np.__version__},
        "counts": {"frames": n, "samples": int(np.ceil(plant.t.size / 5)), "events": 2 + 2 * len(STAGES)},
        "reconstruction_rate": float(np.mean([r.ok for r in records])),
        "faults": [],
        "recording_id": recording_id,
        "application_id": "softhand",
        "ground_truth": {
            "hysteresis_half_width_kpa": HYSTERESIS_KPA,
            "pressure_tau_s": PRESSURE_TAU_S,
            "bend_tau_s": BEND_TAU_S,
            "gain_deg_per_kpa": GAIN_DEG_PER_KPA,
        },
    }
    (path / "summary.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")
    if rrd:
        theta = {f: np.array([plant.angle[f][k] for k in idx]) for f in FINGERS}
        _write_trial_rrd(path / "trial.rrd", recording_id, frame_t, theta)
    return path


def _write_samples(path: Path, plant: _Plant) -> None:
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        header = ["cycle", "time_s", "state"]
        for c in CHANNELS:
            header += [f"{c}_setpoint_kpa", f"{c}_pressure_kpa", f"{c}_output"]
        writer.writerow(header)
        for k in range(0, plant.t.size, 5):
            line: list[object] = [k, f"{plant.t[k]:.4f}", "running"]
            for c in CHANNELS:
                sp, p = plant.setpoint[c][k], plant.pressure[c][k]
                out = float(np.clip((sp - p) / 20.0, -1, 1))
                line += [f"{sp:.2f}", f"{p:.2f}", f"{out:.3f}"]
            writer.writerow(line)


def _write_events(path: Path, duration_s: float) -> None:
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(["time_s", "kind", "name", "detail"])
        writer.writerow(["0.0000", "state", "running", "trial started"])
        for name, t0 in STAGES:
            writer.writerow([f"{t0:.4f}", "mark", name, f"stage {name}"])
            writer.writerow([f"{t0:.4f}", "step", "ramp", json.dumps(_TARGETS[name])])
        writer.writerow([f"{duration_s:.4f}", "state", "done", "trial finished"])


def _write_trial_rrd(path: Path, recording_id: str, time_s: np.ndarray, theta: dict[str, np.ndarray]) -> None:
    """The true bending angles (deg) on the recording's ``frame`` and ``time`` timelines, in its layout."""
    rec = open_recording(path, "softhand", recording_id)
    for f, values in theta.items():
        rec.send_columns(
            f"hand/{f}/theta_deg",
            indexes=[
                rr.TimeColumn("time", duration=time_s),
                rr.TimeColumn("frame", sequence=np.arange(time_s.size)),
            ],
            columns=rr.Scalars.columns(scalars=values),
        )
    rec.flush()
    rec.disconnect()

"""A synthetic run folder in the controller's format, for tests and demos without the rig.

The plant is deliberately simple and known: per channel the pressure follows the setpoint as a first-order
lag; the bending follows a play (backlash) operator of the pressure — the textbook hysteresis, of half-width
``HYSTERESIS_KPA`` — times a gain, through a second short lag; the measured angles carry Gaussian noise; the
fingertips are the kinematic model's (:class:`kinematics.model.HandModel`). Some frames fail (short holes and
one long occlusion) so that gap handling is exercised. The trial is a bidirectional grasp marked ``grasp``,
``hold``, ``bidirectional`` and ``release``. ``summary.json`` carries the plant's parameters as ground truth.
"""

from __future__ import annotations

import csv
import json
import uuid
from pathlib import Path

import numpy as np

from analysis.runfolder import frame_columns
from kinematics.model import HandConfig, HandModel
from kinematics.names import CHANNELS, FINGERS, PALM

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
    # The plant runs at the control rate; frames sample it.
    dt = 0.01
    t = np.arange(0.0, duration_s + dt / 2, dt)
    setpoint = _setpoints(t, duration_s)
    pressure = {c: _lag(setpoint[c], dt, PRESSURE_TAU_S) for c in CHANNELS}
    angle = {
        c: _lag(GAIN_DEG_PER_KPA[c] * _play(pressure[c], HYSTERESIS_KPA), dt, BEND_TAU_S) for c in CHANNELS
    }
    frame_t = np.arange(0.0, duration_s, 1.0 / fps)
    idx = np.searchsorted(t, frame_t)
    n = frame_t.size
    failed = np.zeros(n, dtype=bool)
    finger_failed = np.zeros((n, 6), dtype=bool)
    if failures:
        for start in rng.choice(n - 3, size=max(1, n // 40), replace=False):
            failed[start : start + rng.integers(1, 3)] = True
        hole = int(4.1 * fps)
        failed[hole : hole + int(0.6 * fps)] = True  # the object hides the fingertips for a while
        finger_failed[rng.random((n, 6)) < 0.02] = True
    rows = []
    for i in range(n):
        k = idx[i]
        theta = np.array([angle[f][k] for f in FINGERS]) + rng.normal(0, 1.0, 6)
        palm = np.array([angle[p][k] for p in PALM]) + rng.normal(0, 0.5, 3)
        phi = rng.normal(0, 0.8, 6)
        pose = model.forward(HandConfig.from_degrees(palm=palm, phi=phi, theta=theta))
        tips = pose.tips + rng.normal(0, 0.5, (6, 3))
        row: dict[str, object] = {"frame": i, "time_s": f"{frame_t[i]:.4f}"}
        for c in CHANNELS:
            row[f"{c}_pressure_kpa"] = f"{pressure[c][k] + rng.normal(0, 0.3):.2f}"
            row[f"{c}_setpoint_kpa"] = f"{setpoint[c][k]:.2f}"
        bad = [f for j, f in enumerate(FINGERS) if finger_failed[i, j]]
        row["ok"] = 0 if failed[i] or bad else 1
        row["failure"] = "fingertips not found" if failed[i] else ("; ".join(f"{f}: no tip" for f in bad))
        for j, f in enumerate(FINGERS):
            good = not failed[i] and not finger_failed[i, j]
            values = (theta[j], phi[j], *tips[j])
            keys = ("theta_deg", "phi_deg", "tip_x_mm", "tip_y_mm", "tip_z_mm")
            for key, v in zip(keys, values, strict=True):
                row[f"{f}_{key}"] = f"{v:.3f}" if good else ""
            row[f"{f}_ok"] = 1 if good else 0
        for j, p in enumerate(PALM):
            row[f"{p}_phi_deg"] = "" if failed[i] else f"{palm[j]:.3f}"
        rows.append(row)
    with (path / "frames.csv").open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=frame_columns())
        writer.writeheader()
        writer.writerows(rows)
    with (path / "samples.csv").open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        header = ["cycle", "time_s", "state"]
        for c in CHANNELS:
            header += [f"{c}_setpoint_kpa", f"{c}_pressure_kpa", f"{c}_output"]
        writer.writerow(header)
        for k in range(0, t.size, 5):
            line: list[object] = [k, f"{t[k]:.4f}", "running"]
            for c in CHANNELS:
                out = float(np.clip((setpoint[c][k] - pressure[c][k]) / 20.0, -1, 1))
                line += [f"{setpoint[c][k]:.2f}", f"{pressure[c][k]:.2f}", f"{out:.3f}"]
            writer.writerow(line)
    with (path / "events.csv").open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(["time_s", "kind", "name", "detail"])
        writer.writerow(["0.0000", "state", "running", "trial started"])
        for name, t0 in STAGES:
            writer.writerow([f"{t0:.4f}", "mark", name, f"stage {name}"])
            writer.writerow([f"{t0:.4f}", "step", "ramp", json.dumps(_TARGETS[name])])
        writer.writerow([f"{duration_s:.4f}", "state", "done", "trial finished"])
    recording_id = str(uuid.UUID(int=int(rng.integers(0, 2**63))))
    summary = {
        "trial": {"name": "synthetic bidirectional grasp", "file": None},
        "rig": {"name": "synthetic plant (analysis.synthetic)"},
        "versions": {"softhand": "synthetic", "numpy": np.__version__},
        "counts": {"frames": n, "samples": int(np.ceil(t.size / 5)), "events": 2 + 2 * len(STAGES)},
        "reconstruction_rate": float(np.mean([r["ok"] == 1 for r in rows])),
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
        _write_trial_rrd(
            path / "trial.rrd",
            recording_id,
            frame_t,
            {f: np.array([angle[f][k] for k in idx]) for f in FINGERS},
        )
    return path


def _write_trial_rrd(path: Path, recording_id: str, time_s: np.ndarray, theta: dict[str, np.ndarray]) -> None:
    import rerun as rr

    rec = rr.RecordingStream("softhand", recording_id=recording_id)
    rec.save(path)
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

"""Angle steps end to end: ``softhand run`` in its own process against ``softhand sim`` (with its camera) in
another, the angle controller fed only by the online reconstruction. An angle trial completes; a camera
that stops giving poses holds, then faults and vents; a finger stopped by an object is reported blocked and
kept within its limits (in the same trial as the first); an unreachable angle is refused before anything
moves."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from analysis.runfolder import read_events, read_samples
from tests.system.runhelp import rig_file, softhand, wait_for
from tests.system.simrig import SIM_TOML, SimRig

# closed-loop control on the camera's poses: with the suite beside it the (niced) reconstruction starves to
# 2-3 poses a second and the controller has nothing to act on; make test runs these alone (the refusal of an
# unreachable angle moves nothing and runs beside the rest)

# a shared machine starves the reconstruction for a second at a time; the trials below must not fault for
# that (except the one that is about it), so the hold and the fault come late here
# (and a starved simulator answers late: the link's budget is longer than the example rig's)
LINK = {"timeout_s = 0.05": "timeout_s = 0.25"}
RELAXED = {"control_rate_hz = 100": "control_rate_hz = 100\npose_hold_s = 2.0\npose_fault_s = 8.0", **LINK}

ANGLE_TRIAL = """\
[trial]
name = "angle e2e"
[[steps]]
kind = "angle"
angles_deg = { F2 = 30, F4 = 15 }
ramp_s = 0.5
[[steps]]
kind = "hold"
duration_s = 3.0
[[steps]]
kind = "set"
pressures_kpa = { F2 = 0, F4 = 0 }
ramp_s = 0.3
"""


def frames(run_dir: Path) -> list[dict[str, str]]:
    with open(run_dir / "frames.csv", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def run_trial(sim: SimRig, folder: Path, trial_text: str, sections: dict[str, str]):
    rig = rig_file(sim, folder, **sections)
    trial = folder / "trial.toml"
    trial.write_text(trial_text, encoding="utf-8")
    proc = softhand("run", str(trial), "--rig", str(rig), "--out", str(folder / "runs"), "--json")
    return proc, rig


@pytest.mark.exclusive
@pytest.mark.timeout(120)
def test_an_angle_trial_runs_end_to_end_and_a_finger_stopped_by_an_object_is_reported_blocked(tmp_path):
    # one trial for both (each is a real-time trial through the camera, ~18 s alone): F2 free to reach its
    # target, F4 stopped at 20° by an object in the simulator ([sim.block]) short of its 45°
    rig = tmp_path / "rig.toml"
    text = SIM_TOML.read_text(encoding="utf-8")
    for old, new in RELAXED.items():
        text = text.replace(old, new)
    rig.write_text(text + "\n[sim.block]\nF4 = 20.0\n", encoding="utf-8")
    trial = tmp_path / "trial.toml"
    # a longer hold than the other tests': a starved camera gives the outer loop a pose a second or less,
    # and the blocked check waits for the poses' smoothed θ (a fixed share per pose) to settle: at 5 fps
    # delivered and 14 poses reconstructed the 5 s hold ended before F4 was found blocked (a make test run
    # of stop 20); at 8.8 fps it was found at 4.1 s
    trial_text = ANGLE_TRIAL.replace("duration_s = 3.0", "duration_s = 8.0").replace("F4 = 15", "F4 = 45")
    trial.write_text(trial_text, encoding="utf-8")
    proc = softhand("run", str(trial), "--sim", "--rig", str(rig), "--out", str(tmp_path / "runs"), "--json")
    out, err = proc.communicate(timeout=110)
    assert proc.returncode == 0, err[-3000:]
    summary = json.loads(out)
    run_dir = Path(summary["run_dir"])
    assert summary["final_state"] == "done" and summary["faults"] == []
    events = read_events(run_dir / "events.csv")
    assert any(e.kind == "step" and e.name == "1:angle" for e in events)
    # no actuators.toml beside the rig: the nominal laws, said once
    assert sum("nominal pressure → angle laws" in e.detail for e in events if e.kind == "info") == 1
    rows = [r for r in frames(run_dir) if r["ok"] == "1"]
    assert rows, "no frame was reconstructed"
    samples = read_samples(run_dir / "samples.csv")
    t, f2, f4 = samples["time_s"], samples["F2_setpoint_kpa"], samples["F4_setpoint_kpa"]
    hold = (t > 1.0) & (t < 8.4)
    # the controller commanded F2 (feed-forward plus the outer loop's corrections) within its limits
    assert np.all(f2[hold] > 10.0) and np.all(f2[hold] <= 150.0)
    late = [r for r in rows if 7.0 < float(r["time_s"]) < 8.5 and r["F2_theta_deg"]]
    if late:  # the reconstructed θ of F2 near its target late in the hold (a starved camera may give none)
        assert np.median([float(r["F2_theta_deg"]) for r in late]) == pytest.approx(30.0, abs=3.0)
    # F4, and only F4, reported blocked where the object stopped it, as reconstructed
    blocked = summary["angle_control"]["blocked"]
    assert [b["finger"] for b in blocked] == ["F4"], blocked
    message = blocked[0]["message"]
    assert message.startswith("F4 blocked at ")
    at = float(message.split("blocked at ")[1].split("°")[0])
    assert at == pytest.approx(20.0, abs=3.0)
    assert f4.max() <= 150.0  # never past the rig's limit
    # once blocked it holds the pressure it had: no further rise while the object stops it
    after = t > blocked[0]["time_s"] + 0.05
    held = f4[after & (t < 8.4)]
    assert held.size and held.max() - held.min() < 1.0
    # it ended vented
    assert abs(f2[-1]) < 1e-9 and abs(f4[-1]) < 1e-9


@pytest.mark.exclusive
@pytest.mark.timeout(120)
def test_no_pose_holds_the_pressure_then_faults_and_vents(tmp_path):
    hold_trial = ANGLE_TRIAL.replace("duration_s = 3.0", "duration_s = 30.0")
    sections = {
        "control_rate_hz = 100": "control_rate_hz = 100\npose_hold_s = 0.5\npose_fault_s = 2.0",
        **LINK,
    }
    with SimRig(camera=True, fps=30.0) as sim:
        proc, _ = run_trial(sim, tmp_path, hold_trial, sections)
        runs = tmp_path / "runs"

        def holding() -> bool:
            found = list(runs.glob("*/events.csv"))
            return bool(found) and "2:hold" in found[0].read_text(encoding="utf-8")

        assert wait_for(holding, 60.0), "the trial never reached its hold"
        sim.control.fault("camera_corrupt")  # every frame from now on fails to decode: no pose
        out, err = proc.communicate(timeout=60)
        sim.control.clear()
    assert proc.returncode == 3, err[-3000:]
    summary = json.loads(out)
    run_dir = Path(summary["run_dir"])
    events = read_events(run_dir / "events.csv")
    kinds = [(e.kind, e.name) for e in events]
    hold_at = [i for i, k in enumerate(kinds) if k[0] == "angle" and k[1].endswith(":pose-hold")]
    fault_at = [i for i, k in enumerate(kinds) if k[0] == "fault"]
    assert hold_at and fault_at and hold_at[0] < fault_at[0]
    assert "no pose of F" in summary["fault_reason"] and "pose_fault_s = 2" in summary["fault_reason"]
    assert any(n["kind"] == "pose-hold" for n in summary["angle_control"]["notes"])
    samples = read_samples(run_dir / "samples.csv")
    held = samples["F2_setpoint_kpa"]
    assert abs(held[-1]) < 1e-9  # vented at the fault


@pytest.mark.timeout(60)
def test_an_unreachable_angle_is_refused_with_exit_2_before_anything_moves(tmp_path):
    trial = tmp_path / "trial.toml"
    trial.write_text(ANGLE_TRIAL.replace("F4 = 15", "F4 = 105"), encoding="utf-8")
    with SimRig() as sim:
        rig = rig_file(sim, tmp_path)
        proc = softhand("run", str(trial), "--rig", str(rig), "--out", str(tmp_path / "runs"))
        _, err = proc.communicate(timeout=50)
        truth = sim.control.truth()
    assert proc.returncode == 2, err[-3000:]
    assert f"{trial}:5: step 1 (angle): angles_deg.F4 = 105°" in err
    assert "reachable range" in err
    assert not (tmp_path / "runs").exists()
    assert not any(truth["setpoint_kpa"])  # no setpoint ever reached the simulated valves

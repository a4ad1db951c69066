"""``softhand identify``: the sweep through the simulated rig and its camera, the fit, actuators.toml read
back; limits without room refused with exit 2 before any setpoint reaches the rig."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from actuation import load_actuators, read_actuators
from analysis.runfolder import read_run
from tests.system.runhelp import ROOT, rig_file
from tests.system.simrig import SimRig

pytestmark = pytest.mark.system


def identify(*args: str, timeout: float = 100.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "softhand", "identify", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def tolerant_rig(folder) -> str:
    """The simulated rig's file with the link's timeouts raised: on a loaded test machine the simulator may
    answer late, and this test is about the sweep and the fit (the link's timing is tested elsewhere)."""
    text = (ROOT / "examples" / "rigs" / "sim.toml").read_text(encoding="utf-8")
    text = text.replace("timeout_s = 0.05 ", "timeout_s = 0.25 ").replace(
        "sensor_timeout_s = 0.2 ", "sensor_timeout_s = 0.45 "
    )
    text = text.replace("[rig]\n", "[rig]\nloop_watchdog_s = 0.45\n", 1)
    path = folder / "rig.toml"
    path.write_text(text, encoding="utf-8")
    return str(path)


# the fit needs 30 frames with an angle in each channel's part of the sweep: the simulated camera, its
# reconstruction and the loop share two cores, and the camera delivered 5 fps here alone, fewer on CI (26
# frames in F3's part at the default 100 kPa/s): the sweep at 60 kPa/s gives it 1.7 times as many frames,
# and make test runs it alone
@pytest.mark.exclusive
@pytest.mark.timeout(120)
def test_identify_on_the_simulated_rig_writes_an_actuators_file_that_reads_back(tmp_path) -> None:
    out = tmp_path / "actuators.toml"
    runs = str(tmp_path / "runs")
    rig = tolerant_rig(tmp_path)
    proc = identify(
        "--sim",
        "--rig",
        rig,
        "--channels",
        "F1,F3",
        "--out",
        str(out),
        "--runs",
        runs,
        "--json",
        "--rate-kpa-s",
        "60",
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(proc.stdout)
    laws = load_actuators(out)
    assert sorted(laws) == ["F1", "F3"]
    run_dir = report["run_dir"]
    recs = read_actuators(out)
    for c in ("F1", "F3"):
        m = report["channels"][c]
        assert recs[c].run == run_dir and recs[c].stats.residual_rms_deg == pytest.approx(
            m["residual_rms_deg"]
        )
        assert laws[c].hysteresis_deg == pytest.approx(m["hysteresis_deg"])
        assert laws[c].range_kpa[0] < 0 < laws[c].range_kpa[1]
        assert recs[c].stats.samples >= 30
    # F3's default gain is 0.85 × F1's (the simulator's table): the fit sees the two fingers differ
    assert report["channels"]["F1"]["sensitivity"] > report["channels"]["F3"]["sensitivity"]
    # the angles fitted are the reconstruction's: the run folder's frames.csv, the sweep in its events
    run = read_run(run_dir)
    assert run.summary["final_state"] == "done"
    assert any(e.kind == "mark" and e.name == "identify-F1-F3" for e in run.events)
    # the fit read every frame the camera took: those dropped online reconstructed after the sweep, into a
    # table of their own beside the run's untouched frames.csv
    filled = read_run(run_dir, report["frames_table"])
    dropped = report["frames_dropped_online"]
    online_dropped = sum(f.startswith("dropped") for f in run.failure)
    assert report["frames_table"].endswith("identify/frames.csv")
    assert dropped["dropped"] == online_dropped >= dropped["reconstructed"] >= dropped["with_pose"]
    assert sum(f.startswith("dropped: reconstruction busy") for f in filled.failure) == 0
    assert int(filled.ok.sum()) == int(run.ok.sum()) + dropped["with_pose"]


@pytest.mark.timeout(60)
def test_limits_without_room_are_refused_before_anything_moves(tmp_path) -> None:
    with SimRig(camera=False) as sim:
        rig = rig_file(sim, tmp_path)
        text = rig.read_text(encoding="utf-8")
        rig.write_text(text.replace("[channels.F2]\n", "[channels.F2]\np_max_kpa = 12.0\n"), encoding="utf-8")
        before = sim.control.device()
        proc = identify(
            "--rig",
            str(rig),
            "--channels",
            "F1,F2",
            "--out",
            str(tmp_path / "a.toml"),
            "--runs",
            str(tmp_path / "runs"),
        )
        assert proc.returncode == 2, proc.stderr
        assert "Traceback" not in proc.stderr
        assert "channels.F2: p_max_kpa = 12 leaves no room for an identification sweep" in proc.stderr
        after = sim.control.device()
        assert after["writes"] == before["writes"]
        # a sweep rate that is no rate: refused the same way, before anything connects
        proc = identify("--rig", str(rig), "--rate-kpa-s", "0", "--runs", str(tmp_path / "runs"))
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
        assert "--rate-kpa-s 0: give a rate in (0, 1000] kPa/s" in proc.stderr
        assert sim.control.device()["writes"] == before["writes"]
    assert not (tmp_path / "a.toml").exists() and not (tmp_path / "runs").exists()

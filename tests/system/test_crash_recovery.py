"""A controller killed with SIGKILL in a 100 kPa hold: at most the promised 0.2 s of samples lost, the run
folder said to be cut off and readable, its recording repaired so that ``rerun rrd verify`` passes, and the
hand vented by the device's own watchdog."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import pytest

from analysis.recovery import check_run_folder, rerun_cli
from analysis.runfolder import read_samples
from tests.system.runhelp import rig_file, rrd_contents, softhand, wait_for
from tests.system.simrig import SimRig

#: what docs/run-folder.md promises a crash loses at most, s
PROMISE_S = 0.2

HOLD_100 = """\
[trial]
name = "hold 100 kPa"
[[steps]]
kind = "set"
pressures_kpa = { F1 = 100 }
ramp_s = 0.3
[[steps]]
kind = "hold"
duration_s = 40
"""


def rows(path: Path) -> int:
    try:
        return max(0, len(path.read_text(encoding="utf-8").splitlines()) - 1)
    except FileNotFoundError:
        return 0


def clock(run_dir: Path) -> int | None:
    """summary.json's time zero of the trial on the monotonic clock (ns), once the recorder wrote it."""
    try:
        return json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))["clock"]["time_zero_ns"]
    except (FileNotFoundError, KeyError, ValueError):
        return None


def verify(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([rerun_cli(), "rrd", "verify", str(path)], capture_output=True, text=True)


@pytest.mark.timeout(180)
def test_a_controller_killed_in_a_hold_loses_at_most_the_promise_and_its_folder_is_repaired(tmp_path):
    trial = tmp_path / "trial.toml"
    trial.write_text(HOLD_100, encoding="utf-8")
    with SimRig() as sim:
        # 100 ms a Modbus attempt (sim.toml: 50): this shared machine's stalls of the sim process must not
        # end the trial with a lost link before the kill this test is about
        rig = rig_file(sim, tmp_path, **{"timeout_s = 0.05": "timeout_s = 0.1"})
        out = tmp_path / "runs"
        proc = softhand("run", str(trial), "--rig", str(rig), "--out", str(out), "--no-vision")
        try:
            run_dir = wait_for(lambda: next(out.glob("*"), None), 90)
            assert run_dir is not None, proc.communicate()[1] if proc.poll() is not None else "no run folder"
            samples = run_dir / "samples.csv"
            # the hold at ~100 kPa is being recorded (and the recorder has written the trial's clock)
            holding = wait_for(
                lambda: (
                    proc.poll() is not None
                    or (sim.truth()["pressure_kpa"][0] > 90 and rows(samples) > 100 and clock(run_dir))
                ),
                90,
            )
            assert holding and proc.poll() is None, proc.communicate()[1] if proc.poll() is not None else ""
            # a live folder is told from a crashed one: nothing to say, nothing repaired
            live = check_run_folder(run_dir)
            assert len(live) == 1 and "still being recorded" in live[0], live
            assert not (run_dir / "trial.rrd.partial").exists()
            t_kill_ns = time.monotonic_ns()  # the machine's one clock, as the controller's time_s
            proc.send_signal(signal.SIGKILL)
            proc.wait(10)
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.communicate()
        # the control loop's own process outlives its front: it vents the rig when its pipe ends (the
        # device's watchdog would, were it killed too: tests/system/test_loop_process.py)
        assert wait_for(lambda: sim.truth()["pressure_kpa"][0] < 5, 5)

    # what was lost: from the last sample on disk to the kill, on the same clock. time_zero_ns is an upper
    # bound of the trial's start (late by the microseconds from the first cycle's start to its record), so
    # if anything this reads a hair short of the truth
    table = read_samples(samples)
    n = len(table["cycle"])
    assert list(table["cycle"]) == list(range(n)) and set(table["state"]) == {"running"}
    last_ns = clock(run_dir) + table["time_s"][-1] * 1e9
    lost_s = (t_kill_ns - last_ns) / 1e9
    assert 0.0 <= lost_s <= PROMISE_S, f"{lost_s * 1e3:.0f} ms of samples lost before the kill"
    print(f"samples lost before the SIGKILL: {lost_s * 1e3:.1f} ms (promise {PROMISE_S * 1e3:.0f} ms)")

    # the cut recording: rerun refuses it as it stands
    rrd = run_dir / "trial.rrd"
    before = verify(rrd)
    assert before.returncode != 0 and "footer" in before.stderr + before.stdout
    # the next open says the folder was cut off, repairs the recording and says so, then a clear message
    proc = softhand("analyze", str(run_dir), "--no-rerun")
    stdout, stderr = proc.communicate(timeout=120)
    notes = [line for line in stdout.splitlines() if line.startswith("note: ")]
    assert any("cut off: summary.json still says complete: false" in line for line in notes), stdout
    repaired = [line for line in notes if "trial.rrd: no footer" in line]
    assert len(repaired) == 1 and "trial.rrd.partial" in repaired[0], stdout
    # no camera in this run: nothing to analyse, said in one line
    assert proc.returncode == 2 and stderr.count("\n") == 1 and "has no frames" in stderr, stderr
    after = verify(rrd)
    assert after.returncode == 0, after.stderr
    assert (run_dir / "trial.rrd.partial").exists()
    counts, timelines, _ = rrd_contents(rrd)  # no footer warning now (warnings are errors here)
    assert {"time", "cycle"} <= timelines
    assert 0.5 * n <= counts["/rig/pressure_kpa/F1"] <= n
    # once repaired, the next open leaves the recording alone
    again = softhand("replay", str(run_dir), "--print")
    stdout, _ = again.communicate(timeout=60)
    assert again.returncode == 0 and "no footer" not in stdout and "cut off" in stdout, stdout


def test_a_recording_cut_in_the_middle_of_a_message_is_repaired_once(tmp_path):
    import rerun as rr
    from rerun.chunk import RrdReader

    from analysis.recovery import repair_recording

    rec = rr.RecordingStream("softhand", recording_id="cut")
    rec.save(str(tmp_path / "live.rrd"))
    for k in range(200):
        rec.set_time("time", duration=k * 0.01)
        rec.log("rig/pressure_kpa/F1", rr.Scalars(float(k)))
        if k % 20 == 19:
            rec.flush(timeout_sec=10.0)  # a batch as the recorder hands them over
    data = (tmp_path / "live.rrd").read_bytes()  # still open: no footer, as after a SIGKILL
    rec.disconnect()
    cut = data[: len(data) - 50]  # and the last message only partly on disk
    rrd = tmp_path / "trial.rrd"
    rrd.write_bytes(cut)
    line = repair_recording(rrd)
    assert line.startswith(f"{rrd}: no footer and its last message cut short (cut off by a crash): "), line
    assert verify(rrd).returncode == 0
    assert (tmp_path / "trial.rrd.partial").read_bytes() == cut  # the cut file kept as it was
    kept = sum(c.num_rows for c in RrdReader(rrd).stream() if c.entity_path == "/rig/pressure_kpa/F1")
    assert 0 < kept < 200
    assert repair_recording(rrd) == ""  # repaired once: the next open leaves it alone
    # a repair stopped between its two renames (trial.rrd moved aside, the copy not in place yet) is redone
    rrd.unlink()
    assert "rewritten" in repair_recording(rrd) and verify(rrd).returncode == 0

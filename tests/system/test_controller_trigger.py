"""The camera trigger output is pulsed once per frame period while a trial runs (Modbus coil on the sim)."""

from __future__ import annotations

import pytest

import hal
from controller import RunnerState, TrialRunner, parse_trial
from tests.system.simrig import SimRig


@pytest.mark.timeout(60)
def test_trigger_pulses_at_the_frame_rate(tmp_path):
    trial = parse_trial('[trial]\nname = "trigger"\n[[steps]]\nkind = "hold"\nduration_s = 1.0\n', "t.toml")
    with SimRig() as sim:
        config = sim.rig_config()
        rig = hal.open_rig(config)
        runner = TrialRunner(rig, config, trial, trigger_fps=20.0, out_dir=None)
        try:
            before = sim.control.device()["trigger_pulses"]
            runner.start()
            assert runner.wait(10) and runner.state is RunnerState.DONE
            pulses = sim.control.device()["trigger_pulses"] - before
        finally:
            runner.close()
            rig.close()
    # one pulse every 5th cycle at 100 Hz; skipped cycles on a loaded machine may lose a few
    assert 14 <= pulses <= 21, pulses

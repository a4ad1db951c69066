"""Real-time scheduling in real processes: the control loop's process (controller.ProcessRunner) and
``softhand sim``'s device thread ask for SCHED_FIFO, as rig.toml and --realtime-priority say; the run's
stats say what the loop ran under."""

from __future__ import annotations

import dataclasses
import os
import resource

import pytest

from controller import ProcessRunner
from tests.system.simrig import SimRig

PERMITTED = os.geteuid() == 0 or resource.getrlimit(resource.RLIMIT_RTPRIO)[0] in (resource.RLIM_INFINITY, 99)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("priority", [40, 0])
def test_the_loop_process_runs_under_the_policy_rig_toml_asks_for(priority):
    with SimRig() as sim:
        config = dataclasses.replace(sim.rig_config(), loop_realtime_priority=priority)
        runner = ProcessRunner(config, out_dir=None)
        try:
            runner.start_loop()
            policy = os.sched_getscheduler(runner.loop_pid)
            note = runner.stats()["scheduling"]
            if priority and PERMITTED:
                assert policy == os.SCHED_FIFO and os.sched_getparam(runner.loop_pid).sched_priority == 40
                assert note == "SCHED_FIFO priority 40"
            else:
                assert policy == os.SCHED_OTHER
                assert note.startswith("normal scheduling")
        finally:
            runner.close()


@pytest.mark.timeout(60)
def test_the_simulators_device_thread_is_real_time_and_its_camera_is_not():
    with SimRig(camera=True, camera_port=0) as sim:
        pid = sim.proc.pid
        line = next(x for x in sim.lines if x.startswith("scheduling: "))
        # thread ids -> policy; the main thread (tid == pid) runs the asyncio loop that serves the device
        policies = {int(t): os.sched_getscheduler(int(t)) for t in os.listdir(f"/proc/{pid}/task")}
        if PERMITTED:
            assert line == "scheduling: SCHED_FIFO priority 30 (device threads)"
            assert policies.pop(pid) == os.SCHED_FIFO
            # the camera's threads (its render loop and its HTTP server) started before: normal
            assert sum(p == os.SCHED_OTHER for p in policies.values()) >= 2, policies
        else:
            assert "not permitted" in line

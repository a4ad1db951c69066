"""The TUI's redraw rate while a 100 Hz trial with 30 fps online reconstruction runs.

The app runs headless (Textual's pilot) on the real runner, connected over Modbus TCP to ``softhand sim``
in another process, with the simulated camera at 30 fps and the reconstruction in its child process, as
``softhand tui --sim`` runs them. The trial is picked and started with keys. Measured while it runs:

- redraws of the channel table per second (each is a full repaint of the live figures) and the timer
  ticks that drain the runner's events (target: at least 10 redraws a second, issue 7);
- the longest gap between two redraws;
- the UI's own CPU with the rig idle, in the picker and in the live view, before the trial (share of a core);
- the round trip of a call handed to the UI thread from another thread (``call_from_thread``), five times
  a second: how long the runner's side waits for the UI (a pilot key press is no measure: the pilot waits
  for the whole process to go idle);
- the control loop and the camera meanwhile (cycle rate, late cycles, fps, reconstructed, dropped);
- issue 14's figures from the trial's summary.json, each as a ratio to its target: cycles within 1 ms
  (>= 99.5 %), skipped cycles (0), frames dropped (<= 1 %), frame-to-pose latency median (<= 25 ms).
  The control loop runs in its own process (controller.ProcessRunner), as ``softhand tui`` runs it.

The machine is shared: the figures are what this run saw, printed with the load average.
"""

from __future__ import annotations

import asyncio
import os
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from benchmarks.bench_controller import target_lines
from controller.reconstruct_proc import ProcessReconstructor
from sim.process import ROOT, SimProcess
from softhand.commands.tui import make_factory
from tui.app import SoftHandApp
from tui.screens.picker import PickerScreen
from tui.widgets.channels import ChannelTable

TRIAL = """\
[trial]
name = "bench grasp"
[[steps]]
kind = "repeat"
count = {count}
  [[steps.steps]]
  kind = "ramp"
  pressures_kpa = {{ F1 = 80, F2 = 80, F3 = -30, F4 = -30, F5 = 60, F6 = 60, P1 = 20, P2 = 20, P3 = 20 }}
  duration_s = 0.5
  [[steps.steps]]
  kind = "ramp"
  pressures_kpa = {{ F1 = 0, F2 = 0, F3 = 0, F4 = 0, F5 = 0, F6 = 0, P1 = 0, P2 = 0, P3 = 0 }}
  duration_s = 0.5
"""
SECONDS = 10
IDLE_SECONDS = 4.0


async def _wait_ready(app, pilot, deadline: float) -> None:
    """Until the picker shows and the rig is idle (a fault at start-up cleared)."""
    while not (isinstance(app.screen, PickerScreen) and app.model.state == "IDLE"):
        assert time.monotonic() < deadline, f"not ready: {app.connect_error or app.model.fault_reason}"
        if app.model.state == "FAULT":  # a busy machine can stall the loop at start-up: clear and go on
            await pilot.press("c")
        await pilot.pause(0.1)


async def _until(app, pilot, states: tuple[str, ...], deadline: float, what: str) -> None:
    """Until the rig is in one of ``states``, checked every 50 ms."""
    while app.model.state not in states:
        assert time.monotonic() < deadline, f"{what}: {app.model.state}"
        await pilot.pause(0.05)


async def _try_start(app, pilot, deadline: float) -> None:
    """One attempt to run the trial: clear a fault, load the trial from the picker, arm it and start it."""
    if app.model.state == "FAULT":
        await pilot.press("c")
        while app.model.state != "IDLE":
            assert time.monotonic() < deadline, f"cannot clear: {app.model.fault_reason}"
            await pilot.pause(0.05)
    if app.model.state != "ARMED":
        if not isinstance(app.screen, PickerScreen):
            await pilot.press("t")
            while not isinstance(app.screen, PickerScreen):
                await pilot.pause(0.05)
        await pilot.press("enter")
    await _until(app, pilot, ("ARMED", "FAULT"), deadline, "not armed")
    if app.model.state == "ARMED":
        await pilot.press("s")
    await _until(app, pilot, ("RUNNING", "FAULT"), deadline, "not started")


async def _watch(app, pilot, seconds: float) -> dict:
    """Watch the running trial for ``seconds``: the redraws (monotonic s), drain ticks and the UI thread's
    round trips (s) in that window, the runner's stats and the state at its end."""
    renders_before, ticks_before, t0 = len(RENDERS), app.ticks, time.monotonic()
    trips: list[float] = []
    stop = threading.Event()

    def probe() -> None:
        # what the runner's side sees: a call handed to the UI thread, until it has run there
        while not stop.wait(0.2):
            k0 = time.monotonic()
            app.call_from_thread(lambda: None)
            trips.append(time.monotonic() - k0)

    prober = threading.Thread(target=probe, daemon=True)
    prober.start()
    while time.monotonic() - t0 < seconds and app.model.state == "RUNNING":
        await pilot.pause(0.1)
    stop.set()
    elapsed = time.monotonic() - t0
    state = app.model.state
    if state == "FAULT":
        state += f": {app.model.fault_reason}"
    return {
        "elapsed": elapsed,
        "window": [t for t in RENDERS[renders_before:] if t <= t0 + elapsed],
        "ticks": app.ticks - ticks_before,
        "trips": trips,
        "prober": prober,
        "stats": app.connection.runner.stats(),
        "state": state,
    }


async def _idle_cpu(pilot, seconds: float) -> float:
    """This process's CPU (the UI, its event drain and the runner's link to the loop's process) over
    ``seconds`` of an idle rig, as a share of one core."""
    c0, t0 = time.process_time(), time.monotonic()
    while time.monotonic() - t0 < seconds:
        await pilot.pause(0.1)
    return (time.process_time() - c0) / (time.monotonic() - t0)


async def _drive(app, seconds: float) -> dict:
    """Measure the idle UI (in the picker, then in the live view), pick and start the trial with keys,
    then watch for ``seconds``; returns the figures."""
    async with app.run_test(size=(150, 48)) as pilot:
        deadline = time.monotonic() + 120
        await _wait_ready(app, pilot, deadline)
        idle = {"picker": await _idle_cpu(pilot, IDLE_SECONDS)}
        await pilot.press("escape")  # back to the live view, the rig idle
        idle["live view"] = await _idle_cpu(pilot, IDLE_SECONDS)
        for _attempt in range(3):  # a stall on a busy machine faults the loop: clear, load again, start
            await _try_start(app, pilot, deadline)
            if app.model.state == "RUNNING":
                break
        assert app.model.state == "RUNNING", f"the trial did not start: {app.model.fault_reason}"
        await pilot.pause(1.0)  # past the start-up of the camera pipeline
        seen = await _watch(app, pilot, seconds)
        await pilot.press("a")
        runner = app.connection.runner
        while runner.summary is None and time.monotonic() < deadline + 60:  # the run folder closing
            await pilot.pause(0.1)
        seen["summary"] = runner.summary
    seen["prober"].join(5)
    window, elapsed = seen["window"], seen["elapsed"]
    gaps = np.diff(window) if len(window) > 1 else np.array([elapsed])
    return {
        "elapsed": elapsed,
        "renders": len(window),
        "ticks": seen["ticks"],
        "max_gap": float(gaps.max()),
        "trips": np.array(seen["trips"]),
        "stats": seen["stats"],
        "state": seen["state"],
        "summary": seen["summary"],
        "idle": idle,
    }


RENDERS: list[float] = []


def run() -> list[str]:
    lines = [f"load average at start: {os.getloadavg()[0]:.2f} (2 cores shared)"]
    original = ChannelTable._build_strips

    def counted(self, width):
        RENDERS.append(time.monotonic())
        return original(self, width)

    ChannelTable._build_strips = counted
    try:
        with (
            tempfile.TemporaryDirectory() as tmp,
            SimProcess(camera=True, fps=30.0, startup_timeout_s=60) as sim,
        ):
            trials = Path(tmp) / "trials"
            trials.mkdir()
            (trials / "bench.toml").write_text(TRIAL.format(count=SECONDS + 4))
            config = sim.rig_config()
            # made before the app runs, as softhand tui does (multiprocessing cannot start under Textual)
            recon = ProcessReconstructor(ROOT / "examples" / "calib" / "sim.toml")
            try:
                factory = make_factory(
                    config,
                    camera_source=sim.endpoints["camera"],
                    reconstructor=recon,
                    out_dir=Path(tmp) / "runs",
                    rate_hz=100.0,
                )
                app = SoftHandApp(config, factory, trials)
                r = asyncio.run(_drive(app, SECONDS))
                app.close_rig()
            finally:
                recon.close()
    finally:
        ChannelTable._build_strips = original
    s, trips = r["stats"], r["trips"]
    lines.append(
        f"redraws of the live view: {r['renders'] / r['elapsed']:.1f} /s over {r['elapsed']:.1f} s "
        f"(target >= 10 /s), event-drain ticks {r['ticks'] / r['elapsed']:.1f} /s (timer {SoftHandApp.DRAIN_HZ:g} Hz)"
    )
    lines.append(f"longest gap between redraws: {r['max_gap'] * 1e3:.0f} ms")
    lines.append(
        "the UI's process, rig idle: "
        + ", ".join(f"{share * 100:.0f} % of a core in the {where}" for where, share in r["idle"].items())
    )
    if trips.size:
        lines.append(
            f"UI thread round trip from another thread (call_from_thread): median {np.median(trips) * 1e3:.1f} ms, "
            f"p95 {np.percentile(trips, 95) * 1e3:.1f} ms, max {trips.max() * 1e3:.0f} ms ({trips.size} calls)"
        )
    lines.append(
        f"meanwhile the runner ({r['state']}): {s['cycle_rate_hz']:.1f} Hz of {s['rate_hz']:g}, "
        f"{s['late_cycles']} late and {s['overruns']} skipped cycles of {s['cycles']}; camera {s['fps']:.1f} fps, "
        f"{s['frames']} frames, {s['reconstructed']} reconstructed, {s['dropped_frames']} dropped"
    )
    summary = r["summary"]
    if summary is not None:
        lines += target_lines(
            "issue 14 targets, TUI + camera + reconstruction", summary["loop"], summary["camera"]
        )
    lines.append(f"load average at end: {os.getloadavg()[0]:.2f}")
    return lines

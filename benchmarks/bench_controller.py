"""Control-loop timing over Modbus TCP to ``softhand sim`` in another process, and online reconstruction.

The control loop runs in its own process (controller.ProcessRunner, as softhand run and softhand tui
run it); the camera, the recording and the reconstruction's front in this one.

1. At 100 Hz and 200 Hz (no camera): the share of control cycles that start within 1 ms of their
   schedule, the p99 lateness, the achieved cycle rate and the skipped (overrun) cycles, over a 5 s trial.
2. At 100 Hz with the simulated camera at 30 fps and reconstruction on (in its child process): frame-to-pose
   latency (frame arrival → reconstruction done), dropped frames, reconstructed share, and the loop's timing
   while all that runs. The Modbus transaction latency is printed beside the loop figures: the simulated
   camera renders inside the sim's process, so with the camera on the sim answers more slowly, and that,
   not the controller, sets most of the lateness. The machine is shared: figures are what this run saw,
   printed with the load average.
3. Each figure of issue 14 as a ratio to its target (:func:`target_lines`): cycles within 1 ms (>= 99.5 %),
   skipped cycles (0), frames dropped (<= 1 %), frame-to-pose latency median (<= 25 ms).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from controller import ControllerError, ProcessRunner, RunnerState, parse_trial
from sim.process import ROOT, SimProcess

TRIAL = """\
[trial]
name = "bench"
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


def _loop_line(label: str, s: dict) -> str:
    lat = s["link"].get("latency_ms", {})
    return (
        f"{label}: {s['within_1ms']:.1%} of cycles within 1 ms of schedule, p99 lateness "
        f"{s['lateness_p99_ms']:.2f} ms, {s['cycle_rate_hz']:.1f} Hz achieved, {s['overruns']} skipped cycles "
        f"of {s['cycles'] + s['overruns']}; Modbus transaction p50 {lat.get('p50', float('nan')):.2f} ms, "
        f"p99 {lat.get('p99', float('nan')):.2f} ms"
    )


def _run(rate: float, seconds: int, camera: bool, out: Path) -> tuple[dict, dict | None]:
    trial = parse_trial(TRIAL.format(count=max(1, seconds)), "bench.toml")
    with SimProcess(camera=camera, fps=30.0, startup_timeout_s=60.0) as sim:
        config = sim.rig_config()
        cam = recon = None
        try:
            if camera:
                # lazy: only the runs with the camera load OpenCV and the reconstruction
                from controller.reconstruct_proc import ProcessReconstructor
                from hal.camera import open_source

                recon = ProcessReconstructor(ROOT / "examples" / "calib" / "sim.toml")
                cam = open_source(sim.endpoints["camera"])
            runner = ProcessRunner(
                config,
                trial,
                rate_hz=rate,
                camera=cam,
                reconstructor=recon,
                out_dir=out if camera else None,
            )
            try:
                _start(runner, trial)
                runner.wait(seconds + 60)
                stats = runner.stats()
            finally:
                runner.close()
            return stats, runner.summary
        finally:
            if cam is not None:
                cam.close()
            if recon is not None:
                recon.close()


def _start(runner: ProcessRunner, trial, attempts: int = 3) -> None:
    """Start the trial; a link fault before it started (a shared machine's stall of the simulator, not
    the loop's figure measured here) is cleared and the trial loaded again, up to ``attempts`` times."""
    for attempt in range(attempts):
        try:
            if runner.state is RunnerState.FAULT:
                runner.clear_fault()
                runner.load(trial)  # refused while the fault is still there
            runner.start()
            return
        except ControllerError:
            if attempt == attempts - 1:
                raise
            runner.wait(1.0, states=(RunnerState.IDLE,))  # give the link a moment to reconnect


def target_lines(label: str, loop: dict, camera: dict | None) -> list[str]:
    """Issue 14's figures, each with its target and its ratio to it (a ratio of 1 or more meets a lower
    bound; 1 or less meets an upper one). ``loop``: summary.json's ``loop``; ``camera``: its ``camera``."""
    within = loop.get("within_1ms") or 0.0
    skipped = int(loop.get("overruns") or 0)
    out = [
        f"{label}: cycles within 1 ms {within:.2%} (target >= 99.5 %, ratio {within / 0.995:.3f}, "
        f"{'met' if within >= 0.995 else 'NOT met'}); skipped cycles {skipped} (target 0, "
        f"{'met' if skipped == 0 else 'NOT met'}); worst gap {loop.get('worst_gap_ms') or float('nan'):.1f} ms"
    ]
    if camera:
        frames = max(int(camera["frames"]), 1)
        dropped = camera["dropped_frames"] / frames * 100
        median = camera["latency_ms"]["median"]
        median = float("nan") if median is None else median
        out.append(
            f"{label}: frames dropped {dropped:.1f} % (target <= 1 %, ratio {dropped / 1.0:.2f}, "
            f"{'met' if dropped <= 1.0 else 'NOT met'}); frame-to-pose latency median {median:.1f} ms "
            f"(target <= 25 ms, ratio {median / 25.0:.2f}, {'met' if median <= 25.0 else 'NOT met'})"
        )
    return out


def run() -> list[str]:
    lines = [f"load average at start: {os.getloadavg()[0]:.2f} (2 cores shared)"]
    for rate in (100.0, 200.0):
        stats, _ = _run(rate, 5, camera=False, out=Path("."))
        lines.append(_loop_line(f"{rate:.0f} Hz, Modbus TCP, no camera", stats))
    with tempfile.TemporaryDirectory() as tmp:
        stats, summary = _run(100.0, 8, camera=True, out=Path(tmp))
    cam = summary["camera"]
    lat = cam["latency_ms"]
    lines.append(_loop_line("100 Hz with camera 30 fps + online reconstruction", stats))
    lines.append(
        f"camera: {cam['frames']} frames in {summary['duration_s']:.1f} s ({cam['fps']:.1f} fps received), "
        f"{cam['reconstructed']} reconstructed, {cam['dropped_frames']} dropped "
        f"({cam['dropped_frames'] / max(cam['frames'], 1):.1%})"
    )
    lines.append(f"frame-to-pose latency: median {lat['median']:.0f} ms, p95 {lat['p95']:.0f} ms")
    lines += target_lines("issue 14 targets, camera + reconstruction", summary["loop"], cam)
    gt = (summary.get("ground_truth") or {}).get("bending_error_deg") or {}
    if gt.get("median") is not None:
        lines.append(f"online bending error vs truth: median {gt['median']:.2f} deg, p95 {gt['p95']:.2f} deg")
    lines.append(f"load average at end: {os.getloadavg()[0]:.2f}")
    return lines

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
   printed with the load average. Then where a reconstructed frame's time goes, stage by stage
   (:mod:`benchmarks.camera_stages`: the simulator's render and transport from its own stamps, then
   ``summary.json`` ``camera.stages_ms``), the frames the simulated camera drew against those that
   arrived, and each process's CPU time (front, sim, reconstruction, loop) over the trial: the figures
   that a loaded machine inflates least.
   The same run again with a camera that costs this host nothing per frame
   (:mod:`benchmarks.prerendered_camera`: the simulated camera's frames of a moving hand drawn before the
   trial and served from a process of their own at 30 fps, as a real camera encodes in its own hardware):
   softhand's own camera path, without the simulator's renderer taking the reconstruction's core.
3. Each figure of issue 14 as a ratio to its target (:func:`target_lines`): cycles within 1 ms (>= 99.5 %),
   skipped cycles (0), frames dropped (<= 1 %), frame-to-pose latency median (<= 25 ms).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from benchmarks.camera_stages import cpu_s, sim_frames_line, sim_stages, stage_table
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


def _run(
    rate: float, seconds: int, camera: bool, out: Path, camera_url: str | None = None
) -> tuple[dict, dict | None]:
    """One trial; with ``camera_url`` the frames come from that camera (the sim's own camera off)."""
    trial = parse_trial(TRIAL.format(count=max(1, seconds)), "bench.toml")
    with SimProcess(camera=camera and camera_url is None, fps=30.0, startup_timeout_s=60.0) as sim:
        config = sim.rig_config()
        cam = recon = None
        try:
            if camera:
                # lazy: only the runs with the camera load OpenCV and the reconstruction
                from controller.reconstruct_proc import ProcessReconstructor, reconstruction_nice
                from hal.camera import open_source

                recon = ProcessReconstructor(
                    ROOT / "examples" / "calib" / "sim.toml",
                    nice=reconstruction_nice(config.loop_realtime_priority),
                )
                url = camera_url or sim.endpoints["camera"]
                cam = open_source(url, decode=False)  # decoded in the child, as softhand run
            runner = ProcessRunner(
                config,
                trial,
                rate_hz=rate,
                camera=cam,
                reconstructor=recon,
                out_dir=out if camera else None,
            )
            pids = {"front": os.getpid(), "sim": sim.proc.pid, "reconstruction": getattr(recon, "pid", None)}
            try:
                _start(runner, trial)
                pids["loop"] = runner.loop_pid
                cpu0 = {k: cpu_s(p) for k, p in pids.items()}
                runner.wait(seconds + 60)
                cpu = {k: cpu_s(p) - cpu0[k] for k, p in pids.items()}
                stats = runner.stats()
            finally:
                runner.close()
            summary = runner.summary
            if camera and summary is not None:
                online = runner._online  # the front's own record of the frames it reconstructed
                clock = (summary.get("clock") or {}).get("time_zero_ns")
                base = url.removesuffix("/stream.mjpg")
                outcomes = list(online.outcomes) if online else []
                summary["_bench"] = {
                    "sim_stages": sim_stages(base, outcomes, clock),
                    "sim_frames": sim_frames_line(outcomes),
                    "cpu_s": cpu,
                }
            return stats, summary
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
    lines += camera_lines()
    lines += camera_lines(prerendered=True)
    lines.append(f"load average at end: {os.getloadavg()[0]:.2f}")
    return lines


def camera_lines(seconds: int = 8, prerendered: bool = False) -> list[str]:
    """The run with the camera and the online reconstruction (part 2 and its targets). ``prerendered``:
    the frames come from :class:`benchmarks.prerendered_camera.PrerenderedCameraProcess` (drawn before
    the trial, so the host spends nothing on making them, as with a real camera) instead of the sim's."""
    lines = []
    label = "camera prerendered" if prerendered else "the simulated camera"
    with tempfile.TemporaryDirectory() as tmp:
        if prerendered:
            from benchmarks.prerendered_camera import PrerenderedCameraProcess

            with PrerenderedCameraProcess(30 * (seconds + 6)) as url:
                stats, summary = _run(100.0, seconds, camera=True, out=Path(tmp), camera_url=url)
        else:
            stats, summary = _run(100.0, seconds, camera=True, out=Path(tmp))
    cam = summary["camera"]
    lat = cam["latency_ms"]
    lines.append(_loop_line(f"100 Hz with {label} at 30 fps + online reconstruction", stats))
    if summary.get("final_state") != "done":
        lines.append(f"the trial ended {summary.get('final_state')}: {summary.get('fault_reason')}")
    lines.append(
        f"camera: {cam['frames']} frames in {summary['duration_s']:.1f} s ({cam['fps']:.1f} fps received), "
        f"{cam['reconstructed']} reconstructed, {cam['dropped_frames']} dropped "
        f"({cam['dropped_frames'] / max(cam['frames'], 1):.1%})"
    )
    lines.append(f"frame-to-pose latency: median {lat['median']:.0f} ms, p95 {lat['p95']:.0f} ms")
    bench = summary.get("_bench", {})
    if bench.get("sim_frames"):
        lines.append(bench["sim_frames"])
    lines.append("where a reconstructed frame's time goes (ms; sim_* from the simulator's stamps):")
    lines += stage_table(bench.get("sim_stages", {}), cam.get("stages_ms") or {})
    frames, seconds = max(cam["frames"], 1), max(summary["duration_s"], 1e-9)
    lines.append(
        "CPU of each process over the trial, % of a core (ms per arrived frame): "
        + ", ".join(
            f"{k} {v / seconds:.0%} ({v * 1e3 / frames:.1f})" for k, v in bench.get("cpu_s", {}).items()
        )
    )
    lines += target_lines(f"issue 14 targets, {label} + reconstruction", summary["loop"], cam)
    gt = (summary.get("ground_truth") or {}).get("bending_error_deg") or {}
    if gt.get("median") is not None:
        lines.append(f"online bending error vs truth: median {gt['median']:.2f} deg, p95 {gt['p95']:.2f} deg")
    return lines

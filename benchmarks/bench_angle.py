"""Closed-loop angle control on the simulated rig, through the camera (issue 17).

Every run is a whole trial: ``softhand sim`` with its camera in another process, the control loop in its
own (controller.ProcessRunner), the camera read over HTTP and reconstructed online; the controller sees
the pose only through the reconstruction. The error is measured against the simulator's ground truth of
each frame (``/truth/<frame>``, matched by the frame code, at the plant's time of that frame), never used
for control.

The simulated fingers differ from the nominal pressure → angle law as cast ones do (each its own
pressure sensitivity, ±20 %: sim.plant.DEFAULT_GAIN). ``softhand identify --sim`` measures them first
(actuators.toml); the controller runs on those laws.

1. Angle steps of 10°, 30° and 60° on all six fingers at once (0 → 10, 10 → 40, then from a vented hand
   0 → 60), each held ``HOLD_S``: steady-state |θ − target| median and p95 over the hold's last
   ``STEADY_S`` (targets ≤ 1.0° / ≤ 2.0°), settling time to within 2° (30° step: ≤ 1.0 s), overshoot
   (≤ 3°). The same with the feed-forward alone (the outer loop off) and with the pressures of the nominal
   law commanded as pressure steps; the closed loop's steady-state median beside theirs (≥ 3× smaller).
2. A 0.2 Hz sinusoid of ±20° about 30° on all fingers: RMS tracking error (≤ 2°).
3. Wear 0.2 after identification: the same steps on a hand worn by 20 % ([sim] wear = 0.2) with the laws
   identified on the new hand: the closed loop's steady-state median (≤ 1.0°) beside the feed-forward
   alone's (the open loop).

0. First, the controller alone on the simulator's plant (sim.plant.Plant stepped in this process at 100 Hz)
   with a modelled camera (30 fps, 50 ms latency, 0.3° noise on the true θ), no rendering or
   reconstruction: the same figures in every run whatever the machine's load, beside the ones through the
   camera. The laws are the nominal ones (the plant's fingers differ from them by ±20 %, and by 0.2 more
   when worn); the "feed-forward" rows are the nominal law alone.
0b. Then the same steps with the poses of the simulated camera off the clock (:class:`_CameraLoop`: the
   plant's pose rendered, JPEG-coded and reconstructed in this process, 50 ms late) on laws identified
   through that camera off the clock (:mod:`benchmarks.identify_offline`): the reconstruction's and the
   identification's share of the figures, whatever the load (some 2–3 minutes of CPU).

The machine is shared: the load average is printed; a starved reconstruction (latency, dropped frames)
makes every figure worse, and the camera's figures are printed beside them.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from actuation import Branch, nominal_laws
from controller import ProcessRunner, parse_trial
from controller.angle import AngleSettings
from kinematics.names import FINGERS
from sim.process import SIM_TOML, SimProcess

HOLD_S = 2.0
STEADY_S = 0.8
WEAR = 0.2
STEPS = ((10.0, 0.0), (30.0, 10.0), (60.0, 0.0))  # (step size, from)
SINE = (30.0, 20.0, 0.2, 5.0)  # centre, amplitude (deg), frequency (Hz), seconds
SINE_SEGMENT_S = 0.1
OFFLINE_LATENCY_S = 0.05  # section 0b: poses this late after their exposure


@dataclass
class Segment:
    """A planned stretch of the target: ``kind`` "angle" (to ``deg`` over ``ramp_s``), "vent" (pressure 0)
    or "hold"; ``tag`` names what it measures ("step10", "sine", ...)."""

    kind: str
    seconds: float
    deg: float = math.nan
    tag: str = ""


@dataclass
class Run:
    times: list[float] = field(default_factory=list)  # plant time of each frame, s since the trial start
    true: list[np.ndarray] = field(default_factory=list)  # (6,) true θ
    starts: list[float] = field(default_factory=list)  # each step's start, s
    summary: dict[str, Any] = field(default_factory=dict)


def _steps_plan() -> list[Segment]:
    plan: list[Segment] = []
    for size, start in STEPS:
        if start == 0.0:
            plan += [Segment("vent", 0.3), Segment("hold", 1.2)]
        else:
            plan += [Segment("angle", 0.0, start), Segment("hold", HOLD_S)]
        plan += [
            Segment("angle", 0.0, start + size, f"step{size:g}"),
            Segment("hold", HOLD_S, tag=f"step{size:g}"),
        ]
    return plan


def _sine_plan() -> list[Segment]:
    c, a, f, seconds = SINE
    plan = [Segment("angle", 0.5, c), Segment("hold", 1.5)]
    n = round(seconds / SINE_SEGMENT_S)
    for k in range(1, n + 1):
        plan.append(
            Segment("angle", SINE_SEGMENT_S, c + a * math.sin(2 * math.pi * f * k * SINE_SEGMENT_S), "sine")
        )
    return plan


def _trial_text(plan: list[Segment], pressures: bool) -> str:
    """The trial of ``plan``: angle steps, or (``pressures``) the nominal law's pressures as set steps."""
    laws = nominal_laws()
    out = ['[trial]\nname = "bench angle"\n']
    last = {f: 0.0 for f in FINGERS}
    for seg in plan:
        if seg.kind == "hold":
            out.append(f'[[steps]]\nkind = "hold"\nduration_s = {seg.seconds}\n')
        elif seg.kind == "vent":
            table = ", ".join(f"{f} = 0" for f in FINGERS)
            out.append(f'[[steps]]\nkind = "set"\npressures_kpa = {{ {table} }}\nramp_s = {seg.seconds}\n')
            last = {f: -math.inf for f in FINGERS}
        elif pressures:
            kpa = {}
            for f in FINGERS:
                branch = Branch.LOADING if seg.deg >= last[f] else Branch.UNLOADING
                kpa[f] = laws[f].pressure_kpa(seg.deg, branch)
                last[f] = seg.deg
            table = ", ".join(f"{f} = {v:.3f}" for f, v in kpa.items())
            out.append(f'[[steps]]\nkind = "set"\npressures_kpa = {{ {table} }}\nramp_s = {seg.seconds}\n')
        else:
            table = ", ".join(f"{f} = {seg.deg:.4f}" for f in FINGERS)
            out.append(f'[[steps]]\nkind = "angle"\nangles_deg = {{ {table} }}\nramp_s = {seg.seconds}\n')
    return "\n".join(out)


def _run(plan: list[Segment], mode: str, out: Path, rig: Path, laws: dict | None) -> Run:
    """One trial of ``plan``: ``mode`` "closed", "feed-forward" or "pressure"."""
    from controller.reconstruct_proc import ProcessReconstructor, reconstruction_nice
    from evaluation.rig_truth import compare, fetch_truth, truth_base
    from hal.camera import open_source
    from sim.process import ROOT

    trial = parse_trial(_trial_text(plan, mode == "pressure"), "bench_angle.toml")
    settings = AngleSettings.feed_forward() if mode == "feed-forward" else None
    run = Run()
    with SimProcess(rig=rig, camera=True, fps=30.0, startup_timeout_s=60.0) as sim:
        config = sim.rig_config()
        recon = ProcessReconstructor(
            ROOT / "examples" / "calib" / "sim.toml", nice=reconstruction_nice(config.loop_realtime_priority)
        )
        source = sim.endpoints["camera"]
        cam = open_source(source, timeout_s=2.0, decode=False)
        base = truth_base(source)
        kept: dict[str, Any] = {}

        def truth(outcomes: list) -> dict[str, Any]:
            codes = [o.code for o in outcomes if o.code is not None]
            kept["truth"] = fetch_truth(base, codes) if base else {}
            return compare(outcomes, kept["truth"])

        runner = ProcessRunner(
            config,
            trial,
            camera=cam,
            reconstructor=recon,
            out_dir=out,
            truth=truth,
            angle_settings=settings,
            laws=laws,
        )
        try:
            runner.start_loop()
            run_dir = runner.start()
            runner.wait(120.0)
            t0 = runner.t0_ns
        finally:
            runner.close()
            cam.close()
            recon.close()
        run.summary = dict(runner.summary or {})
    for t in sorted(kept.get("truth", {}).values(), key=lambda t: t["pose_time_ns"]):
        run.times.append((t["pose_time_ns"] - t0) / 1e9)
        run.true.append(np.array([t["angles_deg"][f"{f}_theta_deg"] for f in FINGERS]))
    run.starts = _step_starts(run_dir)
    return run


def _step_starts(run_dir: Path | None) -> list[float]:
    import csv

    if run_dir is None:
        return []
    with open(run_dir / "events.csv", encoding="utf-8") as fh:
        return [float(r["time_s"]) for r in csv.DictReader(fh) if r["kind"] == "step"]


def _target(plan: list[Segment], starts: list[float], t: np.ndarray) -> np.ndarray:
    """The target θ at times ``t`` (NaN where the plan is not under angle control or vented)."""
    out = np.full(t.shape, np.nan)
    value = math.nan
    for k, seg in enumerate(plan):
        t0 = starts[k] if k < len(starts) else math.inf
        t1 = starts[k + 1] if k + 1 < len(starts) else math.inf
        inside = (t >= t0) & (t < t1)
        if seg.kind == "angle":
            start = value if math.isfinite(value) else seg.deg
            f = np.clip((t[inside] - t0) / seg.seconds, 0, 1) if seg.seconds > 0 else 1.0
            out[inside] = start + (seg.deg - start) * f
            value = seg.deg
        elif seg.kind == "hold":
            out[inside] = value
        else:
            value = math.nan
    return out


def _step_figures(plan: list[Segment], run: Run) -> dict[str, dict[str, float]]:
    t = np.array(run.times)
    true = np.array(run.true)
    target = _target(plan, run.starts, t)
    figures: dict[str, dict[str, float]] = {}
    for k, seg in enumerate(plan):
        if seg.kind != "hold" or not seg.tag.startswith("step") or k >= len(run.starts):
            continue
        size = float(seg.tag[4:])
        start = run.starts[k - 1]  # the angle step before the hold
        end = run.starts[k + 1] if k + 1 < len(run.starts) else start + HOLD_S
        span = (t >= start) & (t < end)
        steady = (t >= end - STEADY_S) & (t < end)
        err = true[steady] - target[steady, None]
        e_abs = np.abs(err).ravel()
        settle = []
        for j in range(len(FINGERS)):
            e = np.abs(true[span, j] - target[span])
            outside = np.nonzero(e > 2.0)[0]
            ts = t[span]
            settle.append(
                ts[outside[-1] + 1] - start
                if len(outside) and outside[-1] + 1 < len(ts)
                else (0.0 if not len(outside) else math.inf)
            )
        over = np.max(true[span] - target[span, None]) if span.any() else math.nan
        figures[f"{size:g}"] = {
            "median": float(np.median(e_abs)) if e_abs.size else math.nan,
            "p95": float(np.percentile(e_abs, 95)) if e_abs.size else math.nan,
            "settle_s": float(np.max(settle)) if settle else math.nan,
            "overshoot": float(max(over, 0.0)),
            "n": int(e_abs.size),
        }
    return figures


def _sine_rms(plan: list[Segment], run: Run) -> float:
    t = np.array(run.times)
    true = np.array(run.true)
    target = _target(plan, run.starts, t)
    first = next(k for k, s in enumerate(plan) if s.tag == "sine")
    if first >= len(run.starts):
        return math.nan
    on = (t >= run.starts[first]) & np.isfinite(target)
    err = true[on] - target[on, None]
    return float(np.sqrt(np.mean(err**2))) if err.size else math.nan


def _outcome(s: dict[str, Any]) -> str:
    return str(s.get("final_state")) + (f" ({s['fault_reason']})" if s.get("fault_reason") else "")


def _camera_line(s: dict[str, Any]) -> str:
    cam = s.get("camera") or {}
    lat = (cam.get("latency_ms") or {}).get("median")
    return (
        f"camera {cam.get('fps') or 0:.1f} fps, frame-to-pose latency median "
        f"{lat if lat is not None else float('nan'):.0f} ms, {s.get('counts', {}).get('dropped', 0)} dropped"
    )


def _rig(tmp: Path, wear: float = 0.0) -> Path:
    text = SIM_TOML.read_text(encoding="utf-8")
    # a shared machine starves the reconstruction for seconds at a time, and the simulator's replies: the
    # bench measures tracking, so it holds on a lost pose longer than a rig should (the hold and the fault
    # have their system tests) and gives the link and the loop's watchdog the budget bench_identify gives
    # them (with the rig's own watchdog a loaded host stalled the identification sweep, and every run
    # after it went on the nominal laws)
    text = text.replace(
        "control_rate_hz = 100",
        "control_rate_hz = 100\npose_hold_s = 1.0\npose_fault_s = 6.0\nloop_watchdog_s = 0.45",
    )
    text = text.replace("timeout_s = 0.05 ", "timeout_s = 0.25 ").replace(
        "sensor_timeout_s = 0.2 ", "sensor_timeout_s = 0.45 "
    )
    text += f"wear = {wear}\n"
    path = tmp / f"rig_wear{wear}.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _identify(tmp: Path, rig: Path) -> tuple[dict | None, str]:
    """``softhand identify --sim`` on the fingers: their laws (with the nominal palm), and what it said."""
    import subprocess
    import sys

    from actuation.file import load_actuators
    from sim.process import ROOT

    out = tmp / "actuators.toml"
    cmd = [sys.executable, "-m", "softhand", "identify", "--sim", "--rig", str(rig), "--out", str(out)]
    cmd += ["--channels", ",".join(FINGERS), "--runs", str(tmp / "identify")]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        return None, f"softhand identify exited {proc.returncode}: {proc.stderr.strip()[-300:]}"
    return {**nominal_laws(), **load_actuators(out)}, "identified by softhand identify --sim"


def _step_lines(results: dict[str, dict], label: str) -> list[str]:
    lines = []
    for size in ("10", "30", "60"):
        c = results["closed"].get(size)
        if c is None:
            lines.append(f"{label} step {size}°: no figures (the run did not reach it)")
            continue
        lines.append(
            f"{label} step {size}° closed loop: steady |θ−target| median {c['median']:.2f}° "
            f"({c['median'] / 1.0:.2f}× the 1.0° target), p95 {c['p95']:.2f}° ({c['p95'] / 2.0:.2f}× 2.0°), "
            f"settling {c['settle_s']:.2f} s"
            + (f" ({c['settle_s'] / 1.0:.2f}× 1.0 s)" if size == "30" else "")
            + f", overshoot {c['overshoot']:.2f}° ({c['overshoot'] / 3.0:.2f}× 3°), n={c['n']}"
        )
        for mode, figures in results.items():
            o = figures.get(size)
            if mode == "closed" or o is None:
                continue
            ratio = o["median"] / c["median"] if c["median"] > 0 else math.inf
            lines.append(
                f"  {mode}: median {o['median']:.2f}°, p95 {o['p95']:.2f}°: the closed loop's median is "
                f"{ratio:.1f}× smaller ({ratio / 3.0:.2f}× the 3× target)"
            )
    return lines


def _series(plan, modes, tmp: Path, rig: Path, laws, tag: str, lines: list[str]) -> dict[str, dict]:
    results = {}
    for mode in modes:
        r = _run(plan, mode, tmp / f"{tag}-{mode}", rig, laws)
        results[mode] = _step_figures(plan, r)
        lines.append(f"{tag} {mode}: {_outcome(r.summary)}, {_camera_line(r.summary)}")
        print(lines[-1], flush=True)
    return results


class _ModelLoop:
    """The plant at 100 Hz with poses of its true θ, ``latency_s`` late, every 1/30 s, noisy (seeded)."""

    def __init__(self, controller: Any, params: Any, latency_s: float = 0.05, noise_deg: float = 0.3) -> None:
        from sim.plant import Plant

        self.c, self.plant = controller, Plant(params, seed=1)
        self.t_ns, self.next_frame, self.cmd = 0, 0, np.zeros(9)
        self.latency_ns, self.noise = int(latency_s * 1e9), noise_deg
        self.rng = np.random.default_rng(2)
        self.pending: list[tuple[int, np.ndarray]] = []

    def pose(self) -> np.ndarray:
        """The camera's θ (6,) of the plant now: the truth with noise here."""
        return self.plant.state().theta_deg + self.rng.normal(0, self.noise, 6)

    def run(self, seconds: float, target: float) -> np.ndarray:
        from kinematics.names import CHANNELS

        want = np.full(6, float(target))
        out = []
        for _ in range(round(seconds * 100)):
            self.t_ns += 10_000_000
            self.plant.advance_to(self.t_ns)
            if self.t_ns >= self.next_frame:
                self.pending.append((self.t_ns, self.pose()))
                self.next_frame = self.t_ns + 33_333_333
            while self.pending and self.pending[0][0] + self.latency_ns <= self.t_ns:
                cap, theta = self.pending.pop(0)
                self.c.offer(theta, cap, self.t_ns)
            res = self.c.update(self.t_ns, 0.01, want, self.cmd, self.plant.measured)
            target_kpa = self.cmd.copy()
            target_kpa[[CHANNELS.index(f) for f in FINGERS]] = res.kpa
            target_kpa = np.clip(target_kpa, -60.0, 150.0)  # the example rig's limits and slew
            self.cmd = np.clip(target_kpa, self.cmd - 6.0, self.cmd + 6.0)
            self.plant.setpoint[:] = self.cmd
            out.append(self.plant.state().theta_deg.copy())
        return np.array(out)


def _model_lines() -> list[str]:
    from dataclasses import replace

    from controller.angle import AngleController
    from sim.plant import PlantParams

    ff = AngleSettings.feed_forward(pose_hold_s=59, pose_fault_s=60)
    lines = []
    for label, params in (("new", PlantParams()), (f"wear {WEAR}", replace(PlantParams(), wear=WEAR))):
        for size, start in STEPS:
            figs = []
            for settings in (None, ff):
                loop = _ModelLoop(
                    AngleController(nominal_laws(), np.full(9, -60.0), np.full(9, 150.0), settings), params
                )
                if start:
                    loop.run(2.0, start)
                th = loop.run(HOLD_S, start + size) - (start + size)
                err = np.abs(th[-round(STEADY_S * 100) :]).ravel()
                outside = [np.nonzero(np.abs(th[:, j]) > 2.0)[0] for j in range(6)]
                settle = max(((o[-1] + 1) * 0.01 if len(o) else 0.0) for o in outside)
                figs.append((np.median(err), np.percentile(err, 95), settle, max(0.0, th.max())))
            (m, p, st, ov), (fm, fp, _, _) = figs
            lines.append(
                f"model camera, {label}, step {size:g}°: closed median {m:.2f}° ({m:.2f}× 1.0°), p95 {p:.2f}° "
                f"({p / 2:.2f}× 2.0°), settling {st:.2f} s, overshoot {ov:.2f}° ({ov / 3:.2f}× 3°); nominal "
                f"feed-forward alone median {fm:.2f}°, p95 {fp:.2f}°: {fm / m:.1f}× the closed loop's "
                f"({fm / m / 3:.2f}× the 3× target)"
            )
    return lines


class _CameraLoop(_ModelLoop):
    """:class:`~benchmarks.bench_angle._ModelLoop` with poses from the renderer and the reconstruction."""

    def __init__(self, controller: Any, params: Any, camera: tuple) -> None:
        super().__init__(controller, params, latency_s=OFFLINE_LATENCY_S, noise_deg=0.0)
        self.renderer, self.recon = camera
        self.frames = 0

    def pose(self) -> np.ndarray:
        import cv2

        image = self.renderer.render(self.plant.hand_config()[1], frame_index=self.frames).image
        self.frames += 1
        _, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])
        return np.asarray(self.recon.reconstruct(cv2.imdecode(jpeg, cv2.IMREAD_COLOR)).theta_deg, float)


def _offline_lines() -> list[str]:
    """One line per step and hand (new, worn by WEAR on the new hand's laws): the closed loop's figures
    against the plant's true θ, as bench_angle's (targets: median ≤ 1.0°, p95 ≤ 2.0°, overshoot ≤ 3°)."""
    from dataclasses import replace

    from benchmarks.identify_offline import identify_offline
    from controller.angle import AngleController
    from kinematics.model import HandModel
    from sim.plant import PlantParams
    from sim.render import Renderer
    from vision.calib import load_calib, ortho_calib_path
    from vision.reconstruct import Reconstructor
    from vision.store import load_workspace

    model = HandModel()
    calib = load_calib(ortho_calib_path())
    camera = (Renderer(calib, model, seed=5), Reconstructor(calib, model, load_workspace(model)[0]))
    laws = {**nominal_laws(), **{c: f.law for c, f in identify_offline(PlantParams()).items()}}
    lines = []
    for label, params in (("new", PlantParams()), (f"wear {WEAR}", replace(PlantParams(), wear=WEAR))):
        for size, start in STEPS:
            loop = _CameraLoop(AngleController(laws, np.full(9, -60.0), np.full(9, 150.0)), params, camera)
            if start:
                loop.run(2.0, start)
            th = loop.run(HOLD_S, start + size) - (start + size)
            err = np.abs(th[-round(STEADY_S * 100) :]).ravel()
            outside = [np.nonzero(np.abs(th[:, j]) > 2.0)[0] for j in range(th.shape[1])]
            settle = max(((o[-1] + 1) * 0.01 if len(o) else 0.0) for o in outside)
            m, p, ov = np.median(err), np.percentile(err, 95), max(0.0, float(th.max()))
            lines.append(
                f"camera off the clock, {label}, step {size:g}°: closed median {m:.2f}° ({m:.2f}× 1.0°), "
                f"p95 {p:.2f}° ({p / 2:.2f}× 2.0°), settling {settle:.2f} s, overshoot {ov:.2f}° "
                f"({ov / 3:.2f}× 3°)"
            )
    return lines


def run() -> list[str]:
    lines = [f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"]
    lines += _model_lines()
    lines += _offline_lines()
    for line in lines[1:]:
        print(line, flush=True)
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        rig = _rig(tmp)
        laws, said = _identify(tmp, rig)
        lines.append(f"laws: {said}" + ("" if laws else "; the nominal laws instead"))
        print(lines[-1], flush=True)
        plan = _steps_plan()
        new = _series(plan, ("closed", "feed-forward", "pressure"), tmp, rig, laws, "new", lines)
        lines += _step_lines(new, "new hand,")
        worn = _series(plan, ("closed", "feed-forward"), tmp, _rig(tmp, WEAR), laws, f"wear{WEAR}", lines)
        lines += _step_lines(worn, f"wear {WEAR} on the new hand's laws,")
        sine = _sine_plan()
        r = _run(sine, "closed", tmp / "sine", rig, laws)
        rms = _sine_rms(sine, r)
        lines.append(
            f"sinusoid 0.2 Hz ±20° about 30°, closed loop: RMS {rms:.2f}° ({rms / 2.0:.2f}× the 2° target); "
            f"{_outcome(r.summary)}, {_camera_line(r.summary)}"
        )
    return lines


if __name__ == "__main__":
    for line in run():
        print(line)

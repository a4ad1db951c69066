"""``softhand run TRIAL`` (a scripted trial on a rig, or on the simulated rig with ``--sim``) and
``softhand replay RUN`` (open a run's recording in the rerun viewer).

The trial is read and checked against the rig file before anything connects, so a bad trial exits 2 with
the file, line and step and no device sees a write. Ctrl-C once pauses at the next step boundary (Enter
resumes); twice vents and aborts. Every way out ends with the rig vented.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING, Any

from softhand.commands.laws import add_actuators_option, resolve_laws

if TYPE_CHECKING:  # annotations only: the CLI imports its packages when a command runs (start-up time)
    from collections.abc import Callable

    from controller.reconstruct_proc import ProcessReconstructor
    from hal.camera import FrameSource
    from sim.process import SimProcess

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_RIG = ROOT / "examples" / "rigs" / "sim.toml"
DEFAULT_CALIB = ROOT / "examples" / "calib" / "sim.toml"


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "run",
        help="run a scripted grasp trial (on a rig, or on the simulated rig with --sim)",
        description=(
            "Run TRIAL (a trial.toml) on the rig: safety interlocks in the control loop, the camera's frames "
            "paired with the pressures and reconstructed online, everything recorded to a run folder "
            "(trial.rrd, samples.csv, frames.csv, events.csv, summary.json). Ctrl-C once pauses at the next "
            "step boundary, twice vents and aborts. Exit code 0 when the trial completes, 2 for bad input "
            "(nothing moved), 3 on a FAULT (during the trial, or before it started: the rig unreachable, its link "
            "lost), 130 when aborted."
        ),
    )
    p.add_argument("trial", type=Path, metavar="TRIAL", help="the trial.toml")
    p.add_argument("--rig", type=Path, default=DEFAULT_RIG, help="rig.toml (default examples/rigs/sim.toml)")
    p.add_argument(
        "--sim", action="store_true", help="start the simulated rig in its own process, stop it after"
    )
    p.add_argument("--out", type=Path, default=Path("runs"), help="folder for run folders (default ./runs)")
    p.add_argument("--no-vision", action="store_true", help="no camera, no online reconstruction")
    p.add_argument("--dry-run", action="store_true", help="print the planned timeline per channel and exit")
    p.add_argument(
        "--rate", type=float, default=None, help="control-loop rate, Hz (default: trial, rig, 100)"
    )
    p.add_argument(
        "--fps", type=float, default=30.0, help="simulated camera frame rate with --sim (default 30)"
    )
    p.add_argument("--camera", default=None, help="camera source (default: the rig file's [camera])")
    p.add_argument(
        "--calib", type=Path, default=None, help="calib.toml (default: the rig file's, else the sim's)"
    )
    p.add_argument(
        "--trigger", action="store_true", help="pulse the rig's trigger output once per frame (--fps)"
    )
    p.add_argument(
        "--image-every",
        type=int,
        default=1,
        help="log every n-th camera image to trial.rrd (0: none; default 1)",
    )
    add_actuators_option(p)
    add_live_options(p, "the trial")
    p.add_argument("--json", action="store_true", help="print the run's summary as one JSON object")
    p.set_defaults(func=run)

    r = subparsers.add_parser(
        "replay",
        help="open a run folder's recording in the rerun viewer",
        description=(
            "Open RUN/trial.rrd (with RUN/analysis.rrd when present) in the rerun viewer. The viewer's "
            "servers listen on loopback unless --bind says otherwise; on a machine without a display, use "
            "--web and open the printed address in a browser. A recording cut off by a crash (no footer) "
            "is repaired first with rerun's own tool, the cut file kept as trial.rrd.partial."
        ),
    )
    r.add_argument("run_dir", type=Path, metavar="RUN", help="a run folder (or a .rrd file)")
    r.add_argument(
        "--web", action="store_true", help="serve the web viewer instead of opening the native one"
    )
    r.add_argument(
        "--bind",
        default="127.0.0.1",
        metavar="ADDRESS",
        help="address the viewer's servers listen on (default 127.0.0.1: this machine only)",
    )
    r.add_argument("--print", dest="print_only", action="store_true", help="only print the viewer command")
    r.set_defaults(func=replay)


def add_live_options(p: argparse.ArgumentParser, what: str) -> None:
    """``--view | --serve`` and ``--bind``: watch ``what`` live in rerun (shared by run and tui)."""
    live = p.add_mutually_exclusive_group()
    live.add_argument(
        "--view",
        action="store_true",
        help=f"watch {what} live in the rerun viewer (a window; it stays open after a trial)",
    )
    live.add_argument(
        "--serve",
        action="store_true",
        help=f"serve rerun's web viewer with {what} live (open the printed address; stops with the command)",
    )
    p.add_argument(
        "--bind",
        default="127.0.0.1",
        metavar="ADDRESS",
        help="address the live viewer's servers listen on (default 127.0.0.1: this machine only)",
    )


# --------------------------------------------------------------------------------------------------
# One trial, start to end (shared by run and demo)


def execute_trial(
    trial_path: Path,
    rig_path: Path,
    *,
    sim: bool,
    out: Path,
    vision: bool = True,
    rate_hz: float | None = None,
    fps: float = 30.0,
    camera_source: str | None = None,
    calib_path: Path | None = None,
    trigger: bool = False,
    image_every: int = 1,
    progress: bool = True,
    interactive: bool = True,
    live: str | None = None,
    bind: str = "127.0.0.1",
    phi_min_theta_deg: float | None = None,
    actuators: Path | None = None,
) -> dict[str, Any]:
    """Check, connect, run, record; returns the run's summary (``run_dir`` added). Raises the packages'
    errors (exit code 2) for bad input before anything is written to a device. ``live``: "view" or
    "serve" streams the recording to a live rerun viewer too (its servers on ``bind``).
    ``phi_min_theta_deg``: the least true |θ| (deg) at which the ground truth's deflection error counts
    φ (default :data:`analysis.deflection.PHI_MIN_THETA_DEG`)."""
    import hal  # lazy: CLI start-up time
    from controller import ProcessRunner, load_trial  # lazy: CLI start-up time
    from controller.program import compile_program  # lazy: CLI start-up time

    config = hal.load_rig(rig_path)
    laws, laws_note = resolve_laws(actuators, rig_path)
    # validated against the rig (and the fingers' reachable angles): refused before anything connects
    trial = load_trial(trial_path, config, laws)
    has_camera = camera_source is not None or sim or config.camera is not None
    trial.check_waits(online=vision and has_camera)
    program = compile_program(trial)  # once; the runner takes it as it is
    with ExitStack() as stack:
        viewer = _start_live(stack, live, bind) if live else None
        simproc = None
        if sim:
            simproc = _start_sim(stack, rig_path, vision, fps)
            host, port = simproc.address()
            config = hal.with_transport(config, kind="modbus-tcp", host=host, port=port)
        camera = reconstructor = truth = None
        source = _camera_source(camera_source, simproc, config) if vision else None
        if source is not None:
            calib = calib_path or (config.camera.calib if config.camera and config.camera.calib else None)
            camera, reconstructor, truth = _open_vision(
                stack, str(source), calib or DEFAULT_CALIB, phi_min_theta_deg
            )
        # the control loop in a process of its own, which opens (and closes) the rig
        runner = ProcessRunner(
            config,
            trial,
            program=program,
            rate_hz=rate_hz,
            camera=camera,
            reconstructor=reconstructor,
            out_dir=out,
            truth=truth,
            trigger_fps=fps if trigger else None,
            image_every=image_every,
            live_url=viewer.url if viewer else None,
            laws=laws,
            laws_note=laws_note,
        )
        stack.callback(runner.close)
        runner.start_loop()
        with _interrupts(runner, interactive) as interrupts:
            run_dir = _start(runner)
            if progress:
                print(f"running {trial.name} → {run_dir}", file=sys.stderr, flush=True)
            _wait(runner, progress)
        runner.close()
        if viewer is not None and viewer.mode == "view" and not interrupts.interrupted:
            viewer.detach()  # the user's window: it stays open after the trial (a Ctrl-C ends it)
        summary = dict(runner.summary or {})
        summary["run_dir"] = str(run_dir)
        return summary


def _start(runner: Any) -> Path | None:
    """``runner.start()``; a refusal there is the rig's (the trial was checked before anything
    connected): a link lost or a FAULT latched while idle, exit code 3, not bad input."""
    from controller.errors import ControllerError  # lazy: CLI start-up time

    try:
        return runner.start()
    except ControllerError as exc:
        raise FaultBeforeStart(f"the trial did not start: {exc}") from None


class FaultBeforeStart(Exception):
    """The rig faulted before the trial started (nothing ran): exit code 3, as for a FAULT in a trial;
    exit code 2 stays for bad input."""

    exit_code = 3


def _camera_source(given: str | None, simproc: SimProcess | None, config: Any) -> str | None:
    """The camera to open: ``--camera``, else the simulator's, else the rig file's [camera] (None: none)."""
    source = given or (simproc.endpoints.get("camera") if simproc else None)
    if source is None and config.camera is not None:
        source = config.camera.source
    return source


def _start_live(stack: ExitStack, mode: str, bind: str) -> Any:
    """The live rerun viewer (:class:`vision.rerun_viewer.LiveViewer`), ended when ``stack`` closes."""
    from vision.rerun_viewer import LiveViewer  # only with --view/--serve

    viewer = LiveViewer(mode, bind=bind)  # type: ignore[arg-type]
    stack.callback(viewer.stop)
    viewer.start()
    if mode == "serve":
        print(
            f"live view: open {viewer.web_url} in a browser (the server stops with this run)",
            file=sys.stderr,
            flush=True,
        )
    else:
        print(f"live view: rerun viewer listening on {viewer.url}", file=sys.stderr, flush=True)
    return viewer


def _start_sim(stack: ExitStack, rig_path: Path, camera: bool, fps: float) -> SimProcess:
    """The simulated rig (with its camera) in a process of its own, stopped when ``stack`` closes."""
    from sim.process import SimProcess  # only with --sim

    simproc = SimProcess(rig=rig_path, camera=camera, fps=fps, startup_timeout_s=30.0, own_process_group=True)
    stack.callback(simproc.stop)
    simproc.start()
    return simproc


def _open_vision(
    stack: ExitStack, source: str, calib: Path, phi_min_theta_deg: float | None = None
) -> tuple[FrameSource, ProcessReconstructor, Callable[[list], dict[str, Any]] | None]:
    """The camera, the reconstructor (in its own process) and, for the simulated camera, the ground truth
    for the summary; each closed when ``stack`` closes."""
    from controller.reconstruct_proc import ProcessReconstructor  # lazy: CLI start-up time
    from evaluation.rig_truth import compare, fetch_truth, truth_base  # lazy: CLI start-up time
    from hal.camera import open_source  # lazy: CLI start-up time

    reconstructor = ProcessReconstructor(calib)
    stack.callback(reconstructor.close)
    camera = open_source(source, timeout_s=2.0)
    stack.callback(camera.close)
    base = truth_base(source)
    if base is None:
        return camera, reconstructor, None

    def truth(outcomes: list) -> dict[str, Any]:
        codes = [o.code for o in outcomes if o.code is not None]
        if phi_min_theta_deg is None:
            return compare(outcomes, fetch_truth(base, codes))
        return compare(outcomes, fetch_truth(base, codes), phi_min_theta_deg)

    return camera, reconstructor, truth


def _wait(runner: Any, progress: bool) -> None:
    from controller import events as ev  # lazy: CLI start-up time

    q = runner.subscribe(maxsize=200)
    try:
        while not runner.wait(0.5):
            if not progress:
                continue
            last = None
            while not q.empty():
                e = q.get_nowait()
                if isinstance(e, ev.Mark | ev.Fault | ev.StateChanged):
                    print(f"  {e.t_s:7.2f} s  {_describe(e)}", file=sys.stderr, flush=True)
                elif isinstance(e, ev.Stats):
                    last = e
            if last is not None:
                s = last.stats
                print(
                    f"  {last.t_s:7.2f} s  {s['cycle_rate_hz']:.0f} Hz, frames {s['frames']} "
                    f"({s['reconstructed']} reconstructed, {s['dropped_frames']} dropped)",
                    file=sys.stderr,
                    flush=True,
                )
    finally:
        runner.unsubscribe(q)


def _describe(e: Any) -> str:
    from controller import events as ev  # lazy: CLI start-up time

    if isinstance(e, ev.Mark):
        return f"stage {e.name}"
    if isinstance(e, ev.Fault):
        return f"FAULT: {e.reason}"
    return f"state {e.state.value}" + (f" ({e.reason})" if e.reason else "")


class _interrupts:
    """Ctrl-C once: pause at the next step boundary (Enter resumes); twice: vent and abort. SIGTERM: vent and
    abort at once."""

    def __init__(self, runner: Any, interactive: bool) -> None:
        self.runner = runner
        self.interactive = interactive
        self.count = 0
        self.terminated = False
        self.previous: Any = None

    @property
    def interrupted(self) -> bool:
        """Whether a Ctrl-C or a SIGTERM came during the trial."""
        return self.count > 0 or self.terminated

    def __enter__(self) -> _interrupts:
        if threading.current_thread() is threading.main_thread():
            self.previous = signal.signal(signal.SIGINT, self._handler)
            self.previous_term = signal.signal(signal.SIGTERM, self._terminate)
        return self

    def __exit__(self, *exc: object) -> None:
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)
            signal.signal(signal.SIGTERM, self.previous_term)

    def _terminate(self, signum: int, frame: Any) -> None:
        self.terminated = True
        print("\nSIGTERM: venting and aborting", file=sys.stderr, flush=True)
        threading.Thread(target=self.runner.abort, args=("aborted by SIGTERM",), daemon=True).start()

    def _handler(self, signum: int, frame: Any) -> None:
        self.count += 1
        if self.count == 1:
            print(
                "\nCtrl-C: pausing at the next step boundary (Enter resumes, Ctrl-C again vents and aborts)",
                file=sys.stderr,
                flush=True,
            )
            threading.Thread(target=self._pause, daemon=True).start()
        else:
            print("\nCtrl-C again: venting and aborting", file=sys.stderr, flush=True)
            threading.Thread(target=self.runner.abort, args=("aborted by Ctrl-C",), daemon=True).start()

    def _pause(self) -> None:
        self.runner.pause()
        if self.interactive and sys.stdin is not None and sys.stdin.isatty():
            sys.stdin.readline()
            if self.count == 1:
                self.count = 0
                self.runner.resume()
                print("resumed", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------------------------------
# Handlers


def run(args: argparse.Namespace) -> int:
    import hal  # lazy: CLI start-up time
    from controller import format_timeline, load_trial, plan_timeline  # lazy: CLI start-up time
    from controller.program import compile_program  # lazy: CLI start-up time

    if args.dry_run:
        config = hal.load_rig(args.rig)
        laws, _ = resolve_laws(args.actuators, args.rig)
        trial = load_trial(args.trial, config, laws)  # validated against the rig
        timeline = plan_timeline(trial, config, compile_program(trial), laws)
        if args.json:
            print(
                json.dumps(
                    {
                        "trial": trial.name,
                        "total_s": timeline.total_s,
                        "waits": timeline.waits,
                        "marks": timeline.marks,
                        "times_s": timeline.times_s.tolist(),
                        "setpoints_kpa": {c: timeline.kpa[:, i].tolist() for i, c in enumerate(_channels())},
                        "angle_targets_deg": _angle_targets(timeline),
                    },
                    indent=2,
                )
            )
        else:
            print(format_timeline(timeline, trial))
        return 0
    summary = execute_trial(
        args.trial,
        args.rig,
        sim=args.sim,
        out=args.out,
        vision=not args.no_vision,
        rate_hz=args.rate,
        fps=args.fps,
        camera_source=args.camera,
        calib_path=args.calib,
        trigger=args.trigger,
        image_every=args.image_every,
        progress=not args.json,
        live="view" if args.view else "serve" if args.serve else None,
        bind=args.bind,
        actuators=args.actuators,
    )
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print_summary(summary)
    return {"done": 0, "aborted": 130}.get(summary.get("final_state", ""), 3)


def _angle_targets(timeline: Any) -> dict[str, list[float | None]]:
    """The fingers under angle control at some point: their targets at the breakpoints (None: pressure
    control)."""
    from kinematics.names import FINGERS  # lazy: CLI start-up time

    a = timeline.angles_deg
    out: dict[str, list[float | None]] = {}
    for k, f in enumerate(FINGERS):
        col = a[:, k]
        if (col == col).any():
            out[f] = [None if v != v else float(v) for v in col]
    return out


def _channels() -> tuple[str, ...]:
    from kinematics.names import CHANNELS  # lazy: CLI start-up time

    return CHANNELS


def print_summary(s: dict[str, Any]) -> None:
    counts = s.get("counts", {})
    print(f"run folder: {s['run_dir']}")
    print(
        f"final state: {s.get('final_state')}" + (f" ({s['fault_reason']})" if s.get("fault_reason") else "")
    )
    print(
        f"duration: {s.get('duration_s', 0):.2f} s, samples {counts.get('samples')}, frames {counts.get('frames')}"
    )
    frames_line = _frames_line(s)
    if frames_line:
        print(frames_line)
    cam = s.get("camera") or {}
    if cam:
        lat = cam.get("latency_ms", {})
        med = lat.get("median")
        print(
            f"camera: {cam.get('frames')} frames ({cam.get('fps') or 0:.1f} fps)"
            + (
                f", {cam['success_rate']:.1%} of the frames attempted reconstructed"
                if cam.get("success_rate") is not None
                else ""
            )
            + (f", frame-to-pose latency median {med:.0f} ms" if med is not None else "")
        )
    loop = s.get("loop") or {}
    if loop.get("within_1ms") is not None:
        print(
            f"control loop: {s.get('rate_hz'):.0f} Hz, {loop['within_1ms']:.1%} of cycles within 1 ms, "
            f"p99 lateness {loop['lateness_p99_ms']:.2f} ms"
        )
    gt = s.get("ground_truth") or {}
    be = gt.get("bending_error_deg") or {}
    if be.get("median") is not None:
        print(
            f"bending error vs simulator truth ({gt.get('frames_compared')} frames): "
            f"median {be['median']:.2f}°, p95 {be['p95']:.2f}°"
        )
    de = gt.get("deflection_error_deg") or {}
    if de.get("median") is not None:
        print(
            f"deflection error vs simulator truth ({de.get('n')} finger values with |θ| ≥ "
            f"{gt.get('deflection_min_theta_deg', 0):g}°): median {de['median']:.2f}°, p95 {de['p95']:.2f}°"
        )
    faults = s.get("faults") or []
    print(f"faults: {len(faults)}" + "".join(f"\n  {f['time_s']:.3f} s {f['reason']}" for f in faults))


def _frames_line(s: dict[str, Any]) -> str | None:
    """The frames of a run, apart: reconstructed, dropped (never attempted: the reconstruction was busy),
    failed (attempted, no pose). None for a run without frames."""
    counts = s.get("counts", {})
    if not counts.get("frames"):
        return None
    rate = s.get("reconstruction_rate")
    return (
        f"frames: {counts['frames']}: {counts.get('reconstructed', 0)} reconstructed"
        + (f" ({rate:.1%})" if rate is not None else "")
        + f", {counts.get('dropped', 0)} dropped (the reconstruction was busy), "
        f"{counts.get('failed', 0)} failed (no pose)"
    )


def replay(args: argparse.Namespace) -> int:
    from analysis.recovery import check_run_folder, repair_recording
    from controller.errors import ControllerError  # lazy: CLI start-up time

    path = args.run_dir
    # a recording cut off by a crash is repaired first (rerun's own tool; the cut file kept), and said
    notes = [repair_recording(path)] if path.suffix == ".rrd" else check_run_folder(path)
    for line in filter(None, notes):
        print(f"note: {line}")
    files = [path] if path.suffix == ".rrd" else [path / "trial.rrd", path / "analysis.rrd"]
    files = [f for f in files if f.exists()]
    if not files:
        raise ControllerError(f"{path}: no trial.rrd here; give a run folder written by `softhand run`")
    exe = Path(sys.executable).with_name("rerun")
    # rerun's own default is every interface (0.0.0.0): a recording stays on this machine unless asked
    cmd = [str(exe) if exe.exists() else "rerun", "--bind", args.bind, *map(str, files)]
    if args.web:
        cmd.append("--serve-web")
    print(" ".join(cmd))
    if args.print_only:
        return 0
    if not args.web and sys.platform.startswith("linux") and not _has_display():
        raise ControllerError(
            "no display here (neither DISPLAY nor WAYLAND_DISPLAY is set): use "
            f"`softhand replay {path} --web` and open the address it prints in a browser"
        )
    return _run_viewer(cmd)


def _has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _run_viewer(cmd: list[str]) -> int:
    """Run the viewer until it exits; SIGTERM or Ctrl-C to softhand ends it too (no server left behind).

    ``rerun`` is a launcher that starts the viewer binary as its own child and does not pass signals on, so
    the viewer runs in a process group of its own and the whole group is ended.
    """
    proc = subprocess.Popen(cmd, start_new_session=True)

    def end_group() -> None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)

    def stop(signum: int, frame: Any) -> None:
        end_group()

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        code = proc.wait()
    except KeyboardInterrupt:
        end_group()
        proc.wait()
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    end_group()  # the launcher is gone: leave no viewer of its own behind
    return code

"""``softhand tui``: the operator console (Textual) on a rig, or on a simulated rig it starts itself.

    softhand tui --sim                       # starts `softhand sim` in its own process, stops it on exit
    softhand tui --rig my_rig.toml --trials my_trials/

The rig, the camera and the reconstruction are opened in a worker thread once the screen is up (the
banner says CONNECTING); quitting aborts a running trial, vents the rig and closes everything, the
simulator process last. The simulator process (:class:`sim.process.SimProcess`) and the
reconstruction process are the ones ``softhand run`` uses.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_RIG = ROOT / "examples" / "rigs" / "sim.toml"
DEFAULT_TRIALS = ROOT / "examples" / "trials"


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "tui",
        help="the terminal UI: pick and run grasp trials, watch the rig live, e-stop",
        description=(
            "Run scripted grasp trials from a terminal UI: a trial picker with each trial's planned "
            "profile and errors, the live pressures, link and camera figures, an event log, and an e-stop "
            "key (space) that vents at once from every screen."
        ),
    )
    # as in `softhand run`: --rig names the rig, and with --sim the rig the simulator serves
    p.add_argument(
        "--rig",
        type=Path,
        default=None,
        help="rig.toml (default examples/rigs/sim.toml; with --sim: the rig the simulator serves)",
    )
    p.add_argument(
        "--sim", action="store_true", help="start the simulated rig (softhand sim) in its own process"
    )
    p.add_argument(
        "--sim-rig", type=Path, default=None, help=argparse.SUPPRESS
    )  # the old name of --rig --sim
    p.add_argument(
        "--trials",
        type=Path,
        default=DEFAULT_TRIALS,
        help="folder of trial files (*.toml; default examples/trials)",
    )
    p.add_argument("--out", type=Path, default=Path("runs"), help="where run folders are written (./runs)")
    p.add_argument("--no-vision", action="store_true", help="no camera, no online reconstruction")
    p.add_argument("--camera", default=None, help="camera source (default: the rig file's [camera])")
    p.add_argument("--calib", type=Path, default=None, help="calib.toml (default: the rig's, else the sim's)")
    p.add_argument("--fps", type=float, default=30.0, help="simulated camera frame rate with --sim (30)")
    p.add_argument("--rate", type=float, default=None, help="control-loop rate, Hz (default: the rig's)")
    from softhand.commands.laws import add_actuators_option
    from softhand.commands.run import add_live_options  # the same options as `softhand run`

    add_actuators_option(p)
    add_live_options(p, "each trial")
    p.set_defaults(func=run)


def make_factory(
    rig_config: Any,
    *,
    camera_source: str | None,
    reconstructor: Any,
    out_dir: Path,
    rate_hz: float | None,
    **runner_options: Any,
):
    """A :data:`tui.contract.RunnerFactory`: opens the camera, builds the runner, whose control loop runs in
    a process of its own and opens the rig there (``runner_options`` go to
    :class:`controller.ProcessRunner`).

    ``reconstructor`` is made before the app starts: Textual captures ``sys.stderr`` while it runs, and
    multiprocessing cannot start a child process then (its resource tracker passes stderr's descriptor).
    """

    def factory():
        # lazy: only this command loads these, so `softhand --help` and the others start fast
        from controller import ProcessRunner
        from tui.connection import RigConnection, closing_on_error

        with closing_on_error([]) as opened:  # closes what was opened if a later part fails
            camera = None
            if camera_source is not None:
                from hal.camera import open_source

                camera = open_source(camera_source, timeout_s=2.0)
                opened.insert(0, camera.close)
            runner = ProcessRunner(
                rig_config,
                rate_hz=rate_hz,
                camera=camera,
                reconstructor=reconstructor,
                out_dir=out_dir,
                **runner_options,
            )
        # the runner first (its loop's process vents and closes the rig), then the camera
        return RigConnection(runner, opened)

    return factory


def _rig_path(args: argparse.Namespace) -> Path:
    """The rig file: ``--rig`` (with ``--sim`` the one the simulator serves; ``--sim-rig`` its old name)."""
    return args.rig or (args.sim_rig if args.sim else None) or DEFAULT_RIG


def run(args: argparse.Namespace) -> int:
    # lazy: only this command loads these, so `softhand --help` and the others start fast
    import hal
    from tui.app import SoftHandApp

    sim = None
    vision = not args.no_vision
    if args.sim:
        from sim.process import SimProcess

        sim = SimProcess(rig=_rig_path(args), camera=vision, fps=args.fps, startup_timeout_s=30.0).start()
        config = sim.rig_config()  # the sim's rig file, pointed at the port it chose
        camera_source = args.camera or sim.endpoints.get("camera")
    else:
        config = hal.load_rig(_rig_path(args))
        camera_source = args.camera or (config.camera.source if config.camera is not None else None)
    calib = args.calib or (config.camera.calib if config.camera is not None else None)
    laws, laws_note = _laws(args)
    reconstructor = viewer = None
    try:
        viewer = _start_live(args)
        if vision and camera_source is not None:
            from controller.reconstruct_proc import ProcessReconstructor
            from softhand.commands.run import DEFAULT_CALIB

            reconstructor = ProcessReconstructor(calib or DEFAULT_CALIB)
        factory = make_factory(
            config,
            camera_source=camera_source if vision else None,
            reconstructor=reconstructor,
            out_dir=args.out,
            rate_hz=args.rate,
            live_url=viewer.url if viewer is not None else None,
            laws=laws,
            laws_note=laws_note,
        )
        if not args.sim and args.rig is None:
            factory = _hinting(factory, "no simulated rig running? `softhand tui --sim` starts one")
        app = SoftHandApp(config, factory, args.trials, laws=laws)
        code = app.run()
        app.close_rig()  # however the app ended, the rig is vented and closed before the sim stops
    finally:
        if reconstructor is not None:
            reconstructor.close()
        if sim is not None:
            sim.stop()
        if viewer is not None:
            viewer.stop()  # the viewer goes with the console
    return int(code or 0)


def _laws(args: argparse.Namespace) -> tuple[Any, str | None]:
    """The angle controller's laws: ``--actuators``, else actuators.toml beside the rig file, else nominal."""
    from softhand.commands.laws import resolve_laws

    return resolve_laws(args.actuators, _rig_path(args))


def _hinting(factory: Any, hint: str) -> Any:
    """``factory`` whose failure to open the rig or the camera ends with ``hint`` (what to do instead)."""

    def wrapped() -> Any:
        from tui.errors import TuiError  # lazy: only this command loads the TUI

        try:
            return factory()
        except Exception as exc:
            raise TuiError(f"{exc}; {hint}") from exc

    return wrapped


def _start_live(args: argparse.Namespace) -> Any:
    """The live rerun viewer of ``--view``/``--serve`` (None without), started before the screen is up
    so its address is printed where the user can read it."""
    if not (args.view or args.serve):
        return None
    from vision.rerun_viewer import LiveViewer  # only with --view/--serve

    viewer = LiveViewer("view" if args.view else "serve", bind=args.bind).start()
    where = viewer.web_url if args.serve else viewer.url
    print(f"live view: {where} (each trial streams there; stops when the console quits)", flush=True)
    return viewer

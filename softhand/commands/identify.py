"""``softhand identify [--rig RIG] [--sim] [--out actuators.toml]``: each channel's pressure → angle law.

The sweep (:mod:`actuation.sweep`) is planned from the rig file's limits and refused (exit 2) before
anything connects when they leave no room; it runs as a trial through the normal runner, with the camera
and the online reconstruction; the laws are fitted (:mod:`actuation.identify`) from the run folder's
pressures and *reconstructed* angles (frames.csv: never the simulator's truth) and written to
actuators.toml (docs/files/actuators.md); an existing file keeps the channels not identified this time.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

from softhand.commands.run import DEFAULT_RIG


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "identify",
        help="identify each channel's pressure → angle law from a sweep through the camera; write actuators.toml",
        description=(
            "Sweep the hand's channels (per group: loading and unloading ramps over each channel's range in "
            "the rig file, a hold at each end; about 61 s for the whole hand on the simulated rig) as a trial "
            "with the camera and the online reconstruction, fit each channel's law (a saturating curve with "
            "backlash hysteresis and a lag) to the measured pressures and the reconstructed angles, print "
            "the residual RMS and the hysteresis width per channel and write actuators.toml. The run folder "
            "of the sweep stays in --runs. Exit code 0 when every channel was fitted, 2 for bad input or "
            "limits that leave no room for a sweep (nothing moved), 3 when the sweep faulted (nothing "
            "written), 130 when aborted."
        ),
    )
    p.add_argument("--rig", type=Path, default=DEFAULT_RIG, help="rig.toml (default examples/rigs/sim.toml)")
    p.add_argument(
        "--sim", action="store_true", help="start the simulated rig (with its camera) in its own process"
    )
    p.add_argument(
        "--out",
        type=Path,
        default=Path("actuators.toml"),
        help="the actuators file (default ./actuators.toml)",
    )
    p.add_argument(
        "--channels",
        default=None,
        metavar="C,C",
        help="identify only these channels, comma-separated (default all nine: F1..F6, P1..P3)",
    )
    p.add_argument(
        "--runs", type=Path, default=Path("runs"), help="folder for the sweep's run folder (default ./runs)"
    )
    p.add_argument(
        "--fps", type=float, default=30.0, help="simulated camera frame rate with --sim (default 30)"
    )
    p.add_argument("--camera", default=None, help="camera source (default: the rig file's [camera])")
    p.add_argument(
        "--calib", type=Path, default=None, help="calib.toml (default: the rig file's, else the sim's)"
    )
    p.add_argument("--json", action="store_true", help="print the fits as one JSON object")
    p.set_defaults(func=run)


class SweepFailed(Exception):
    """The sweep did not complete (a FAULT, or aborted): nothing is written."""

    exit_code = 3


def run(args: argparse.Namespace) -> int:
    import hal  # lazy: CLI start-up time
    from actuation.sweep import ChannelLimits, plan_sweep
    from kinematics.names import CHANNELS

    config = hal.load_rig(args.rig)
    limits = {c.name: ChannelLimits(c.p_min_kpa, c.p_max_kpa, c.max_slew_kpa_s) for c in config.channels}
    wanted = CHANNELS if args.channels is None else [c.strip() for c in args.channels.split(",") if c.strip()]
    plan = plan_sweep(limits, wanted, where=str(args.rig))  # refused here, before anything connects
    if not args.json:
        print(f"identifying {', '.join(plan.channels)}: a sweep of {plan.total_s:.0f} s", file=sys.stderr)
    summary = _sweep(args, plan)
    if summary.get("final_state") != "done":
        code = 130 if summary.get("final_state") == "aborted" else 3
        reason = summary.get("fault_reason") or summary.get("final_state")
        print(
            f"softhand identify: the sweep ended {reason}; nothing written ({summary['run_dir']})",
            file=sys.stderr,
        )
        return code
    fits = _fit(Path(summary["run_dir"]), plan, quiet=args.json)
    written = _write(args.out, fits, Path(summary["run_dir"]))
    report = _report(fits, written, summary["run_dir"])
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        _print(report)
    return 0


def _sweep(args: argparse.Namespace, plan: Any) -> dict[str, Any]:
    from softhand.commands.run import execute_trial

    with tempfile.TemporaryDirectory(prefix="softhand-identify-") as tmp:
        trial = Path(tmp) / "identification_sweep.toml"
        trial.write_text(plan.trial_toml(), encoding="utf-8")
        return execute_trial(
            trial,
            args.rig,
            sim=args.sim,
            out=args.runs,
            fps=args.fps,
            camera_source=args.camera,
            calib_path=args.calib,
            progress=not args.json,
        )


def _fit(run_dir: Path, plan: Any, quiet: bool) -> Any:
    from actuation import ActuationError
    from analysis.actuator_fit import fit_run
    from analysis.runfolder import read_run
    from softhand.progress import step_progress

    run = read_run(run_dir)
    with step_progress() as progress:
        task = progress.add_task("fitting", total=len(plan.channels), visible=not quiet)
        fits = None
        for c in plan.channels:
            progress.update(task, description=f"fitting {c}")
            one = fit_run(run, [c], ranges_kpa=plan.span_kpa)
            fits = one if fits is None else _merge(fits, one)
            progress.advance(task)
    if fits.notes:
        raise ActuationError(
            f"softhand identify: {run_dir}: "
            + "; ".join(f"{c}: {note}" for c, note in fits.notes.items())
            + "; nothing written"
        )
    return fits


def _merge(a: Any, b: Any) -> Any:
    from analysis.actuator_fit import LawFits

    return LawFits({**a.fits, **b.fits}, {**a.notes, **b.notes}, a.nominal)


def _write(out: Path, fits: Any, run_dir: Path) -> Path:
    from actuation import read_actuators, write_actuators

    date = dt.datetime.now(dt.UTC).replace(microsecond=0).isoformat()
    laws = {c: f.law for c, f in fits.fits.items()}
    stats = {c: f.stats for c, f in fits.fits.items()}
    runs = dict.fromkeys(laws, str(run_dir))
    dates = dict.fromkeys(laws, date)
    if out.exists():  # the channels identified before, not this time, stay as they were
        for c, rec in read_actuators(out).items():
            if c not in laws:
                laws[c], stats[c], runs[c], dates[c] = rec.law, rec.stats, rec.run, rec.date
    return write_actuators(out, laws, run=runs, date=dates, fits=stats)


def _report(fits: Any, written: Path, run_dir: str) -> dict[str, Any]:
    return {
        "actuators": str(written),
        "run_dir": run_dir,
        "channels": {
            c: {
                "residual_rms_deg": f.stats.residual_rms_deg,
                "hysteresis_deg": f.law.hysteresis_deg,
                "lag_s": f.law.lag_s,
                "camera_delay_s": f.stats.camera_delay_s,
                "sensitivity": fits.sensitivity(c),
                "range_deg": list(f.stats.range_deg),
                "frames": f.stats.samples,
                "outliers": f.stats.outliers,
            }
            for c, f in fits.fits.items()
        },
    }


def _print(report: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"identified laws → {report['actuators']}")
    for col in (
        "channel",
        "residual RMS (°)",
        "hysteresis (°)",
        "lag (s)",
        "camera delay (s)",
        "vs nominal",
        "θ range (°)",
        "frames",
        "outliers",
    ):
        table.add_column(col, justify="left" if col == "channel" else "right")
    for c, m in report["channels"].items():
        lo, hi = m["range_deg"]
        table.add_row(
            c,
            f"{m['residual_rms_deg']:.2f}",
            f"{m['hysteresis_deg']:.2f}",
            f"{m['lag_s']:.3f}",
            f"{m['camera_delay_s']:.3f}",
            f"{m['sensitivity']:.2f}×",
            f"{lo:.0f}..{hi:.0f}",
            str(m["frames"]),
            str(m["outliers"]),
        )
    console = Console()
    console.print(table)
    console.print(f"sweep: {report['run_dir']}")

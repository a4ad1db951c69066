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
from dataclasses import dataclass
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
            "with the camera and the online reconstruction, reconstruct the frames it dropped afterwards "
            "from the stored stream, fit each channel's law (a saturating curve with "
            "backlash hysteresis and a lag) to the measured pressures and the reconstructed angles (a channel "
            "with too few camera frames is swept once more at half the rate), print "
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
    p.add_argument(
        "--rate-kpa-s",
        type=float,
        default=100.0,
        metavar="R",
        help="the sweep's ramp rate (kPa/s, default 100; each channel's max_slew_kpa_s bounds it too): a "
        "camera that delivers few frames gets more of them per channel from a slower sweep",
    )
    p.add_argument("--camera", default=None, help="camera source (default: the rig file's [camera])")
    p.add_argument(
        "--calib", type=Path, default=None, help="calib.toml (default: the rig file's, else the sim's)"
    )
    p.add_argument("--json", action="store_true", help="print the fits as one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import hal  # lazy: CLI start-up time
    from actuation import ActuationError
    from actuation.sweep import ChannelLimits, plan_sweep
    from kinematics.names import CHANNELS

    config = hal.load_rig(args.rig)
    limits = {c.name: ChannelLimits(c.p_min_kpa, c.p_max_kpa, c.max_slew_kpa_s) for c in config.channels}
    wanted = CHANNELS if args.channels is None else [c.strip() for c in args.channels.split(",") if c.strip()]
    if not 0 < args.rate_kpa_s <= 1000:
        raise ActuationError(
            f"softhand identify: --rate-kpa-s {args.rate_kpa_s:g}: give a rate in (0, 1000] kPa/s"
        )
    # refused here, before anything connects
    plan = plan_sweep(limits, wanted, rate_kpa_s=args.rate_kpa_s, where=str(args.rig))
    first = _sweep_and_fit(args, plan, args.rate_kpa_s)
    if isinstance(first, int):
        return first
    rounds = [first]
    short = sorted(first.fits.short, key=CHANNELS.index)
    rate = args.rate_kpa_s * RETRY_FACTOR
    if short and rate >= MIN_RETRY_RATE_KPA_S:
        # too few camera frames in some channels' part of the sweep (a camera slower than the sweep is
        # fast): those channels once more, slower, rather than no law for them
        if not args.json:
            print(
                f"softhand identify: {', '.join(short)}: too few camera frames ({first.conditions}); "
                f"sweeping {'them' if len(short) > 1 else 'it'} again at {rate:g} kPa/s",
                file=sys.stderr,
            )
        again = _sweep_and_fit(args, plan_sweep(limits, short, rate_kpa_s=rate, where=str(args.rig)), rate)
        if isinstance(again, int):
            return again
        rounds.append(again)
    fits, runs = _combine(rounds)
    if fits.notes:
        raise ActuationError(
            "softhand identify: "
            + "; ".join(
                f"{c}: {note} ({runs[c]}: {_round_of(rounds, c).conditions})"
                for c, note in fits.notes.items()
            )
            + "; nothing written"
        )
    written = _write(args.out, fits, runs)
    report = _report(fits, written, rounds)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        _print(report)
    return 0


#: a channel with too few frames is swept once more, this much slower, down to this rate at the least
RETRY_FACTOR = 0.5
MIN_RETRY_RATE_KPA_S = 10.0


@dataclass
class _Round:
    """One sweep and its fit: the run folder, the frames table fitted, what it held of the frames dropped
    online, the fits and the conditions (the sweep's rate and the camera's frame rate)."""

    run_dir: Path
    frames: Path
    filled: dict[str, int]
    fits: Any
    conditions: str


def _sweep_and_fit(args: argparse.Namespace, plan: Any, rate: float) -> _Round | int:
    """Run ``plan`` and fit its channels; the exit code instead when the sweep did not complete."""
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
    run_dir = Path(summary["run_dir"])
    frames, filled = _fill(run_dir, quiet=args.json)
    fits = _fit(run_dir, plan, quiet=args.json, frames=frames)
    return _Round(run_dir, frames, filled, fits, _conditions(rate, summary))


def _round_of(rounds: list[_Round], channel: str) -> _Round:
    """The last round that swept ``channel``."""
    return next(r for r in reversed(rounds) if channel in r.fits.fits or channel in r.fits.notes)


def _combine(rounds: list[_Round]) -> tuple[Any, dict[str, Path]]:
    """Every channel's fit (or note) from the last round that swept it, and that round's run folder."""
    fits = rounds[0].fits
    runs = {c: rounds[0].run_dir for c in (*fits.fits, *fits.notes)}
    for r in rounds[1:]:
        done = {**{c: f for c, f in fits.fits.items() if c not in r.fits.notes}, **r.fits.fits}
        notes = {**{c: n for c, n in fits.notes.items() if c not in r.fits.fits}, **r.fits.notes}
        fits = _merge_fits(fits, done, notes, fits.short | r.fits.short)
        runs.update({c: r.run_dir for c in (*r.fits.fits, *r.fits.notes)})
    return fits, runs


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


def _fill(run_dir: Path, quiet: bool) -> tuple[Path, dict[str, int]]:
    """The frames table the fit reads and what it holds of the frames dropped online: ``identify/frames.csv``
    in the run folder, the run's frames.csv with the frames the online reconstruction dropped (it was busy)
    reconstructed now from the stored stream (batch.dropped), so that the fit has every frame the camera
    took, however loaded the machine was during the sweep; the run's frames.csv where there is no stream."""
    from batch.dropped import fill_dropped
    from batch.errors import BatchError
    from softhand.progress import frame_progress

    with frame_progress(quiet=quiet) as progress:
        task = progress.add_task("reconstructing the frames dropped during the sweep", total=None)
        try:
            done = fill_dropped(
                run_dir,
                run_dir / "identify" / "frames.csv",
                lambda n, total: progress.update(task, completed=n, total=total),
            )
        except BatchError as exc:
            if not quiet:
                print(
                    f"softhand identify: fitting the frames reconstructed online only: {exc}", file=sys.stderr
                )
            return run_dir / "frames.csv", {"dropped": -1, "reconstructed": 0, "with_pose": 0}
    return done.path, {
        "dropped": done.dropped,
        "reconstructed": done.reconstructed,
        "with_pose": done.with_pose,
    }


def _conditions(rate: float, summary: dict[str, Any]) -> str:
    """The sweep's rate and the camera's delivered frame rate, for an error about too few frames."""
    fps = (summary.get("camera") or {}).get("fps")
    camera = f"the camera delivered {fps:.1f} fps" if isinstance(fps, int | float) else "no camera figures"
    return f"the sweep ran at {rate:g} kPa/s, {camera}"


def _fit(run_dir: Path, plan: Any, quiet: bool, frames: Path) -> Any:
    from analysis.actuator_fit import fit_run
    from analysis.runfolder import read_run
    from softhand.progress import step_progress

    run = read_run(run_dir, frames)
    with step_progress() as progress:
        task = progress.add_task("fitting", total=len(plan.channels), visible=not quiet)
        fits = None
        for c in plan.channels:
            progress.update(task, description=f"fitting {c}")
            one = fit_run(run, [c], ranges_kpa=plan.span_kpa)
            fits = one if fits is None else _merge(fits, one)
            progress.advance(task)
    return fits


def _merge(a: Any, b: Any) -> Any:
    return _merge_fits(a, {**a.fits, **b.fits}, {**a.notes, **b.notes}, a.short | b.short)


def _merge_fits(a: Any, fits: dict, notes: dict, short: frozenset[str]) -> Any:
    """``a``'s nominal laws with these fits and notes; short: those of ``short`` still among the notes."""
    from analysis.actuator_fit import LawFits

    return LawFits(fits, notes, a.nominal, frozenset(notes) & short)


def _write(out: Path, fits: Any, run_dirs: dict[str, Path]) -> Path:
    from actuation import read_actuators, write_actuators

    date = dt.datetime.now(dt.UTC).replace(microsecond=0).isoformat()
    laws = {c: f.law for c, f in fits.fits.items()}
    stats = {c: f.stats for c, f in fits.fits.items()}
    runs = {c: str(run_dirs[c]) for c in laws}
    dates = dict.fromkeys(laws, date)
    if out.exists():  # the channels identified before, not this time, stay as they were
        for c, rec in read_actuators(out).items():
            if c not in laws:
                laws[c], stats[c], runs[c], dates[c] = rec.law, rec.stats, rec.run, rec.date
    return write_actuators(out, laws, run=runs, date=dates, fits=stats)


def _report(fits: Any, written: Path, rounds: list[_Round]) -> dict[str, Any]:
    """The ``--json`` object: the file written, the first sweep's run folder, frames table and frames
    dropped online (every sweep's in ``sweeps``), and per channel its fit and the sweep it came from."""
    first = rounds[0]
    return {
        "actuators": str(written),
        "run_dir": str(first.run_dir),
        "frames_table": str(first.frames),
        "frames_dropped_online": first.filled,
        "sweeps": [
            {
                "run_dir": str(r.run_dir),
                "conditions": r.conditions,
                "channels": sorted({*r.fits.fits, *r.fits.notes}),
                "frames_table": str(r.frames),
                "frames_dropped_online": r.filled,
            }
            for r in rounds
        ],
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
                "run_dir": str(_round_of(rounds, c).run_dir),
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
    for sweep in report["sweeps"]:
        console.print(f"sweep ({', '.join(sweep['channels'])}; {sweep['conditions']}): {sweep['run_dir']}")

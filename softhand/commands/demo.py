"""``softhand demo``: the main job on the simulated rig, end to end.

Starts ``softhand sim`` in its own process (Modbus TCP, camera over HTTP), runs the bidirectional grasp
(``examples/trials/bidirectional_grasp.toml``) with the camera's frames reconstructed online, records the
run folder, compares the online reconstruction with the simulator's ground truth, then analyses the run
(pressure–angle loops, contributions, correlation with a generated human grasp, efficacy) and prints where
the report is.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from softhand.commands.run import DEFAULT_RIG, ROOT, execute_trial, print_summary

DEFAULT_TRIAL = ROOT / "examples" / "trials" / "bidirectional_grasp.toml"


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "demo",
        help="the bidirectional grasp on the simulated rig, reconstructed online, recorded and analysed",
        description=(
            "Start the simulated rig in its own process, run the bidirectional grasp with online "
            "reconstruction from the simulated camera, record the run folder, report duration, samples, "
            "frames, reconstruction rate, bending-angle error against the simulator's ground truth and "
            "faults, then analyse the run (report.html)."
        ),
    )
    p.add_argument(
        "--trial", type=Path, default=DEFAULT_TRIAL, help="trial.toml (default: the bidirectional grasp)"
    )
    p.add_argument("--rig", type=Path, default=DEFAULT_RIG, help="rig.toml the simulator serves")
    p.add_argument(
        "--out", type=Path, default=Path("runs"), help="folder for the run folder (default ./runs)"
    )
    p.add_argument("--fps", type=float, default=30.0, help="camera frame rate (default 30)")
    p.add_argument("--rate", type=float, default=None, help="control-loop rate, Hz (default 100)")
    p.add_argument(
        "--config",
        type=Path,
        default=None,
        help="analysis config (TOML, docs/files/analysis.md) for the analysis and for the deflection "
        "error's θ threshold ([deflection] min_theta_deg); default: the built-in defaults",
    )
    p.add_argument("--no-analysis", action="store_true", help="skip the analysis report")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def demo_figures(summary: dict[str, Any]) -> dict[str, Any]:
    """The demo's headline figures from a run summary."""
    counts = summary.get("counts", {})
    gt = summary.get("ground_truth") or {}
    bending = gt.get("bending_error_deg") or {}
    deflection = gt.get("deflection_error_deg") or {}
    cam = summary.get("camera") or {}
    loop = summary.get("loop") or {}
    return {
        "run_dir": summary["run_dir"],
        "final_state": summary.get("final_state"),
        "duration_s": summary.get("duration_s"),
        "samples": counts.get("samples"),
        "frames": counts.get("frames"),
        "reconstructed": counts.get("reconstructed"),
        "reconstruction_rate": summary.get("reconstruction_rate"),
        # never reconstructed (the reconstruction was busy) vs reconstructed with no pose
        "dropped_frames": counts.get("dropped"),
        "failed_frames": counts.get("failed"),
        # of the frames the reconstruction took (the others were dropped, counted above)
        "reconstruction_rate_attempted": cam.get("success_rate"),
        "fps": cam.get("fps"),
        "frame_to_pose_latency_ms": cam.get("latency_ms"),
        "bending_error_deg": {
            "median": bending.get("median"),
            "p95": bending.get("p95"),
            "n": bending.get("n"),
        },
        # φ only where the finger bends enough for it to be defined (deflection_min_theta_deg)
        "deflection_error_deg": {
            "median": deflection.get("median"),
            "p95": deflection.get("p95"),
            "n": deflection.get("n"),
            "min_theta_deg": gt.get("deflection_min_theta_deg"),
        },
        "frames_compared": gt.get("frames_compared"),
        "control_loop": {
            "rate_hz": summary.get("rate_hz"),
            "within_1ms": loop.get("within_1ms"),
            "lateness_p99_ms": loop.get("lateness_p99_ms"),
        },
        "faults": summary.get("faults", []),
    }


def analyse(run_dir: Path, config: Any = None, plots: bool = True) -> dict[str, Any]:
    """Analyse the run with a generated human grasp over the run's own stages; returns where the report is.
    ``plots``: draw the report's figures (False: the same tables and report, without them)."""
    # lazy: only this command loads these, so `softhand --help` and the others start fast
    from analysis.human import generate_human_grasp
    from analysis.pipeline import STEPS, analyze_run
    from analysis.runfolder import read_run
    from softhand.progress import named_steps

    run = read_run(run_dir)
    human = generate_human_grasp(stages=run.stages(), fps=30.0, seed=0)
    with named_steps(STEPS) as on_step:  # a bar on a terminal only (stderr)
        result = analyze_run(run_dir, human=human, config=config, on_step=on_step, plots=plots)
    return {
        "report_html": str(result.report_html),
        "report_md": str(result.report_md),
        "out_dir": str(result.out_dir),
    }


def run(args: argparse.Namespace) -> int:
    from analysis.config import load_config  # lazy: CLI start-up time

    config = load_config(args.config)  # a bad config is refused before the rig starts
    summary = execute_trial(
        args.trial,
        args.rig,
        sim=True,
        out=args.out,
        vision=True,
        rate_hz=args.rate,
        fps=args.fps,
        progress=not args.json,
        interactive=False,
        phi_min_theta_deg=config.deflection.min_theta_deg,
    )
    figures = demo_figures(summary)
    if not args.no_analysis and summary.get("counts", {}).get("frames"):
        try:
            figures["analysis"] = analyse(Path(summary["run_dir"]), config)
        except Exception as exc:  # the analysis errors carry exit codes; the run itself is still good
            if getattr(exc, "exit_code", None) is None:
                raise
            figures["analysis"] = {"error": str(exc)}
    if args.json:
        print(json.dumps(figures, indent=2))
    else:
        print_summary(summary)
        print_next_steps(summary["run_dir"], figures.get("analysis"))
    return 0 if summary.get("final_state") == "done" else 3


def print_next_steps(run_dir: str, analysis: dict[str, Any] | None) -> None:
    """Where the report is, what its human comparison rests on, and the commands to look at the run."""
    if analysis and analysis.get("report_html"):
        print(f"analysis report: {analysis['report_html']}")
        print(
            "  its human-hand comparison uses a generated human grasp (synthetic keypoints over the "
            "trial's stages, not a measured hand): give your own with `softhand analyze RUN --human FILE`"
        )
    elif analysis:
        print(f"analysis: not written ({analysis.get('error')})")
    print("next:")
    print(f"  softhand replay {run_dir}          # the recording in the rerun viewer")
    print(f"  softhand replay {run_dir} --web    # the same in a browser (no display needed)")
    if analysis and analysis.get("report_html"):
        print(f"  open {analysis['report_html']} in a browser   # plots and figures, self-contained")

"""``softhand analyze RUN [--human FILE] [--config FILE] [--out DIR]``: the paper's evaluation of one run."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "analyze",
        help="analyse a run folder: pressure–angle loops, contributions, human correlation, efficacy, report",
        description=(
            "Analyse a run folder written by the controller (frames.csv, events.csv, summary.json, "
            "trial.rrd) and "
            "write report.md, report.html, metrics.json and PNG plots; the analysis series go to "
            "RUN/analysis.rrd (DIR/analysis.rrd with --out, leaving the run folder as it is) "
            "under the run's recording id, so `rerun RUN/trial.rrd RUN/analysis.rrd` shows them together. "
            "A run cut off by a crash is said first, and its trial.rrd repaired (kept as trial.rrd.partial)."
        ),
    )
    p.add_argument("run", type=Path, metavar="RUN", help="the run folder")
    p.add_argument(
        "--human", type=Path, metavar="FILE", help="human 21-keypoint sequence (.csv, .json or .npy)"
    )
    p.add_argument(
        "--generate-human",
        action="store_true",
        help="generate a plausible human grasp following the run's stage marks, save it as "
        "RUN/human_generated.csv and compare with it (for demos; not with --human)",
    )
    p.add_argument(
        "--config", type=Path, metavar="FILE", help="analysis config TOML (default: built-in defaults)"
    )
    p.add_argument("--out", type=Path, metavar="DIR", help="report folder (default: RUN/analysis)")
    p.add_argument("--no-rerun", action="store_true", help="do not write analysis.rrd")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # lazy: only this command loads these, so `softhand --help` and the others start fast
    from analysis.errors import AnalysisError
    from analysis.human import generate_human_for_run, save_human
    from analysis.pipeline import STEPS, analyze_run
    from analysis.recovery import check_run_folder
    from softhand.progress import named_steps

    # a run cut off by a crash is said first, and its recording repaired (not with --out, which leaves
    # the run folder as it is)
    for line in check_run_folder(args.run, repair=args.out is None):
        print(f"note: {line}")
    human = args.human
    if args.generate_human:
        if human is not None:
            raise AnalysisError("give either --human FILE or --generate-human, not both")
        human = save_human(generate_human_for_run(args.run), Path(args.run) / "human_generated.csv")
        print(f"generated human grasp: {human}")
    rerun = not args.no_rerun
    with named_steps(STEPS if rerun else STEPS[:-1]) as on_step:  # a bar on a terminal only (stderr)
        result = analyze_run(
            args.run, human=human, config=args.config, out_dir=args.out, rerun=rerun, on_step=on_step
        )
    m = result.metrics
    r = m["run"]
    print(
        f"analysed {r['frames']} frames of {args.run}: {r['frames_reconstructed']} reconstructed, "
        f"{r['frames_dropped']} dropped (reconstruction busy), {r['frames_failed']} failed (no pose)"
    )
    eff = m["efficacy"]["robot"]["Q"]
    if eff["max"] is not None:
        print(f"efficacy Q: max {eff['max']:.3f}, final {eff['final']:.3f}")
    print(f"report: {result.report_html}")
    print(f"        {result.report_md}")
    print(f"metrics: {result.out_dir / 'metrics.json'}")
    if "rrd" in result.files:
        print(f"rerun: {result.files['rrd']} (view with the run's trial.rrd)")
    return 0

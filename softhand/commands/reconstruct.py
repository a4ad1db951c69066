"""``softhand reconstruct SOURCE...``: run folders, videos and image folders reconstructed (again), in chunks,
serially or on Dask (docs/reconstruct.md)."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from batch.engine import BatchOptions, check_output, run_batch
from batch.errors import BatchError
from batch.frames import check_sizes
from batch.inputs import resolve_inputs
from evaluation.vision_eval import RECONSTRUCTED
from softhand.progress import frame_progress

#: exit code when every frame was processed but some could not be read (corrupt, truncated, no calibration)
SOME_UNREADABLE = 4


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "reconstruct",
        help="reconstruct run folders, videos or image folders (again), in parallel",
        description=(
            "Reconstruct every frame of each SOURCE (a run folder with its stored camera stream, a video file "
            "or a folder of images) and write frames.csv (docs/run-folder.md) and trial.rrd (rerun) into --out "
            "(one SOURCE) or --out/NAME (several). The frames are cut into chunks that run on a Dask cluster "
            "(a local one by default); a batch started again reuses the chunks already finished. "
            + RECONSTRUCTED
        ),
    )
    p.add_argument("sources", nargs="+", metavar="SOURCE", help="run folder, video file or folder of images")
    p.add_argument(
        "--calib", type=Path, default=None, help="calib.toml (default: a run folder's own camera/calib.toml)"
    )
    p.add_argument("--detector", choices=("colour", "learned"), default=None, help="default: the calib's")
    p.add_argument(
        "--out", type=Path, default=Path("reconstruction"), help="output folder (./reconstruction)"
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local Dask worker processes (default: one per core; 0: serially in this process)",
    )
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="an existing Dask scheduler instead")
    p.add_argument("--chunk-frames", type=int, default=100, help="frames per chunk (default 100)")
    p.add_argument(
        "--fresh",
        "--force",
        action="store_true",
        help="redo every chunk instead of resuming (and write over another batch's output)",
    )
    p.add_argument("--fps", type=float, default=30.0, help="frame rate for time_s of images (default 30)")
    p.add_argument(
        "--image-every", type=int, default=1, help="log every n-th frame's image to rerun (0: none)"
    )
    p.add_argument("--no-recording", action="store_true", help="frames.csv only, no trial.rrd")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_reconstruct)


def _reconstruct(args: argparse.Namespace) -> int:
    try:
        check_output(args.out, args.fresh)
        _check_calib(args.calib)
        inputs = resolve_inputs([Path(s) for s in args.sources], args.calib)
        check_sizes(inputs)
        total = sum(i.frames for i in inputs)
        workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
        if args.scheduler is None and total <= args.chunk_frames:
            workers = 0  # one chunk: a cluster would only add its start-up
        opts = BatchOptions(
            args.out,
            workers=max(0, workers),
            scheduler=args.scheduler,
            chunk_frames=args.chunk_frames,
            detector=args.detector,
            image_every=args.image_every,
            rrd=not args.no_recording,
            fps=args.fps,
            fresh=args.fresh,
        )
        with frame_progress(quiet=args.quiet or args.json) as progress:
            task = progress.add_task("reconstruct", total=total)

            def show(frames: int, chunks: int, n_chunks: int) -> None:
                progress.update(task, completed=frames, description=f"reconstruct {chunks}/{n_chunks} chunks")

            report = run_batch(inputs, opts, show)
    except BatchError as exc:
        print(f"softhand: error: {exc}", file=sys.stderr)
        return 2
    _print(report, args)
    if report.frames == 0:
        return 1
    return SOME_UNREADABLE if report.unreadable else 0


def _check_calib(calib: Path | None) -> None:
    """A ``--calib`` that is no calibration (a rig file, a typo) is refused before any work: it would fail
    every frame of every source. A run folder's own calibration is not checked here: a broken one costs that
    run alone, whose rows say why."""
    if calib is None:
        return
    from vision.calib import load_calib  # lazy: CLI start-up time
    from vision.errors import VisionError

    try:
        load_calib(calib)
    except VisionError as exc:
        raise BatchError(f"--calib: {exc}") from None


def _print(report, args: argparse.Namespace) -> None:
    for o in report.outputs.values():
        if o["unreadable"]:  # skipped, each with its row saying why: one bad frame does not cost a whole take
            what = "images" if o["kind"] == "images" else "frames"
            print(
                f"softhand: warning: {o['unreadable']} of {o['frames']} {what} could not be read and were "
                f"skipped (their rows in {o['frames_csv']} say why; first: {o['first_unreadable']})",
                file=sys.stderr,
            )
    if args.json:
        print(json.dumps(report.as_dict(), indent=2))
        return
    for key, o in report.outputs.items():
        rate = o["reconstructed"] / o["frames"] if o["frames"] else 0.0
        where = o["frames_csv"] + (f", {o['recording']}" if o["recording"] else "")
        bad = f", {o['unreadable']} unreadable" if o["unreadable"] else ""
        print(
            f"{key}: {o['frames']} frames, {o['reconstructed']} reconstructed ({100 * rate:.1f} %){bad}: {where}"
        )
    fps = report.frames / report.seconds if report.seconds > 0 else 0.0
    reused = f", {report.chunks_reused} reused" if report.chunks_reused else ""
    print(
        f"{report.chunks} chunks{reused} in {report.seconds:.1f} s ({fps:.1f} frames/s, "
        f"{max(1, len(report.workers_seen))} worker process(es)); manifest: {args.out / 'manifest.json'}"
    )

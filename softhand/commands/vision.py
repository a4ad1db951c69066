"""``softhand reconstruct`` (the paper's offline workflow) and ``softhand eval-vision`` (measured accuracy)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from evaluation.ball_rates import ball_rate_lines
from evaluation.vision_eval import RECONSTRUCTED, evaluate
from kinematics import HandModel
from softhand.progress import frame_progress
from vision.calib import load_calib
from vision.frame_record import frame_row, frames_table
from vision.learned.select import detector_from_calib
from vision.reconstruct import Reconstructor
from vision.store import load_workspace


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "reconstruct",
        help="reconstruct the hand's pose from a video file or a folder of images",
        description=(
            "Reconstruct every frame of SOURCE (a video file or a folder of images) with the rig's "
            "calibration; write frames.csv (docs/run-folder.md) and trial.rrd (rerun) into --out. "
            + RECONSTRUCTED
        ),
    )
    p.add_argument("source", help="video file or folder of images")
    p.add_argument("--calib", required=True, type=Path, help="the rig's calib.toml")
    p.add_argument(
        "--out", type=Path, default=Path("reconstruction"), help="output folder (default ./reconstruction)"
    )
    p.add_argument(
        "--fps", type=float, default=None, help="frame rate for time_s (default: the video's, else 30)"
    )
    p.add_argument(
        "--image-every", type=int, default=1, help="log every n-th frame's image to rerun (0: none)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_reconstruct)

    e = subparsers.add_parser(
        "eval-vision",
        help="render random reachable poses, reconstruct them and report the accuracy",
        description=(
            "Render N random reachable poses (HandModel.random_config) with the simulated rig's renderer "
            "(default realism: sensor noise, slight blur, lighting variation), reconstruct each and compare "
            "with the truth. " + RECONSTRUCTED
        ),
    )
    e.add_argument("--frames", type=int, default=200, help="number of poses (default 200)")
    e.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    e.add_argument("--occlusion", action="store_true", help="a bottle in the grasp occludes the hand")
    e.add_argument(
        "--noise", action="store_true", help="a murky tank: strong noise, blur, turbidity, bubbles"
    )
    e.add_argument("--calib", type=Path, default=None, help="calibration to render and reconstruct with")
    e.add_argument(
        "--detector",
        default="colour",
        choices=["colour", "learned"],
        help="detector (default colour); learned (ONNX models) is printed beside colour on the same frames",
    )
    e.add_argument(
        "--hard",
        action="store_true",
        help="hard conditions: a bottle occluding every frame in a turbid, badly lit tank with colour casts "
        "and bubbles (evaluation.conditions)",
    )
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.set_defaults(func=_eval)


# -- reconstruct ----------------------------------------------------------------------------------


def _reconstruct(args: argparse.Namespace) -> int:
    # here, not at the top: every softhand command would load rerun (2.7 s measured, -X importtime) and
    # the camera sources (0.1 s) at start-up for this one command's sake
    from hal.camera import CameraEnded, open_source
    from vision.rerun_log import FrameLogger, open_recording

    calib = load_calib(args.calib)
    source = Path(args.source)
    if not source.exists():
        print(f"softhand: error: {source}: no such video file or folder", file=sys.stderr)
        return 2
    src = open_source(source)
    model = HandModel()
    database, _, _ = load_workspace(model)
    recon = Reconstructor(calib, model, database, detector=detector_from_calib(calib))
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    fps = args.fps or getattr(src, "fps", None) or 30.0
    rec = open_recording(out / "trial.rrd", calib=calib)
    logger = FrameLogger(rec, calib, model, image_every=args.image_every)
    n = n_ok = 0
    with (
        frame_progress(quiet=args.quiet) as progress,
        (out / "frames.csv").open("w", newline="", encoding="utf-8") as fh,
    ):
        task = progress.add_task("reconstruct", total=src.length)  # None: a length the source cannot tell
        writer = frames_table(fh)
        try:
            while True:
                try:
                    frame = src.read()
                except CameraEnded:
                    break
                record = recon.reconstruct(frame.image, frame.index)
                if frame.problem:
                    record.failure = frame.problem
                record.time_s = frame.index / fps
                writer.writerow(frame_row(record))
                logger.log(record, frame.image)
                n += 1
                n_ok += int(record.ok)
                progress.advance(task)
        finally:
            src.close()
            rec.flush()
            rec.disconnect()
    rate = n_ok / n if n else 0.0
    print(f"{n} frames, {n_ok} reconstructed ({100 * rate:.1f} %): {out / 'frames.csv'}, {out / 'trial.rrd'}")
    return 0 if n else 1


# -- eval-vision ----------------------------------------------------------------------------------


def _fmt(s: dict[str, Any], unit: str) -> str:
    if s["median"] is None:
        return "n/a"
    return f"median {s['median']:.2f} {unit}, p95 {s['p95']:.2f} {unit}"


def _eval(args: argparse.Namespace) -> int:
    if args.frames <= 0:
        print("softhand: error: --frames must be positive", file=sys.stderr)
        return 2
    detectors = [args.detector] + (["colour"] if args.detector != "colour" else [])
    reports = {}
    # progress on a terminal only (stderr): --json output and logs stay clean
    with frame_progress() as progress:
        for name in detectors:
            task = progress.add_task(f"{name} detector", total=args.frames)
            reports[name] = evaluate(
                args.frames,
                args.seed,
                args.occlusion,
                args.noise,
                args.calib,
                name,
                args.hard,
                on_frame=lambda _k, task=task: progress.advance(task),
            )
    report = reports[args.detector]
    if args.detector != "colour":  # the colour detector on the same frames, for comparison
        report["baseline"] = reports["colour"]
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    flags = (("hard", args.hard), ("occlusion", args.occlusion and not args.hard), ("noise", args.noise))
    cond = ", ".join([c for c, on in flags if on]) or "clean"
    if "baseline" in report:
        _side_by_side(report["baseline"], report, cond)
        return 0
    print(
        f"eval-vision: {report['frames']} frames ({cond}), seed {report['seed']}, {report['seconds']:.1f} s"
    )
    print(f"  reconstruction rate  {100 * report['reconstruction_rate']:.1f} %")
    print(f"  bending angle θ      {_fmt(report['bending_error_deg'], '°')}")
    out = report["bending_outliers"]
    print(
        f"  ok fingers off > 5°  {out['count']} ({100 * (out['share'] or 0.0):.2f} % of the fingers reconstructed)"
    )
    print(f"  deflection angle φ   {_fmt(report['deflection_error_deg'], '°')}")
    print(f"  palm angles          {_fmt(report['palm_error_deg'], '°')}")
    print(f"  fingertip            {_fmt(report['tip_error_mm'], 'mm')}")
    print(f"  thumb slope α        {_fmt(report['thumb_slope_error_deg'], '°')}")
    print("\n".join(ball_rate_lines(report["ball_detection_by_visible_share"])))
    for f, s in report["per_finger"].items():
        print(
            f"  {f}: ok {100 * s['ok_rate']:.1f} %, θ {_fmt(s['bending_error_deg'], '°')}, tip {_fmt(s['tip_error_mm'], 'mm')}"
        )
    if report["failures"]:
        print("  failures: " + "; ".join(f"{v}× {k}" for k, v in list(report["failures"].items())[:5]))
    t = report["timings_ms"]
    print("  time per frame: " + ", ".join(f"{k.removesuffix('_ms')} {v:.1f} ms" for k, v in t.items()))
    return 0


def _side_by_side(a: dict[str, Any], b: dict[str, Any], cond: str) -> None:
    """Two reports of the same frames in two columns (a: the colour detector, b: the other one)."""
    w = 34
    print(
        f"eval-vision: {b['frames']} frames ({cond}), seed {b['seed']}, {a['seconds'] + b['seconds']:.1f} s"
    )
    print(f"  {'':22}{a['detector']:<{w}}{b['detector']}")

    def row(label: str, fa: str, fb: str) -> None:
        print(f"  {label:22}{fa:<{w}}{fb}")

    row(
        "reconstruction rate",
        f"{100 * a['reconstruction_rate']:.1f} %",
        f"{100 * b['reconstruction_rate']:.1f} %",
    )
    for key, label, unit in (
        ("bending_error_deg", "bending angle θ", "°"),
        ("deflection_error_deg", "deflection angle φ", "°"),
        ("palm_error_deg", "palm angles", "°"),
        ("tip_error_mm", "fingertip", "mm"),
        ("thumb_slope_error_deg", "thumb slope α", "°"),
    ):
        row(label, _fmt(a[key], unit), _fmt(b[key], unit))
    for f in a["per_finger"]:
        sa, sb = a["per_finger"][f], b["per_finger"][f]
        row(
            f"{f} ok, θ median",
            f"{100 * sa['ok_rate']:.1f} %, {_fmt(sa['bending_error_deg'], '°').split(',')[0]}",
            f"{100 * sb['ok_rate']:.1f} %, {_fmt(sb['bending_error_deg'], '°').split(',')[0]}",
        )
    for r in (a, b):
        print(f"  {r['detector']}:" + "\n".join(ball_rate_lines(r["ball_detection_by_visible_share"]))[1:])
    iou = b.get("segmentation_iou")
    if iou:
        vals = ", ".join(f"{k} {v:.3f}" if v is not None else f"{k} n/a" for k, v in iou.items())
        print(f"  finger-mask IoU ({b['detector']}, full resolution, held-out frames): {vals}")
    for r in (a, b):
        if r["failures"]:
            top = "; ".join(f"{v}× {k}" for k, v in list(r["failures"].items())[:3])
            print(f"  {r['detector']} failures: {top}")
        t = r["timings_ms"]
        print(
            f"  {r['detector']} time per frame: "
            + ", ".join(f"{k.removesuffix('_ms')} {v:.1f} ms" for k, v in t.items())
        )

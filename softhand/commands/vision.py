"""``softhand reconstruct`` (the paper's offline workflow) and ``softhand eval-vision`` (measured accuracy)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from evaluation.definitions import RECONSTRUCTED
from softhand.progress import frame_progress
from vision.calib import load_calib, ortho_calib_path


def register(subparsers: argparse._SubParsersAction) -> None:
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
    e.add_argument(
        "--camera",
        default="pinhole",
        choices=["pinhole", "ortho"],
        help="the simulated rig's camera model to render and reconstruct with (default pinhole: its true "
        "optics, examples/calib/sim_pinhole.toml; the orthographic model, examples/calib/sim.toml, "
        "reconstructs the same frames beside it); ortho: the paper's orthographic calibration alone",
    )
    e.add_argument(
        "--calib",
        type=Path,
        default=None,
        help="calibration to render and reconstruct with, instead of the rig's of --camera",
    )
    e.add_argument(
        "--detector",
        default="colour",
        choices=["colour", "learned"],
        help="detector (default colour); learned (ONNX models) is printed beside colour on the same frames",
    )
    e.add_argument(
        "--hard",
        action="store_true",
        help="hard conditions: a bottle occluding every frame in a turbid, badly lit tank (lighting ±30 %% "
        "per mirror, colour casts, twice the bubbles, more blur and noise)",
    )
    e.add_argument(
        "--refraction",
        action="store_true",
        help="film through a flat tank wall (Snell's law; water behind a wall 150 mm in front of the "
        "camera): the frames are reconstructed with the pinhole calibration `softhand calibrate` fits "
        "through the wall from 60 board frames, and with the plain one (the wall ignored) beside it; "
        "pinhole calibrations only",
    )
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.set_defaults(func=_eval)


# -- eval-vision ----------------------------------------------------------------------------------


def _fmt(s: dict[str, Any], unit: str) -> str:
    if s["median"] is None:
        return "n/a"
    return f"median {s['median']:.2f} {unit}, p95 {s['p95']:.2f} {unit}"


def _eval(args: argparse.Namespace) -> int:
    # lazy: the evaluation loads the renderer and the whole reconstruction; the parser (`softhand --help`,
    # the completion scripts) must not
    from evaluation.vision_eval import camera_calib_path, evaluate

    if args.frames <= 0:
        print("softhand: error: --frames must be positive", file=sys.stderr)
        return 2
    detectors = [args.detector] + (["colour"] if args.detector != "colour" else [])
    calib_path = args.calib or camera_calib_path(args.camera)
    # pinhole frames of the simulated rig are reconstructed through the orthographic model too: the baseline
    if args.refraction and load_calib(calib_path).models != {"pinhole"}:
        print(
            f"softhand: error: --refraction needs a pinhole calibration; {calib_path} is not", file=sys.stderr
        )
        return 2
    also = _also(args)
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
                calib_path,
                name,
                args.hard,
                on_frame=lambda _k, task=task: progress.advance(task),
                also=also,
                refraction=args.refraction,
            )
    report = reports[args.detector]
    if args.detector != "colour":  # the colour detector on the same frames, for comparison
        report["baseline"] = reports["colour"]
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    flags = (("hard", args.hard), ("occlusion", args.occlusion and not args.hard), ("noise", args.noise))
    cond = ", ".join([c for c, on in flags if on]) or "clean"
    columns = _columns(reports, args.detector, args.calib is None and args.camera)
    seconds = sum(r["seconds"] for r in reports.values())
    print(f"eval-vision: {report['frames']} frames ({cond}), seed {report['seed']}, {seconds:.1f} s")
    print(f"  frames drawn through {calib_path}" + (" behind a flat tank wall" if args.refraction else ""))
    if "wall" in report:
        print(_wall_line(report["wall"]))
    if len(columns) > 1:
        _side_by_side(columns)
        return 0
    _single(report)
    return 0


def _also(args: argparse.Namespace) -> dict[str, Path] | None:
    """The calibrations that reconstruct the same frames beside the one they are drawn through: pinhole frames
    of the simulated rig through the orthographic model too (the baseline; not behind a wall, where the
    plain pinhole calibration is the one beside)."""
    if args.calib is None and args.camera == "pinhole" and not args.refraction:
        return {"orthographic model": ortho_calib_path()}
    return None


def _wall_line(fig: dict[str, Any]) -> str:
    """The calibration through the wall in one line: the wall, the frames, the reprojection, the camera."""
    w, rms = fig, [v["rms"] for v in fig["reprojection_px"].values()]
    return (
        f"  wall {w['distance_mm']:g} mm in front of the camera (tilt {w['tilt_deg']:g}°, index {w['index']:g}); "
        f"calibrated through it from {fig['board_frames']} board frames: reprojection RMS "
        f"{min(rms):.2f}–{max(rms):.2f} px per view, fx {fig['camera']['fx']:.0f} px"
    )


def _columns(reports: dict[str, dict[str, Any]], primary: str, camera: str | bool) -> list[tuple[str, dict]]:
    """(heading, report) of each column: per detector (colour first), its model, then the other model."""
    out = []
    for name in sorted(reports, key=lambda n: n != "colour"):
        r = reports[name]
        model = f"{camera} model" if camera else "this calib"
        if "wall" in r:
            model += ", calibrated through the wall"
        out.append((f"{name}, {model}", r))
        for label, other in r.get("also", {}).items():
            out.append((f"{name}, {label.removesuffix(' model')}", other))
    return out


def _single(report: dict[str, Any]) -> None:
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
    from evaluation.ball_rates import ball_rate_lines  # the evaluation loads only when it runs

    print("\n".join(ball_rate_lines(report["ball_detection_by_visible_share"])))
    for f, s in report["per_finger"].items():
        print(
            f"  {f}: ok {100 * s['ok_rate']:.1f} %, θ {_fmt(s['bending_error_deg'], '°')}, tip {_fmt(s['tip_error_mm'], 'mm')}"
        )
    if report["failures"]:
        print("  failures: " + "; ".join(f"{v}× {k}" for k, v in list(report["failures"].items())[:5]))
    t = report["timings_ms"]
    print("  time per frame: " + ", ".join(f"{k.removesuffix('_ms')} {v:.1f} ms" for k, v in t.items()))


def _side_by_side(columns: list[tuple[str, dict[str, Any]]]) -> None:
    """Reports of the same frames in columns (detectors, camera models), headed by ``columns``' names."""
    w = max(34, 2 + max(len(h) for h, _ in columns))

    def row(label: str, cells: list[str]) -> None:
        print(f"  {label:22}" + "".join(f"{c:<{w}}" for c in cells).rstrip())

    rs = [r for _, r in columns]
    row("", [h for h, _ in columns])
    row("reconstruction rate", [f"{100 * r['reconstruction_rate']:.1f} %" for r in rs])
    for key, label, unit in (
        ("bending_error_deg", "bending angle θ", "°"),
        ("deflection_error_deg", "deflection angle φ", "°"),
        ("palm_error_deg", "palm angles", "°"),
        ("tip_error_mm", "fingertip", "mm"),
        ("thumb_slope_error_deg", "thumb slope α", "°"),
    ):
        row(label, [_fmt(r[key], unit) for r in rs])
    row("ok fingers off > 5°", [str(r["bending_outliers"]["count"]) for r in rs])
    for f in rs[0]["per_finger"]:
        cells = []
        for r in rs:
            s = r["per_finger"][f]
            cells.append(f"{100 * s['ok_rate']:.1f} %, {_fmt(s['bending_error_deg'], '°').split(',')[0]}")
        row(f"{f} ok, θ median", cells)
    from evaluation.ball_rates import ball_rate_lines  # the evaluation loads only when it runs

    for head, r in columns:
        rates = r.get("ball_detection_by_visible_share")  # the columns of the calibration drawn through
        if rates:
            print(f"  {head}:" + "\n".join(ball_rate_lines(rates))[1:])
    for head, r in columns:
        iou = r.get("segmentation_iou")
        if iou:
            vals = ", ".join(f"{k} {v:.3f}" if v is not None else f"{k} n/a" for k, v in iou.items())
            print(f"  finger-mask IoU ({head}, full resolution, held-out frames): {vals}")
    for head, r in columns:
        if r["failures"]:
            top = "; ".join(f"{v}× {k}" for k, v in list(r["failures"].items())[:3])
            print(f"  {head} failures: {top}")
        t = r["timings_ms"]
        print(
            f"  {head} time per frame: "
            + ", ".join(f"{k.removesuffix('_ms')} {v:.1f} ms" for k, v in t.items())
        )

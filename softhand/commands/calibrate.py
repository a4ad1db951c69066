"""``softhand calibrate``: the rig's pinhole calibration from ChArUco board frames filmed through the
mirrors (docs/calibrate.md), and ``softhand calibrate board``: the printable board."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from vision.calib import load_calib
from vision.calibrate.errors import CalibrateError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "calibrate",
        help="calibrate the rig's camera and mirror views from ChArUco board frames",
        description=(
            "Find the ChArUco board (softhand calibrate board) in every view of FRAMES (image files or "
            "folders of them), then fit the camera's intrinsics and distortion, every view's virtual camera "
            "and every frame's board pose in one bundle adjustment; with --hand-rest, register the hand "
            "frame from a frame of the hand at rest. Writes --out (calib.toml, pinhole views) and its report "
            "(--out with .report.json). `softhand calibrate board` writes the printable board instead."
        ),
        epilog=(
            "examples:\n"
            "  softhand calibrate board --out board.png\n"
            "  softhand calibrate frames/ --views-from rough.toml --hand-rest rest.png --out calib.toml"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("frames", nargs="+", help="board frames: image files or folders of images; or `board`")
    p.add_argument(
        "--views-from",
        type=Path,
        help="a calib.toml whose views' regions and flips (and camera, if pinhole: the starting guess) are used",
    )
    p.add_argument("--out", type=Path, help="output (default calib.toml; board.png for `board`)")
    p.add_argument("--hand-rest", type=Path, help="a frame of the hand at rest: registers the hand frame")
    p.add_argument(
        "--no-prior", action="store_true", help="ignore --views-from's [camera]: guess it from the board"
    )
    p.add_argument("--px-per-mm", type=float, default=12.0, help="`board`: print resolution (default 12)")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    if args.frames == ["board"]:
        return _board(args.out or Path("board.png"), args.px_per_mm)
    if args.views_from is None:
        print(
            "softhand: error: calibrate: --views-from CALIB is required (the views' regions)", file=sys.stderr
        )
        return 2
    return _calibrate(args)


def _board(out: Path, px_per_mm: float) -> int:
    from vision.charuco import MARGIN_MM, BoardSpec, board_texture

    if px_per_mm <= 0:
        raise CalibrateError(f"--px-per-mm {px_per_mm}: must be positive")
    spec = BoardSpec()
    image = board_texture(spec.board(), px_per_mm, MARGIN_MM)[0]
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), image):
        raise CalibrateError(f"{out}: cannot write the image (use a .png file name in a writable folder)")
    width, height = spec.size_mm
    desc = {
        "image": out.name,
        "squares": list(spec.squares),
        "square_mm": spec.square_mm,
        "marker_mm": spec.marker_mm,
        "dictionary": _dictionary_name(spec.dictionary),
        "margin_mm": MARGIN_MM,
        "px_per_mm": px_per_mm,
        "printed_size_mm": [width + 2 * MARGIN_MM, height + 2 * MARGIN_MM],
    }
    side = out.with_suffix(".json")
    side.write_text(json.dumps(desc, indent=2) + "\n", encoding="utf-8")
    print(
        f"board: {spec.squares[0]}×{spec.squares[1]} squares of {spec.square_mm:g} mm, {spec.marker_mm:g} mm "
        f"markers ({desc['dictionary']}); print {out} at {px_per_mm:g} px/mm "
        f"({desc['printed_size_mm'][0]:g} × {desc['printed_size_mm'][1]:g} mm, scale 100 %); "
        f"description {side}"
    )
    return 0


def _dictionary_name(value: int) -> str:
    names = [n for n in dir(cv2.aruco) if n.startswith("DICT_") and getattr(cv2.aruco, n) == value]
    return names[0] if names else str(value)


def _image_files(items: list[str]) -> list[Path]:
    files: list[Path] = []
    for item in items:
        p = Path(item)
        if p.is_dir():
            files += sorted(f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
        elif p.is_file():
            files.append(p)
        else:
            raise CalibrateError(f"{p}: no such image file or folder")
    if not files:
        raise CalibrateError(f"{', '.join(items)}: no images ({', '.join(IMAGE_SUFFIXES)}) found")
    return files


def _read(path: Path, size: tuple[int, int]) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise CalibrateError(f"{path}: not an image OpenCV can read")
    if (image.shape[1], image.shape[0]) != size:
        raise CalibrateError(
            f"{path}: image is {image.shape[1]}×{image.shape[0]}, the calibration's frame is {size[0]}×{size[1]}"
        )
    return image


def _frames(files: list[Path], size: tuple[int, int]) -> Iterator[tuple[int, np.ndarray]]:
    for i, f in enumerate(files):
        yield i, _read(f, size)


def _calibrate(args: argparse.Namespace) -> int:
    from vision.calibrate.fit import fit_rig, observe, register_hand
    from vision.calibrate.toml_out import calib_toml
    from vision.charuco import default_board

    t0, cpu0 = time.perf_counter(), time.process_time()
    base = load_calib(args.views_from)
    size = (base.width, base.height)
    files = _image_files(args.frames)
    rest = _read(args.hand_rest, size) if args.hand_rest else None  # bad input refused before the work
    board = default_board()
    observations, n = observe(_frames(files, size), base, board)
    t_detect = time.perf_counter() - t0
    fit = fit_rig(observations, n, base, board, use_prior=not args.no_prior)
    if rest is not None:
        fit = register_hand(fit, base, rest)
    fit.seconds = {
        "detect": t_detect,
        **fit.seconds,
        "total": time.perf_counter() - t0,
        "cpu": time.process_time() - cpu0,  # this process's CPU time: what a busy machine does not stretch
    }
    out: Path = args.out or Path("calib.toml")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(calib_toml(base, fit.camera, fit.poses, _header(fit, args)), encoding="utf-8")
    report = _report(fit, files)
    report_path = out.with_suffix(".report.json")
    report_path.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    _print(fit, report, out, report_path)
    return 0


def _header(fit, args: argparse.Namespace) -> list[str]:
    lines = [
        "Calibration of the rig as one pinhole camera seen through mirrors, by `softhand calibrate`",
        f"from {fit.frames_used} board frames (views from {args.views_from}); format: docs/files/calib.md.",
    ]
    if fit.frame == "board":
        lines.append(
            "NOT REGISTERED: the views are in the first board frame's coordinates, not the hand frame; "
            "run again with --hand-rest."
        )
    return lines


def _report(fit, files: list[Path]) -> dict:
    cam = fit.camera
    out = {
        "frame": fit.frame,
        "frames_read": fit.frames_read,
        "frames_used": fit.frames_used,
        "gauge_frame": str(files[fit.bundle.problem.frame_ids[0]]),
        "camera": {"fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy, "dist": list(cam.dist)},
        "rms_px": float(np.sqrt(np.mean(fit.bundle.errors**2))),
        "views": {r.view: r.as_dict() for r in fit.reports},
        "warnings": [w for r in fit.reports for w in r.warnings()],
        "seconds": fit.seconds,
    }
    if fit.registration is not None:
        reg = fit.registration
        out["registration"] = {"rms_mm": reg.rms_mm, "fingers": reg.fingers, "tips_mm": reg.tips.tolist()}
        if reg.rms_mm > 2.0:
            out["warnings"].append(
                f"hand registration: the tips fit the model's rest tips to {reg.rms_mm:.1f} mm RMS (> 2 mm): "
                "were all fingers straight and unpressurised?"
            )
    return out


def _print(fit, report: dict, out: Path, report_path: Path) -> None:
    cam = fit.camera
    print(
        f"calibrate: {fit.frames_used} of {fit.frames_read} frames used; camera fx {cam.fx:.2f} fy {cam.fy:.2f} "
        f"cx {cam.cx:.2f} cy {cam.cy:.2f} px, dist {', '.join(f'{d:.4g}' for d in cam.dist)}"
    )
    print(f"  {'view':<6} {'frames':>6} {'corners':>7} {'RMS px':>7} {'max px':>7} {'coverage':>8}")
    for r in fit.reports:
        print(
            f"  {r.view:<6} {r.frames:>6} {r.corners:>7} {r.rms_px:>7.3f} {r.max_px:>7.3f} {100 * r.coverage:>7.0f} %"
        )
    if fit.registration is not None:
        reg = fit.registration
        print(
            f"  hand frame registered: {len(reg.fingers)} tips ({', '.join(reg.fingers)}), {reg.rms_mm:.2f} mm RMS"
        )
    else:
        print("  not registered to the hand frame (no --hand-rest): the views are in the first board's frame")
    for w in report["warnings"]:
        print(f"  warning: {w}")
    s = fit.seconds
    print(
        f"  time {s['total']:.1f} s, CPU {s['cpu']:.1f} s (detection {s['detect']:.1f} s, adjustment {s['adjust']:.1f} s"
        + (f", registration {s['register']:.1f} s" if "register" in s else "")
        + f"): {out}, {report_path}"
    )

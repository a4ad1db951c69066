"""``softhand workspace build|info``: the workspace database of the reconstruction."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from kinematics import FINGERS, HandModel
from kinematics.workspace import DEFAULT_POINTS
from vision.store import StoreError, load_geometry, load_workspace, read_workspace, workspace_path


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("workspace", help="build or describe the workspace database")
    sub = parser.add_subparsers(dest="workspace_command", metavar="ACTION", required=True)
    for name, func, text in (
        (
            "build",
            _build,
            "sample every finger's workspace and store it (rebuilt when geometry or size change)",
        ),
        ("info", _info, "describe a stored workspace database"),
    ):
        p = sub.add_parser(name, help=text, description=text)
        p.add_argument(
            "--points", type=int, default=DEFAULT_POINTS, help="grid points per finger (default 4000)"
        )
        p.add_argument(
            "--geometry", type=Path, help="hand geometry TOML (default: the paper's six-finger hand)"
        )
        p.add_argument(
            # --path for both (build's --out kept for the scripts that use it)
            *(("--path", "--out") if name == "build" else ("--path",)),
            dest="path",
            type=Path,
            help="database file (default: in the softhand cache, named by geometry and size)",
        )
        p.add_argument("--json", action="store_true", help="print one JSON object")
        if name == "build":
            p.add_argument(
                "--force", action="store_true", help="rebuild even when a matching database exists"
            )
        p.set_defaults(func=func)


def _build(args: argparse.Namespace) -> int:
    model = HandModel(load_geometry(args.geometry))
    start = time.perf_counter()
    database, path, built = load_workspace(model, args.points, args.path, rebuild=args.force)
    seconds = time.perf_counter() - start
    info = _describe(database, path)
    info["built"] = built
    info["seconds"] = round(seconds, 3)
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        print(f"{'built' if built else 'up to date'}: {path} ({seconds:.2f} s)")
        _print(info)
    return 0


def _build_command(args: argparse.Namespace) -> str:
    """The ``workspace build`` that makes the database ``workspace info`` was asked about."""
    words = ["softhand workspace build"]
    if args.points != DEFAULT_POINTS:
        words.append(f"--points {args.points}")
    if args.geometry:
        words.append(f"--geometry {args.geometry}")
    if args.path:
        words.append(f"--path {args.path}")
    return " ".join(words)


def _info(args: argparse.Namespace) -> int:
    model = HandModel(load_geometry(args.geometry))
    path = args.path or workspace_path(model.geometry, args.points)
    if not path.exists():
        raise StoreError(f"{path}: no workspace database here; build it with `{_build_command(args)}`")
    database = read_workspace(path, rebuild=f"{_build_command(args)} --force")
    info = _describe(database, path)
    info["matches_geometry"] = database.matches(model, args.points)
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        _print(info)
        if not info["matches_geometry"]:
            print(f"note: built for another geometry or size; `{_build_command(args)} --force` rebuilds it")
    return 0


def _describe(database, path: Path) -> dict:
    fingers = {}
    for name in FINGERS:
        t = database[name]
        lo, hi = np.degrees(t.grid.lo), np.degrees(t.grid.hi)
        fingers[name] = {
            "points": len(t),
            "grid_shape": list(t.grid.shape),
            "step_deg": [round(float(v), 3) for v in np.degrees(t.grid.step)],
            "phi_palm_deg": [round(float(lo[0]), 2), round(float(hi[0]), 2)],
            "phi_deg": [round(float(lo[1]), 2), round(float(hi[1]), 2)],
            "theta_deg": [round(float(lo[2]), 2), round(float(hi[2]), 2)],
            "tip_min_mm": [round(float(v), 1) for v in t.tips.min(axis=0)],
            "tip_max_mm": [round(float(v), 1) for v in t.tips.max(axis=0)],
            "slope_db": bool(np.isfinite(t.slopes).any()),
        }
    return {
        "path": str(path),
        "points_per_finger": database.points,
        "total_points": database.total_points,
        "geometry": database.fingerprint,
        "size_bytes": path.stat().st_size if path.exists() else None,
        "fingers": fingers,
    }


def _print(info: dict) -> None:
    print(
        f"geometry {info['geometry']}, {info['points_per_finger']} points per finger requested, "
        f"{info['total_points']} stored, {info['size_bytes'] or 0:,} bytes"
    )
    print(
        f"{'finger':6} {'points':>6} {'grid':>12} {'step °':>18} {'θ range °':>16} {'φ range °':>14} "
        f"{'φ_P range °':>14}  tips x/y/z range mm"
    )
    for name, f in info["fingers"].items():
        grid = "×".join(str(n) for n in f["grid_shape"])
        step = "/".join(f"{s:.2f}" for s in f["step_deg"])
        tips = " ".join(f"{a:.0f}..{b:.0f}" for a, b in zip(f["tip_min_mm"], f["tip_max_mm"], strict=True))
        extra = " +slope α" if f["slope_db"] else ""
        print(
            f"{name:6} {f['points']:>6} {grid:>12} {step:>18} {f['theta_deg']!s:>16} "
            f"{f['phi_deg']!s:>14} {f['phi_palm_deg']!s:>14}  {tips}{extra}"
        )

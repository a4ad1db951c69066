"""``softhand demo``: the main job on the simulated rig.

Until the controller exists this builds (or reuses) the workspace database and shows what it holds,
then maps one random hand pose to show the reconstruction's kinematic core at work.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from kinematics import FINGERS, HandModel
from kinematics.mapping import FingerObservation, HandMapper
from softhand.commands.workspace import _describe, _print
from softhand.store import load_workspace


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("demo", help="run the main job on the simulated rig")
    p.add_argument("--points", type=int, default=4000, help="workspace points per finger")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    model = HandModel()
    database, path, built = load_workspace(model, args.points)
    info = _describe(database, path)
    config = model.random_config(np.random.default_rng(args.seed), margin=0.05)
    pose = model.forward(config)
    obs = {
        f: FingerObservation(
            pose.tips[i], pose.tip_directions[i], float(pose.thumb_slopes[i - 4]) if i >= 4 else None
        )
        for i, f in enumerate(FINGERS)
    }
    mapper = HandMapper(model, database)
    mapper.map_hand(obs)  # builds the spatial indexes, outside the timing
    start = time.perf_counter()
    fit = mapper.map_hand(obs)
    ms = (time.perf_counter() - start) * 1e3
    errors = np.degrees(np.abs(fit.config.theta - config.theta))
    if args.json:
        info.update(built=built, mapping_ms=ms, bending_error_deg=float(errors.max()))
        print(json.dumps(info, indent=2))
        return 0
    print(f"workspace database: {path} ({'built' if built else 'up to date'})")
    _print(info)
    print(f"\none random pose mapped back from its fingertips in {ms:.2f} ms:")
    for i, f in enumerate(FINGERS):
        ff = fit.fingers[f]
        print(
            f"  {f}: θ true {np.degrees(config.theta[i]):7.2f}°  mapped {np.degrees(ff.theta):7.2f}°  "
            f"residual {ff.residual_mm:.4f} mm  ({ff.quality})"
        )
    return 0

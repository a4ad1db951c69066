"""Workspace mapping speed: a whole hand per frame, and the KD-tree against a brute-force scan.

Targets (issue "Foundation and kinematics"): a whole hand (6 fingers) mapped and refined in under 2 ms
at 4000 points per finger; lookup cost growing logarithmically, not linearly, with the database.
"""

from __future__ import annotations

import time

import numpy as np

from kinematics import FINGERS, HandModel
from kinematics.mapping import FingerObservation, HandMapper
from kinematics.workspace import WorkspaceDatabase

FRAMES = 300


def _observations(model: HandModel, n: int, seed: int = 0) -> list[dict[str, FingerObservation]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        pose = model.forward(model.random_config(rng))
        out.append(
            {
                f: FingerObservation(
                    pose.tips[i], pose.tip_directions[i], float(pose.thumb_slopes[i - 4]) if i >= 4 else None
                )
                for i, f in enumerate(FINGERS)
            }
        )
    return out


def _per_call(fn, items) -> np.ndarray:
    times = np.empty(len(items))
    for k, item in enumerate(items):
        start = time.perf_counter()
        fn(item)
        times[k] = time.perf_counter() - start
    return times


def run() -> list[str]:
    model = HandModel()
    frames = _observations(model, FRAMES)
    queries = np.array([[o[f].tip_mm for f in FINGERS[:4]] for o in frames]).reshape(-1, 3)
    lines = []
    lookup_us = {}
    for points in (4000, 1_000_000):
        start = time.perf_counter()
        db = WorkspaceDatabase.build(model, points)
        build_s = time.perf_counter() - start
        mapper = HandMapper(model, db)
        tree = mapper.tip_tree("F1")  # built here, not inside the timing
        for f in FINGERS:
            mapper.pose_tree(f)
            mapper.yz_tree(f)
        mapper.map_hand(frames[0])  # warm-up
        hand = _per_call(mapper.map_hand, frames) * 1e3
        tips = db["F1"].tips
        kd = _per_call(tree.query, queries) * 1e6
        brute = (
            _per_call(
                lambda q, tips=tips: np.argmin(np.einsum("ij,ij->i", tips - q, tips - q)), queries[:200]
            )
            * 1e6
        )
        lookup_us[points] = np.median(kd)
        target = "  (target < 2 ms)" if points == 4000 else ""
        lines.append(
            f"{db.total_points:>9,} points ({points:,}/finger, built in {build_s:.1f} s): whole hand mapped + refined "
            f"median {np.median(hand):.2f} ms, p95 {np.percentile(hand, 95):.2f} ms{target}"
        )
        lines.append(
            f"{'':>9} KD-tree lookup median {np.median(kd):.1f} us vs brute-force scan {np.median(brute):.1f} us: "
            f"{np.median(brute) / np.median(kd):.0f}x faster"
        )
    growth = lookup_us[1_000_000] / lookup_us[4000]
    lines.append(
        f"lookup cost grows {growth:.2f}x for a {1_000_000 / 4000:.0f}x larger database "
        f"(log2 ratio {np.log2(1_000_000) / np.log2(4000):.2f}; linear would be 250x)"
    )
    return lines

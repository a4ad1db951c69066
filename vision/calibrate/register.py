"""The hand frame from a frame of the hand at rest: its fingertip balls, triangulated through the calibrated
views, fitted rigidly (Kabsch) to where the model puts the tips of straight fingers.

The detections are unlabelled (flipped-view pixels per view); matches across views are found from the rays:
every pair of detections in two views whose rays pass within ``gap_mm`` of each other proposes a point, each
proposal gathers the views with a detection within ``tol_px`` of its projection, and the best supported
proposals, at least a ball apart, are the tips. Which tip is which finger comes from the fit itself: the
assignment of found points to model tips with the least RMS (all assignments are tried; six tips have 720).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from vision.calibrate.errors import CalibrateError
from vision.camera_model import PinholeView

#: Rays of one ball in two views pass this close (mm) on a calibrated rig.
GAP_MM = 3.0
#: A view supports a point when one of its detections is this close (px) to the point's projection.
TOL_PX = 3.0


@dataclass(frozen=True)
class Registration:
    """``rotation`` (3, 3) and ``translation`` (3,) mm: calibration world → hand frame; ``rms_mm`` of the
    fit; ``fingers`` the model finger each found tip was matched to; ``tips`` (k, 3) the found tips in the
    hand frame."""

    rotation: np.ndarray
    translation: np.ndarray
    rms_mm: float
    fingers: list[str]
    tips: np.ndarray


def _closest(o1, d1, o2, d2) -> tuple[np.ndarray, float]:
    """The midpoint of two rays' closest points and their distance (mm)."""
    w = o1 - o2
    b = d1 @ d2
    denom = 1.0 - b * b
    if denom < 1e-9:
        return o1, np.inf
    s = (b * (d2 @ w) - (d1 @ w)) / denom
    t = ((d2 @ w) - b * (d1 @ w)) / denom
    p, q = o1 + s * d1, o2 + t * d2
    return 0.5 * (p + q), float(np.linalg.norm(p - q))


def _nearest_point(origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """The point (3,) nearest to rays (k, 3) in the least-squares sense."""
    a = np.zeros((3, 3))
    b = np.zeros(3)
    for o, d in zip(origins, dirs, strict=True):
        m = np.eye(3) - np.outer(d, d)
        a += m
        b += m @ o
    return np.linalg.solve(a, b)


def _proposals(views: dict[str, PinholeView], tips: dict[str, np.ndarray], gap_mm: float) -> list[np.ndarray]:
    rays = {n: views[n].rays(uv) for n, uv in tips.items() if len(uv)}
    names = list(rays)
    out = []
    for a, b in itertools.combinations(names, 2):
        for i in range(len(tips[a])):
            for j in range(len(tips[b])):
                p, gap = _closest(rays[a][0][i], rays[a][1][i], rays[b][0][j], rays[b][1][j])
                if gap < gap_mm:
                    out.append(p)
    return out


def triangulate_tips(
    views: dict[str, PinholeView],
    tips: dict[str, np.ndarray],
    gap_mm: float = GAP_MM,
    tol_px: float = TOL_PX,
    apart_mm: float = 10.0,
    most: int = 6,
) -> np.ndarray:
    """Up to ``most`` tip points (k, 3) in the views' frame from unlabelled detections ``tips[view]`` (n, 2)
    px; each seen in two views or more, refined on every supporting view's ray."""
    scored = []
    for p in _proposals(views, tips, gap_mm):
        o, d = [], []
        for n, uv in tips.items():
            if not len(uv):
                continue
            err = np.linalg.norm(uv - views[n].project(p), axis=1)
            k = int(np.nanargmin(err)) if np.isfinite(err).any() else -1
            if k >= 0 and err[k] < tol_px:
                ro, rd = views[n].rays(uv[k : k + 1])
                o.append(ro[0])
                d.append(rd[0])
        if len(o) >= 2:
            q = _nearest_point(np.array(o), np.array(d))
            spread = float(
                np.mean([np.linalg.norm(np.cross(q - oi, di)) for oi, di in zip(o, d, strict=True)])
            )
            scored.append((-len(o), spread, q))
    scored.sort(key=lambda s: (s[0], s[1]))
    found: list[np.ndarray] = []
    for _, _, q in scored:
        if all(np.linalg.norm(q - f) > apart_mm for f in found):
            found.append(q)
        if len(found) == most:
            break
    return np.array(found).reshape(-1, 3)


def kabsch(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R (3, 3), t (3,) minimising ``|R src + t − dst|`` over points (k, 3), a proper rotation."""
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    u, _, vt = np.linalg.svd((src - cs).T @ (dst - cd))
    s = np.diag([1.0, 1.0, np.sign(np.linalg.det(vt.T @ u.T))])
    r = vt.T @ s @ u.T
    return r, cd - r @ cs


def register(points: np.ndarray, model_tips: np.ndarray, finger_names: list[str]) -> Registration:
    """The rigid transform that takes found tips ``points`` (k, 3) onto the model's rest tips (6, 3), over
    every assignment of points to fingers; needs 3 tips or more."""
    k = len(points)
    if k < 3:
        raise CalibrateError(
            f"hand rest frame: {k} fingertip(s) found in two views or more, 3 are needed; film the hand "
            "at rest with its fingertip balls in view"
        )
    best = None
    for perm in itertools.permutations(range(len(model_tips)), k):
        target = model_tips[list(perm)]
        r, t = kabsch(points, target)
        rms = float(np.sqrt(np.mean(np.sum((points @ r.T + t - target) ** 2, axis=1))))
        if best is None or rms < best[0]:
            best = (rms, r, t, perm)
    assert best is not None
    rms, r, t, perm = best
    return Registration(r, t, rms, [finger_names[i] for i in perm], points @ r.T + t)


__all__ = ["GAP_MM", "TOL_PX", "Registration", "kabsch", "register", "triangulate_tips"]

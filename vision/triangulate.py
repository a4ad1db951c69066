"""Multi-view triangulation through any camera model: rays in, one 3D point out, then refined on pixels.

Every view of either model (:mod:`vision.calib`) back-projects a pixel to a ray (``rays``: a point on it and
its unit direction, hand frame, mm) and projects a hand point to a pixel (``project``). A fingertip seen in
several views is where its rays meet: the **midpoint** (linear least squares) of the rays minimises the sum of
squared distances to them, ``Σ_k (I − d_k d_kᵀ)(p − o_k) = 0``, one 3×3 solve per point (batched here); then
:func:`refine_points` moves each point to the least squares of its **reprojection error** in pixels
(MINPACK's Levenberg–Marquardt, scipy ``leastsq``, the Jacobian from OpenCV's ``projectPoints`` for pinhole views), the estimate a
pixel's noise asks for (the midpoint weighs far views more, by their distance).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import cv2
import numpy as np
from scipy.optimize import leastsq

from vision.calib import View, ViewCalib


def ray_midpoints(origins: np.ndarray, dirs: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The points nearest to sets of rays, in least squares.

    ``origins``, ``dirs`` (N, V, 3): each point's ray in each of V views (unit directions), ``mask`` (N, V)
    bool which rays count. Returns the points (N, 3) mm and whether each is determined (N,) bool (at least
    two rays that are not parallel; the others are NaN)."""
    m = mask[..., None, None].astype(float)
    proj = np.eye(3) - dirs[..., :, None] * dirs[..., None, :]  # (N, V, 3, 3): I − d dᵀ
    a = (m * proj).sum(axis=1)
    b = (m * proj @ origins[..., None]).sum(axis=1)[..., 0]
    # a is singular with fewer than two crossing rays: its smallest eigenvalue is 1 − cos² of their angle
    ok = (mask.sum(axis=1) >= 2) & (np.linalg.det(a) > 1e-6)
    out = np.full((len(a), 3), np.nan)
    if ok.any():
        out[ok] = np.linalg.solve(a[ok], b[ok][..., None])[..., 0]
    return out, ok


def ray_distances(points: np.ndarray, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Distances (N, V) mm of points (N, 3) from rays (N, V, 3) (unit directions)."""
    w = points[:, None, :] - origins
    along = (w * dirs).sum(axis=-1, keepdims=True)
    return np.linalg.norm(w - along * dirs, axis=-1)


def _project_jac(view: View, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (n, 2) of hand points (n, 3) and d(pixel)/d(point) (n, 2, 3) through ``view``."""
    if isinstance(view, ViewCalib):
        axes = np.stack([view.u_vec, view.v_vec]) / view.mm_per_px  # (2, 3)
        return view.project(points), np.broadcast_to(axes, (len(points), 2, 3))
    k, dist = view.intrinsics
    uv, jac = cv2.projectPoints(
        points.reshape(-1, 1, 3), np.asarray(view.rvec, float), view.translation, k, dist
    )
    # OpenCV's Jacobian columns: rvec (3), tvec (3), f, c, distortion; d/dP = d/dt · R since X = R P + t
    d_t = jac[:, 3:6].reshape(-1, 2, 3)
    return uv.reshape(-1, 2), d_t @ view.rotation


def refine_points(
    start: np.ndarray, observations: Sequence[Sequence[tuple[View, np.ndarray]]]
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Points (N, 3) mm refined to the least squares of their reprojection errors (px), and each point's
    remaining error per observation (px, in ``observations``' order).

    ``start`` (N, 3): initial points (the rays' midpoints); ``observations[i]``: point i's views and its
    measured pixel (2,) in each (flipped-view pixels). One Levenberg–Marquardt over all points (3N unknowns; each
    residual depends on its own point only, so the Jacobian is block diagonal)."""
    start = np.asarray(start, float)
    n = len(start)
    if n == 0:
        return start.copy(), []
    rows = [(i, view, np.asarray(uv, float)) for i, obs in enumerate(observations) for view, uv in obs]
    by_view: dict[str, tuple[View, list[int], list[int]]] = {}
    for r, (i, view, _) in enumerate(rows):
        by_view.setdefault(view.name, (view, [], []))[1].append(i)
        by_view[view.name][2].append(r)
    measured = np.array([uv for _, _, uv in rows]).reshape(-1, 2)
    last: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def evaluate(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = x.tobytes()
        if key not in last:  # the solver asks for the residuals and the Jacobian at the same x
            pts = x.reshape(n, 3)
            res = np.empty((len(rows), 2))
            jac = np.zeros((len(rows), 2, n, 3))
            for view, idx, rr in by_view.values():
                uv, d = _project_jac(view, pts[idx])
                res[rr] = uv - measured[rr]
                jac[rr, :, idx, :] = d
            last.clear()
            last[key] = res.ravel(), jac.reshape(2 * len(rows), 3 * n)
        return last[key]

    # the midpoints are within a few hundredths of a millimetre: a few steps, to a micrometre (xtol · |x|).
    # MINPACK's lmder as least_squares(method="lm") calls it (its tolerances, step bound, evaluation limit
    # and scaling by the Jacobian: the same steps, the same point), without least_squares' wrapping, which
    # cost as much as the steps
    x = leastsq(
        lambda x: evaluate(x)[0],
        start.ravel(),
        Dfun=lambda x: evaluate(x)[1],
        full_output=True,
        ftol=1e-8,
        xtol=1e-8,
        gtol=1e-8,
        maxfev=100 * 3 * n,
        factor=100.0,
    )[0]
    err = np.hypot(*evaluate(x)[0].reshape(-1, 2).T)
    bounds = np.cumsum([0] + [len(obs) for obs in observations])
    return x.reshape(n, 3), [err[a:b] for a, b in itertools.pairwise(bounds)]


__all__ = ["ray_distances", "ray_midpoints", "refine_points"]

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

import functools
import itertools
from collections.abc import Sequence

import numpy as np
from scipy.optimize import leastsq

from vision.calib import View, ViewCalib
from vision.refit_kernels import project_rows_kernel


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


def pinhole_tables(views: Sequence[View]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The pinhole views' parameters stacked as the compiled kernels take them (:mod:`vision.refit_kernels`):
    R (V, 3, 3), t (V, 3) mm, K (V, 3, 3) and distortion (V, 5); the identity and zeros for an orthographic
    view."""
    n_v = len(views)
    rots, trans = np.tile(np.eye(3), (n_v, 1, 1)), np.zeros((n_v, 3))
    ks, dists = np.tile(np.eye(3), (n_v, 1, 1)), np.zeros((n_v, 5))
    for j, v in enumerate(views):
        if not isinstance(v, ViewCalib):
            rots[j], trans[j] = v.rotation, v.translation
            ks[j], dists[j] = v.intrinsics
    return rots, trans, ks, dists


@functools.lru_cache(maxsize=32)
def view_tables(views: tuple[View, ...]) -> tuple[np.ndarray, ...]:
    """The views as :mod:`vision.refit_kernels` takes them (V views): whether each is pinhole (V,) bool,
    its :func:`pinhole_tables`, and per orthographic view and pixel axis (V, 2, 4) the hand axis index, its
    sign, the origin px and the mm per px (``project``: ``origin + s·P[i] / mm``). Kept per set of views
    (a frame asks for the same few sets dozens of times)."""
    pinhole = np.array([not isinstance(v, ViewCalib) for v in views], dtype=np.bool_)
    ortho = np.zeros((len(views), 2, 4))
    for j, v in enumerate(views):
        if isinstance(v, ViewCalib):
            axes = np.stack([v.u_vec, v.v_vec])  # (2, 3): ± a hand axis each
            for c in range(2):
                i = int(np.argmax(np.abs(axes[c])))
                ortho[j, c] = (i, axes[c, i], v.origin_px[c], v.mm_per_px)
    return (pinhole, *pinhole_tables(views), ortho)


@functools.lru_cache(maxsize=32)
def _ortho_jacobians(views: tuple[View, ...]) -> np.ndarray:
    """Each orthographic view's constant d(pixel)/d(point) (V, 2, 3): its axes over its scale (zeros for a
    pinhole view). Kept per set of views, as :func:`view_tables`."""
    d = np.zeros((len(views), 2, 3))
    for j, v in enumerate(views):
        if isinstance(v, ViewCalib):
            d[j] = np.stack([v.u_vec, v.v_vec]) / v.mm_per_px
    return d


class _Rows:
    """The refinement's observations as arrays, one row per (point, view): ``point`` (R,) the point's index,
    ``view`` (R,) the index of its view in the stacked view tables, ``measured`` (R, 2) px; :meth:`project`
    gives every row's pixel and d(pixel)/d(point) in one compiled call
    (:func:`vision.refit_kernels.project_rows_kernel`: OpenCV's ``projectPoints`` to the bit)."""

    def __init__(self, observations: Sequence[Sequence[tuple[View, np.ndarray]]]) -> None:
        index: dict[str, int] = {}
        views: list[View] = []
        point, view, measured = [], [], []
        for i, obs in enumerate(observations):
            for v, uv in obs:
                if v.name not in index:
                    index[v.name] = len(views)
                    views.append(v)
                point.append(i)
                view.append(index[v.name])
                measured.append(np.asarray(uv, float))
        self.point = np.array(point, dtype=np.intp)
        self.view = np.array(view, dtype=np.intp)
        self.measured = np.array(measured, float).reshape(-1, 2)
        self._tables(views)

    def _tables(self, views: list[View]) -> None:
        """The views' parameters stacked (V, …) as the kernel takes them (:func:`view_tables`), and each
        orthographic row's constant d(pixel)/d(point) (the view's axes over its scale)."""
        self.pinhole, self.rots, self.trans, self.ks, self.dists, self.ortho = view_tables(tuple(views))
        self.d_rows = _ortho_jacobians(tuple(views))[self.view]
        self.pin_rows = np.flatnonzero(self.pinhole[self.view])

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Every row's pixel (R, 2) and d(pixel)/d(point) (R, 2, 3) at ``points`` (n, 3) mm."""
        uv, d_cam = np.empty((len(self.point), 2)), np.empty((len(self.point), 2, 3))
        project_rows_kernel(
            np.ascontiguousarray(points), self.point, self.view, self.pinhole, self.rots, self.trans,
            self.ks, self.dists, self.ortho, uv, d_cam,
        )  # fmt: skip
        d = self.d_rows.copy()
        pin = self.pin_rows
        # d/dP = d/dt · R since X = R P + t; numpy's product, as it was taken of OpenCV's Jacobian
        d[pin] = d_cam[pin] @ self.rots[self.view[pin]]
        return uv, d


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
    rows = _Rows(observations)
    n_rows = len(rows.point)
    every = np.arange(n_rows)
    last: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def evaluate(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = x.tobytes()
        if key not in last:  # the solver asks for the residuals and the Jacobian at the same x
            uv, d = rows.project(x.reshape(n, 3))
            jac = np.zeros((n_rows, 2, n, 3))
            jac[every, :, rows.point, :] = d
            last.clear()
            last[key] = (uv - rows.measured).ravel(), jac.reshape(2 * n_rows, 3 * n)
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


__all__ = ["pinhole_tables", "ray_distances", "ray_midpoints", "refine_points", "view_tables"]

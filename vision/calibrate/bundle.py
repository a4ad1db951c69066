"""One bundle adjustment of the whole rig: the camera's intrinsics and distortion (shared by every view),
every view's pose and every frame's board pose, by scipy's ``least_squares``.

The unknowns are ``[fx, fy, cx, cy, k1, k2, p1, p2, k3]`` (composite-frame pixels, OpenCV's order), then
``(rvec, tvec)`` of each view (world → its virtual camera) and of each frame's board (board → world), except
the gauge frame's, which is the world. The residuals are the detected corners' pixel errors in their flipped
views. A view's intrinsics are the camera's moved into its flipped pixels (:func:`vision.camera_model.
view_intrinsics`): ``cx_view = ox + sx cx`` with ``sx = −1`` for a horizontal flip (and ``p2`` changes sign
with it), the same for rows; so one projection formula serves every view.

Why it is fast: a residual depends on the 9 intrinsics, one view's 6 and one frame's 6 unknowns. Given
that sparsity (``jac_sparsity``), scipy colours the Jacobian's columns and estimates it with about
9 + 6 + 6 evaluations of the residuals, whatever the number of views and frames; the residuals are one
vectorised numpy pass over all corners. The loss is ``soft_l1`` with a 1 px scale, so a few wrongly
interpolated corners do not pull the fit.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix
from scipy.spatial.transform import Rotation

from vision.calibrate.initial import InitialPoses
from vision.calibrate.observe import BoardObservation
from vision.camera_model import PinholeCamera
from vision.view_region import ViewRegion

N_INTRINSICS = 9


@dataclass
class Problem:
    """The bundle adjustment's data, one row per detected corner (N rows): ``view`` and ``frame`` (N,)
    indices into ``view_names`` and ``frame_ids``, the corner's board point ``board`` (N, 3) mm and its pixel
    ``uv`` (N, 2); per view the flip's offsets ``offset`` (V, 2) and signs ``sign`` (V, 2)."""

    view_names: list[str]
    frame_ids: list[int]
    view: np.ndarray
    frame: np.ndarray
    board: np.ndarray
    uv: np.ndarray
    offset: np.ndarray
    sign: np.ndarray

    @property
    def n_params(self) -> int:
        return N_INTRINSICS + 6 * len(self.view_names) + 6 * (len(self.frame_ids) - 1)


def _flip_terms(view: ViewRegion) -> tuple[tuple[float, float], tuple[float, float]]:
    """(ox, oy) and (sx, sy): the view's principal point is ``(ox + sx cx, oy + sy cy)``."""
    x, y, w, h = view.region
    sx = -1.0 if view.flip in ("horizontal", "both") else 1.0
    sy = -1.0 if view.flip in ("vertical", "both") else 1.0
    ox = (w - 1 + x) if sx < 0 else -x
    oy = (h - 1 + y) if sy < 0 else -y
    return (ox, oy), (sx, sy)


def build_problem(
    observations: list[BoardObservation],
    views: dict[str, ViewRegion],
    poses: InitialPoses,
    board_points: np.ndarray,
) -> Problem:
    """The rows of every detection whose view and frame have an initial pose; the gauge frame first."""
    names = [n for n in views if n in poses.views]
    frames = [poses.gauge, *sorted(f for f in poses.frames if f != poses.gauge)]
    vi = {n: i for i, n in enumerate(names)}
    fi = {f: i for i, f in enumerate(frames)}
    used = [o for o in observations if o.view in vi and o.frame in fi]
    terms = [_flip_terms(views[n]) for n in names]
    return Problem(
        names,
        frames,
        np.concatenate([np.full(len(o.ids), vi[o.view]) for o in used]),
        np.concatenate([np.full(len(o.ids), fi[o.frame]) for o in used]),
        np.concatenate([board_points[o.ids] for o in used]),
        np.concatenate([o.uv for o in used]),
        np.array([t[0] for t in terms], dtype=float),
        np.array([t[1] for t in terms], dtype=float),
    )


def pack(camera: PinholeCamera, poses: InitialPoses, problem: Problem) -> np.ndarray:
    """The unknowns' vector of a camera and poses."""

    def six(m: np.ndarray) -> np.ndarray:
        return np.concatenate([cv2.Rodrigues(m[:3, :3])[0].ravel(), m[:3, 3]])

    parts = [np.array([camera.fx, camera.fy, camera.cx, camera.cy, *camera.dist], dtype=float)]
    parts += [six(poses.views[n]) for n in problem.view_names]
    parts += [six(poses.frames[f]) for f in problem.frame_ids[1:]]
    return np.concatenate(parts)


def unpack(x: np.ndarray, problem: Problem) -> tuple[PinholeCamera, np.ndarray, np.ndarray]:
    """The camera, views' (V, 6) and frames' (F, 6) ``(rvec, tvec)`` of an unknowns' vector (the gauge
    frame's row zero)."""
    c = x[:N_INTRINSICS]
    nv = len(problem.view_names)
    v = x[N_INTRINSICS : N_INTRINSICS + 6 * nv].reshape(nv, 6)
    f = np.vstack([np.zeros((1, 6)), x[N_INTRINSICS + 6 * nv :].reshape(-1, 6)])
    cam = PinholeCamera(*(float(a) for a in c[:4]), tuple(float(a) for a in c[4:]))  # type: ignore[arg-type]
    return cam, v, f


def project(x: np.ndarray, problem: Problem) -> np.ndarray:
    """The pixels (N, 2) of every corner under the unknowns ``x``: OpenCV's projectPoints, vectorised."""
    c = x[:N_INTRINSICS]
    fx, fy, cx, cy, k1, k2, p1, p2, k3 = c
    _, v, f = unpack(x, problem)
    rv = Rotation.from_rotvec(v[:, :3]).as_matrix()
    rf = Rotation.from_rotvec(f[:, :3]).as_matrix()
    world = np.einsum("nij,nj->ni", rf[problem.frame], problem.board) + f[problem.frame, 3:]
    cam = np.einsum("nij,nj->ni", rv[problem.view], world) + v[problem.view, 3:]
    xn, yn = cam[:, 0] / cam[:, 2], cam[:, 1] / cam[:, 2]
    sx, sy = problem.sign[problem.view, 0], problem.sign[problem.view, 1]
    p1v, p2v = sy * p1, sx * p2
    r2 = xn * xn + yn * yn
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = xn * radial + 2 * p1v * xn * yn + p2v * (r2 + 2 * xn * xn)
    yd = yn * radial + p1v * (r2 + 2 * yn * yn) + 2 * p2v * xn * yn
    u = fx * xd + problem.offset[problem.view, 0] + sx * cx
    w = fy * yd + problem.offset[problem.view, 1] + sy * cy
    return np.column_stack([u, w])


def residuals(x: np.ndarray, problem: Problem) -> np.ndarray:
    """Pixel errors (2N,): u, v of each corner in turn."""
    return (project(x, problem) - problem.uv).ravel()


def sparsity(problem: Problem) -> coo_matrix:
    """Which unknowns each residual depends on (2N, n_params): the intrinsics, its view's 6 and its
    frame's 6 (none for the gauge frame)."""
    n = len(problem.view)
    corner = np.repeat(np.arange(n), 2)  # residual row -> its corner
    rows = np.arange(2 * n)
    nv = len(problem.view_names)
    six = np.arange(6)
    moving = problem.frame[corner] > 0
    r = [np.repeat(rows, N_INTRINSICS), np.repeat(rows, 6), np.repeat(rows[moving], 6)]
    c = [
        np.tile(np.arange(N_INTRINSICS), 2 * n),
        (N_INTRINSICS + 6 * problem.view[corner, None] + six).ravel(),
        (N_INTRINSICS + 6 * nv + 6 * (problem.frame[corner[moving], None] - 1) + six).ravel(),
    ]
    rr, cc = np.concatenate(r), np.concatenate(c)
    return coo_matrix((np.ones(len(rr), np.int8), (rr, cc)), shape=(2 * n, problem.n_params))


@dataclass
class BundleResult:
    """The adjusted camera, the views' poses ``views[name] = (rvec, tvec)`` (world → camera) and frames'
    board poses ``frames[index] = (rvec, tvec)`` (board → world); ``errors`` (N,) px is each corner's
    reprojection distance, ``problem`` its rows; ``evaluations`` of the residuals."""

    camera: PinholeCamera
    views: dict[str, tuple[np.ndarray, np.ndarray]]
    frames: dict[int, tuple[np.ndarray, np.ndarray]]
    errors: np.ndarray
    problem: Problem
    evaluations: int


def adjust(problem: Problem, x0: np.ndarray, loss: str = "soft_l1", scale_px: float = 1.0) -> BundleResult:
    """The bundle adjustment from the start ``x0`` (Trust Region Reflective, sparse Jacobian, robust loss
    ``loss`` with ``scale_px``)."""
    fit = least_squares(
        residuals,
        x0,
        jac_sparsity=sparsity(problem),
        method="trf",
        loss=loss,
        f_scale=scale_px,
        x_scale="jac",
        # the cost's relative change: 1e-6 of a cost of ~N·(0.1 px)² is far below what the corners tell
        ftol=1e-6,
        xtol=1e-8,
        # lsmr's steps solved tightly and unregularised: on these ill-conditioned problems (focal length
        # against distance, distortion against the principal point) the default inexact steps took 3-5
        # times as many iterations (measured: 36 against 162 on 30 synthetic frames)
        tr_options={"regularize": False, "atol": 1e-12, "btol": 1e-12},
        args=(problem,),
    )
    cam, v, f = unpack(fit.x, problem)
    err = np.linalg.norm(project(fit.x, problem) - problem.uv, axis=1)
    return BundleResult(
        cam,
        {n: (v[i, :3].copy(), v[i, 3:].copy()) for i, n in enumerate(problem.view_names)},
        {fr: (f[i, :3].copy(), f[i, 3:].copy()) for i, fr in enumerate(problem.frame_ids)},
        err,
        problem,
        int(fit.nfev),
    )


__all__ = ["BundleResult", "Problem", "adjust", "build_problem", "pack", "project", "residuals", "unpack"]

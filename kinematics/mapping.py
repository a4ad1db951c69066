"""From measured fingertips back to the hand's angles: the paper's workspace mapping, then a refinement.

Two stages, per finger:

1. **Database lookup** (the paper's strategy, on a spatial index instead of a linear scan):
   F1–F4 take the grid point whose fingertip is nearest the measured one (scipy KD-tree). F5/F6 take the
   grid points whose tip lies within ``thumb_radius_mm`` of the target in the y–z plane and, of those, the
   one whose centreline slope α is closest to the measured one. Where the tip's pointing direction is
   measured too, any finger takes the nearest point in position and direction together, which is better
   conditioned than either of the paper's criteria (see below).
2. **Refinement** below the grid's resolution: Levenberg–Marquardt (MINPACK through
   ``scipy.optimize.leastsq``; ``least_squares``' bounded trust-region method where that leaves the joint
   ranges) from the database hits, all observed fingers in one problem (the fingers of a palm actuator
   share its angle). The residual weighs the tip position (mm), the tip direction (rad ×
   ``direction_scale_mm``, or the finger's own ``refine_direction_scale_mm``) and the thumb slope (rad ×
   ``slope_scale_mm``); the residual is compiled (:mod:`kinematics.kernels`).

Why the direction matters: a near-straight finger's tip moves, to first order, only across the finger,
so palm arching and finger bending both move it mostly along x. The tip position alone pins them down
poorly; the direction of the tip (from the finger's side boundaries in two views) separates them.
A straight finger's deflection φ_F is undefined (it bends in no plane): at θ_F = 0 no measurement
can recover it, and the refinement leaves it where the database put it.

A target that no configuration reaches gets ``quality = "unreachable"`` and ``ok = False`` with the
distance in its reason, never a silent nearest guess.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares, leastsq
from scipy.spatial import KDTree

from kinematics.kernels import hand_residuals
from kinematics.model import HandConfig, HandModel
from kinematics.names import FINGERS, PALM, THUMBS
from kinematics.pcc import arc_offset
from kinematics.slope import SLOPE_SAMPLES, line_angle_diff
from kinematics.workspace import WorkspaceDatabase


@dataclass(frozen=True)
class FingerObservation:
    """What the vision measured of one finger, in the hand frame.

    ``tip_mm`` (3,) fingertip position; ``direction`` (3,) unit pointing direction of the tip, or None;
    ``slope_rad`` the slope angle α of the centreline in the y–z plane (thumbs), or None.
    """

    tip_mm: np.ndarray | None = None
    direction: np.ndarray | None = None
    slope_rad: float | None = None


@dataclass(frozen=True)
class FingerFit:
    """The mapped angles of one finger (rad; NaN when not ``ok``) and how well they explain the measurement.

    ``residual_mm`` is the distance between the measured tip and the fitted tip; ``quality`` is
    ``"good"``, ``"poor"`` (within ``max_residual_mm`` but above ``good_residual_mm``), ``"unreachable"``
    or ``"missing"`` (nothing measured). ``db_params`` (3,) are the database hit (φ_P, φ_F, θ_F).
    """

    name: str
    ok: bool
    theta: float
    phi: float
    palm: float
    tip_mm: np.ndarray
    residual_mm: float
    quality: str
    reason: str = ""
    db_params: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    db_index: int = -1


@dataclass(frozen=True)
class HandFit:
    """The whole hand: ``config`` (NaN where unknown), per-finger fits, which palm angles are known,
    and the time spent per stage in ms."""

    config: HandConfig
    fingers: dict[str, FingerFit]
    palm_ok: np.ndarray
    timings_ms: dict[str, float]

    @property
    def ok(self) -> bool:
        return all(f.ok for f in self.fingers.values())


def _weighted_start(params: np.ndarray, dist: np.ndarray, near: np.ndarray) -> tuple[int, np.ndarray]:
    """The hit (nearest of ``near``) and the refinement's start (3,) rad: the inverse-square-distance mean
    of the neighbours' parameters ``params[near]``, or the hit's own where it is met exactly."""
    if dist[0] < 1e-9:
        return int(near[0]), params[near[0]]
    w = 1.0 / (dist * dist)
    return int(near[0]), (w @ params[near]) / w.sum()


class HandMapper:
    """Maps fingertip observations to a hand configuration for one model and its workspace database."""

    _NEIGHBOURS = 6
    #: the last coordinate's step between fingers in the joint pose tree (mm)
    _LABEL_MM = 1e5

    def __init__(
        self,
        model: HandModel,
        database: WorkspaceDatabase,
        *,
        refine: bool = True,
        direction_scale_mm: float = 60.0,
        refine_direction_scale_mm: Mapping[str, float] | None = None,
        slope_scale_mm: float = 30.0,
        thumb_radius_mm: float | None = None,
        good_residual_mm: float = 1.0,
        max_residual_mm: float = 4.0,
    ) -> None:
        if not database.matches(model, database.points):
            raise ValueError("the workspace database was built for another hand geometry; rebuild it")
        self.model = model
        self.database = database
        self.refine = refine
        self.direction_scale_mm = float(direction_scale_mm)
        # the refinement's weight of each finger's measured direction (mm per unit of direction), where
        # it differs from the lookup's ``direction_scale_mm``
        self.refine_direction_scale_mm = {f: float(v) for f, v in (refine_direction_scale_mm or {}).items()}
        self.slope_scale_mm = float(slope_scale_mm)
        self.good_residual_mm = float(good_residual_mm)
        self.max_residual_mm = float(max_residual_mm)
        self._tip_trees: dict[str, KDTree] = {}
        self._pose_trees: dict[str, KDTree] = {}
        self._yz_trees: dict[str, KDTree] = {}
        self._thumb_radius = thumb_radius_mm
        self._joint_pose: tuple[KDTree, dict[str, int]] | None = None

    # -- stage 1: the database -------------------------------------------------------------------

    def tip_tree(self, finger: str) -> KDTree:
        if finger not in self._tip_trees:
            self._tip_trees[finger] = KDTree(self.database[finger].tips)
        return self._tip_trees[finger]

    def pose_tree(self, finger: str) -> KDTree:
        if finger not in self._pose_trees:
            self._pose_trees[finger] = KDTree(self._pose_points(finger))
        return self._pose_trees[finger]

    def _pose_points(self, finger: str) -> np.ndarray:
        """The database's (tip mm, direction × direction_scale_mm) points (n, 6) of one finger."""
        t = self.database[finger]
        return np.hstack([t.tips, t.directions * self.direction_scale_mm])

    def yz_tree(self, finger: str) -> KDTree:
        if finger not in self._yz_trees:
            self._yz_trees[finger] = KDTree(self.database[finger].tips[:, 1:3])
        return self._yz_trees[finger]

    def thumb_radius_mm(self, finger: str) -> float:
        """The y–z search radius for a thumb: given, or 0.15 of the database's typical tip spacing.

        Small, because the slope angle that picks among the candidates barely sees the palm angle:
        the tighter the circle, the more the y–z position decides (about 1 mm at 4000 points).
        """
        if self._thumb_radius is not None:
            return self._thumb_radius
        t = self.database[finger]
        i = self.model._finger_index(finger)
        reach = self.model.finger_lengths[i] + self.model.palm_lengths[self.model.palm_index[i]]
        return float(0.15 * reach * np.max(t.grid.step))

    def lookup(self, finger: str, obs: FingerObservation) -> int:
        """The index of the database point picked for ``obs`` (stage 1 only).

        With the tip's direction measured, the nearest point in position and direction (any finger);
        else, for a thumb with its slope, the paper's y–z circle and closest slope; else the nearest tip.
        """
        return self._search(finger, obs)[0]

    def _search(self, finger: str, obs: FingerObservation) -> tuple[int, np.ndarray]:
        """The database hit and the refinement's starting point (3,) rad.

        With a direction, the start is the inverse-square-distance mean of the hit's nearest neighbours,
        which lies well inside the grid cell; a closer start saves least-squares iterations.
        """
        tip = np.asarray(obs.tip_mm, dtype=float)
        table = self.database[finger]
        if obs.direction is not None:
            d = np.asarray(obs.direction, dtype=float)
            dist, near = self.pose_tree(finger).query(
                np.hstack([tip, d * self.direction_scale_mm]), k=self._NEIGHBOURS
            )
            return _weighted_start(table.params, dist, near)
        if finger in THUMBS and obs.slope_rad is not None:
            near = self.yz_tree(finger).query_ball_point(
                tip[1:3], self.thumb_radius_mm(finger), return_sorted=False
            )
            if not near:
                _, near = self.yz_tree(finger).query(tip[1:3], k=min(16, len(table)))
                near = np.atleast_1d(near)
            near = np.asarray(near)
            # Slope first, as the paper does; the 3D distance (< 1e4 mm) breaks ties of slope within 0.5°.
            dslope = np.abs(line_angle_diff(table.slopes[near], obs.slope_rad))
            dist = np.linalg.norm(table.tips[near] - tip, axis=1)
            key = np.round(dslope / math.radians(0.5)) * 1e4 + np.minimum(dist, 9999.0)
            index = int(near[np.argmin(key)])
            return index, table.params[index]
        _, index = self.tip_tree(finger).query(tip)
        return int(index), table.params[index]

    def _search_posed(
        self, fingers: list[str], observations: Mapping[str, FingerObservation]
    ) -> list[tuple[int, np.ndarray]]:
        """:meth:`_search` of fingers whose direction is measured, with one query of a tree that holds
        every finger's (tip, direction), told apart by a last coordinate far beyond any pose distance
        (so each query point's neighbours are its own finger's, at the same distances)."""
        if self._joint_pose is None:
            parts, offsets = [], {}
            n = 0
            for i, f in enumerate(FINGERS):
                points = self._pose_points(f)
                parts.append(np.hstack([points, np.full((len(points), 1), i * self._LABEL_MM)]))
                offsets[f] = n
                n += len(points)
            self._joint_pose = (KDTree(np.vstack(parts)), offsets)
        tree, offsets = self._joint_pose
        q = np.empty((len(fingers), 7))
        for k, f in enumerate(fingers):
            obs = observations[f]
            q[k, :3] = np.asarray(obs.tip_mm, dtype=float)
            q[k, 3:6] = np.asarray(obs.direction, dtype=float) * self.direction_scale_mm
            q[k, 6] = FINGERS.index(f) * self._LABEL_MM
        dists, nears = tree.query(q, k=self._NEIGHBOURS)
        return [
            _weighted_start(self.database[f].params, dist, near - offsets[f])
            for f, dist, near in zip(fingers, dists, nears, strict=True)
        ]

    # -- the whole hand --------------------------------------------------------------------------

    def map_hand(self, observations: Mapping[str, FingerObservation]) -> HandFit:
        """Map the observed fingers (any subset of F1..F6) to a configuration and per-finger fits."""
        t0 = time.perf_counter()
        hits, starts = self._lookup_hand(observations)
        t1 = time.perf_counter()
        fits = self._fit_reachable(hits, starts, observations)
        t2 = time.perf_counter()
        for name in FINGERS:
            if name not in fits:
                fits[name] = _missing_fit(name)
        palm = self._palm_angles(fits)
        config = HandConfig(
            palm,
            np.array([fits[f].phi for f in FINGERS]),
            np.array([fits[f].theta for f in FINGERS]),
        )
        timings = {"lookup_ms": (t1 - t0) * 1e3, "refine_ms": (t2 - t1) * 1e3}
        return HandFit(config, fits, np.isfinite(palm), timings)

    def _lookup_hand(
        self, observations: Mapping[str, FingerObservation]
    ) -> tuple[dict[str, int], dict[str, np.ndarray]]:
        """The database hit of every finger with a finite measured tip: its row index, and the (3,)
        (φ_P, φ_F, θ_F) rad the refinement starts from. Fingers with a direction share one query."""
        hits: dict[str, int] = {}
        starts: dict[str, np.ndarray] = {}
        seen = [
            name
            for name in FINGERS
            if (obs := observations.get(name)) is not None
            and obs.tip_mm is not None
            and np.all(np.isfinite(obs.tip_mm))
        ]
        posed = [name for name in seen if observations[name].direction is not None]
        if len(posed) > 1:  # every finger with a direction in one query
            for name, got in zip(posed, self._search_posed(posed, observations), strict=True):
                hits[name], starts[name] = got
        for name in seen:
            if name not in hits:
                hits[name], starts[name] = self._search(name, observations[name])
        return hits, starts

    def _solve_hand(
        self,
        active: list[str],
        hits: dict[str, int],
        starts: dict[str, np.ndarray],
        observations: Mapping[str, FingerObservation],
    ) -> tuple[np.ndarray, np.ndarray]:
        """The (k, 3) (φ_P, φ_F, θ_F) rad of the ``active`` fingers and their (k, 3) mm tips in the hand
        frame: refined together (they share the palm angles), or the database hits as they are."""
        if self.refine:
            start = np.array([starts[f] for f in active])
            return _HandProblem(self, active, observations).solve(start)
        fitted = np.array([self.database[f].params[hits[f]] for f in active])  # (k, 3)
        tips = np.array([self.database[f].tips[hits[f]] for f in active])
        return fitted, tips

    def _fit_reachable(
        self,
        hits: dict[str, int],
        starts: dict[str, np.ndarray],
        observations: Mapping[str, FingerObservation],
    ) -> dict[str, FingerFit]:
        """The fits of the looked-up fingers: solved together, the worst dropped as unreachable while its
        residual exceeds ``max_residual_mm``, the rest refitted without it."""
        fits: dict[str, FingerFit] = {}
        active = [f for f in FINGERS if f in hits]
        while active:
            fitted, tips = self._solve_hand(active, hits, starts, observations)
            measured = np.array([np.asarray(observations[f].tip_mm, float) for f in active])
            residuals = np.linalg.norm(tips - measured, axis=1)
            worst = int(np.argmax(residuals))
            if residuals[worst] <= self.max_residual_mm:
                for k, name in enumerate(active):
                    fits[name] = self._reached_fit(name, hits[name], fitted[k], tips[k], float(residuals[k]))
                break
            # A finger the hand cannot reach must not drag the palm angle it shares: drop it, refit the rest.
            name = active.pop(worst)
            fits[name] = self._unreachable_fit(name, hits[name], tips[worst], float(residuals[worst]))
        return fits

    def _reached_fit(
        self, name: str, hit: int, fitted: np.ndarray, tip: np.ndarray, residual: float
    ) -> FingerFit:
        """The fit of a reached finger from its (3,) (φ_P, φ_F, θ_F) rad, its (3,) mm tip and residual (mm)."""
        quality = "good" if residual <= self.good_residual_mm else "poor"
        return FingerFit(
            name,
            True,
            float(fitted[2]),
            float(fitted[1]),
            float(fitted[0]),
            tip,
            residual,
            quality,
            "",
            self.database[name].params[hit],
            hit,
        )

    def _unreachable_fit(self, name: str, hit: int, tip: np.ndarray, residual: float) -> FingerFit:
        """The fit of a finger whose nearest reachable (3,) mm tip is ``residual`` mm off: no angles."""
        return FingerFit(
            name,
            False,
            math.nan,
            math.nan,
            math.nan,
            tip,
            residual,
            "unreachable",
            f"the nearest reachable tip is {residual:.1f} mm from the measured one "
            f"(limit {self.max_residual_mm:.1f} mm)",
            self.database[name].params[hit],
            hit,
        )

    def _palm_angles(self, fits: dict[str, FingerFit]) -> np.ndarray:
        """(3,) rad each palm actuator's angle: the median over the reached fingers it carries (NaN if none)."""
        palm = np.full(3, np.nan)
        for j, pname in enumerate(PALM):
            carried = [fits[f].palm for f in self.model.geometry.fingers_on(pname) if fits[f].ok]
            if carried:
                palm[j] = float(np.median(carried))
        return palm


def _missing_fit(name: str) -> FingerFit:
    """The fit of a finger without a measured tip."""
    return FingerFit(
        name,
        False,
        math.nan,
        math.nan,
        math.nan,
        np.full(3, np.nan),
        math.nan,
        "missing",
        "no fingertip measured",
    )


class _ArcScatter:
    """The centred scatter sums (Σu², Σw², Σuw) of a unit-length arc's ``SLOPE_SAMPLES`` centreline
    points in its own bending plane (u across, w along the straight axis), tabulated against θ.

    Linear interpolation on this grid (π/16384 apart) is within about 1e-8 of the sums themselves.
    """

    def __init__(self, n: int = 32769) -> None:
        self.theta = np.linspace(-np.pi, np.pi, n)
        frac = np.linspace(0.0, 1.0, SLOPE_SAMPLES)
        # the point at arc length s of a unit arc bent by θ: the tip of a segment of length s bent by θ·s
        p = arc_offset(self.theta[:, None] * frac, frac)  # (n, SLOPE_SAMPLES, 3)
        u, w = p[..., 0], p[..., 2]
        u -= u.mean(axis=1, keepdims=True)
        w -= w.mean(axis=1, keepdims=True)
        self.suu, self.sww, self.suw = (u * u).sum(1), (w * w).sum(1), (u * w).sum(1)


_ARC = _ArcScatter()


class _HandProblem:
    """The least-squares problem of all observed fingers at once.

    Unknowns ``x`` = [φ_P of each palm actuator that carries an observed finger, then φ_F, θ_F of each
    observed finger] (rad). The fingers of one palm actuator share its angle, which is what ties, say, the
    four long fingers' arching together. The residual takes a batch of parameter vectors, so the
    finite-difference Jacobian costs one evaluation.
    """

    _STEP = 1e-7
    _REUSE_RAD = 0.005

    def __init__(self, mapper: HandMapper, fingers: list[str], observations: Mapping[str, FingerObservation]):
        m = mapper.model
        idx = np.array([FINGERS.index(f) for f in fingers])
        palms = sorted({int(m.palm_index[i]) for i in idx})
        self.n_palm = len(palms)
        self.palm_of = np.array([palms.index(int(m.palm_index[i])) for i in idx])  # (k,) into active palms
        self.palm_col = self.palm_of  # column of x holding each finger's palm angle
        pm = m.palm_mounts[m.palm_index[idx]]  # (k, 4, 4): each finger's palm actuator
        fm = m.finger_mounts[idx]
        # C-ordered float copies: the compiled residual takes one array layout
        c = np.ascontiguousarray
        self.palm_r, self.palm_t, self.palm_len = (
            c(pm[:, :3, :3]),
            c(pm[:, :3, 3]),
            c(m.palm_lengths[m.palm_index[idx]]),
        )
        self.mount_r, self.mount_t, self.lengths = (
            c(fm[:, :3, :3]),
            c(fm[:, :3, 3]),
            c(m.finger_lengths[idx], float),
        )
        self.target = np.array([np.asarray(observations[f].tip_mm, float) for f in fingers])  # (k, 3)
        # a direction the refinement gives no weight (a finger's refine_direction_scale_mm of 0) is left
        # out of the residual: it chose the start in the lookup, and its rows would all be zero
        weights = [mapper.refine_direction_scale_mm.get(f, mapper.direction_scale_mm) for f in fingers]
        dirs = [observations[f].direction if w > 0 else None for f, w in zip(fingers, weights, strict=True)]
        self.dir_fingers = np.array([k for k, d in enumerate(dirs) if d is not None], dtype=np.intp)
        self.dir_target = np.array([np.asarray(d, float) for d in dirs if d is not None]).reshape(-1, 3)
        slopes = [observations[f].slope_rad if f in THUMBS else None for f in fingers]
        self.slope_k = np.array([k for k, s in enumerate(slopes) if s is not None], dtype=np.intp)
        self.slope_target = np.array([s for s in slopes if s is not None], dtype=float)
        self.dir_scale = np.array([weights[k] for k in self.dir_fingers], dtype=float)
        self.slope_scale = mapper.slope_scale_mm
        bounds = m.finger_bounds[idx]  # (k, 3, 2)
        palm_bounds = np.array([bounds[list(self.palm_of).index(a), 0] for a in range(self.n_palm)])
        self.lo = np.concatenate([palm_bounds[:, 0], bounds[:, 1:, 0].ravel()])
        self.hi = np.concatenate([palm_bounds[:, 1], bounds[:, 1:, 1].ravel()])

    def residuals_batch(self, xs: np.ndarray) -> np.ndarray:
        """Residual vectors (B, R) for parameter vectors (B, n): tips − targets (mm), then the measured
        directions' differences × ``direction_scale_mm``, then the thumbs' slope differences ×
        ``slope_scale_mm``. Compiled (:func:`kinematics.kernels.hand_residuals`): the problem is tiny, so
        as numpy array calls its cost was the number of calls, a dozen evaluations per frame."""
        return hand_residuals(
            np.ascontiguousarray(xs, dtype=float),
            self.n_palm,
            self.palm_col,
            self.lengths,
            self.mount_t,
            self.mount_r,
            self.palm_r,
            self.palm_t,
            self.palm_len,
            self.target,
            self.dir_fingers,
            self.dir_target,
            self.dir_scale,
            self.slope_k,
            self.slope_target,
            self.slope_scale,
            _ARC.theta,
            _ARC.suu,
            _ARC.sww,
            _ARC.suw,
        )

    def solve(self, db: np.ndarray) -> np.ndarray:
        """Refined parameters (k, 3) (φ_P, φ_F, θ_F) and tips (k, 3) mm, from the database hits ``db`` (k, 3)."""
        # Start each palm angle at the mean of its fingers' database hits (np.median costs more than
        # a whole residual on arrays this small).
        palm0 = np.bincount(self.palm_of, db[:, 0], self.n_palm) / np.bincount(
            self.palm_of, None, self.n_palm
        )
        x0 = np.clip(np.concatenate([palm0, db[:, 1:].ravel()]), self.lo, self.hi)
        eye = np.eye(len(x0)) * self._STEP

        last: list[np.ndarray] = [np.full_like(x0, np.nan), np.empty(0)]

        def fun(x: np.ndarray) -> np.ndarray:
            last[0], last[1] = x, self.residuals_batch(x[None])[0]
            return last[1]

        held: list[np.ndarray] = []  # [x where the Jacobian was taken, the Jacobian]

        def jac(x: np.ndarray) -> np.ndarray:
            # Near the point where it was last taken, the Jacobian barely changes; reusing it there makes
            # the last iterations chord steps that cost one residual each and still end on the exact
            # minimum (the residual itself is exact). Far from it, it is taken again.
            if held and np.max(np.abs(x - held[0])) < self._REUSE_RAD:
                return held[1]
            # least_squares asks for the Jacobian where it last evaluated the residual: reuse that too.
            r0 = last[1] if np.array_equal(x, last[0]) else self.residuals_batch(x[None])[0]
            j = ((self.residuals_batch(x + eye) - r0) / self._STEP).T
            held[:] = [x.copy(), j]
            return j

        # Levenberg–Marquardt (MINPACK's lmder) first: the lightest of scipy's methods for a problem this
        # small, called through ``leastsq``, which hands MINPACK our functions as they are (the same
        # iterations as ``least_squares(method="lm")``, whose wrapping cost ~0.5 ms a frame more). Its steps
        # are unbounded, so a solution outside the joint ranges is solved again with the bounded
        # trust-region method, which then ends on the limit the target pushes against.
        tol = dict(xtol=1e-9, ftol=1e-9, gtol=1e-9)
        x = leastsq(fun, x0, Dfun=jac, full_output=True, maxfev=60, **tol)[0]
        if np.any(x < self.lo) or np.any(x > self.hi):
            x = least_squares(
                fun, x0, jac=jac, bounds=(self.lo, self.hi), method="trf", x_scale="jac", max_nfev=60, **tol
            ).x
        out = np.empty((len(db), 3))
        out[:, 0] = x[: self.n_palm][self.palm_of]
        out[:, 1:] = x[self.n_palm :].reshape(-1, 2)
        if not np.array_equal(x, last[0]):
            fun(x)
        k = len(self.lengths)
        return out, last[1][: 3 * k].reshape(k, 3) + self.target

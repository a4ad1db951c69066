"""Coordinate transmission: per-view fingertip detections → labelled 3D fingertips in the hand frame.

Every view measures two hand axes of a tip (its ``u_axis`` and ``v_axis``, scaled by ``mm_per_px``), the
paper's pixel/length calibration. Two views whose axes share exactly one axis and together cover x, y, z
give a 3D candidate wherever a detection in one agrees with a detection in the other on the shared axis.
A candidate is then checked against every view: the views holding a detection at its projection support
it, and its position is the mean, per axis, of all supporting views. The spread of those values on each
axis (the views' disagreement on their shared axes) is kept as the tip's quality figure.

Labels F1..F6 come from the hand's geometry: each candidate is scored against each finger's reachable
tip set (a KD-tree over the finger's workspace), with the fingers' order across the palm (y) breaking
ties where workspaces overlap, and one optimal assignment (Hungarian) picks the labels.

This is the orthographic model's transmitter (the paper's); a calibration with a pinhole view measures
rays instead of hand axes, and :class:`vision.transmit_rays.RayTransmitter` does the same steps through
triangulation and projection (:func:`vision.transmit_rays.transmitter_for` picks one).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import KDTree

from kinematics.model import HandModel
from kinematics.names import FINGERS
from vision.calib import Calibration, ViewCalib
from vision.detect import Detections
from vision.kernels import support_kernel
from vision.refit_kernels import axis_pair_kernel, merge_kernel, open_water_kernel

_AXIS = {"x": 0, "y": 1, "z": 2}


def view_axes(view: ViewCalib) -> tuple[tuple[int, float], tuple[int, float]]:
    """(axis index, sign) of the view's u and v axes."""
    return (
        (_AXIS[view.u_axis[1]], 1.0 if view.u_axis[0] == "+" else -1.0),
        (_AXIS[view.v_axis[1]], 1.0 if view.v_axis[0] == "+" else -1.0),
    )


@dataclass(frozen=True)
class Tip3D:
    """A labelled fingertip: ``position`` (3,) mm hand frame; ``views`` that support it with their
    detection index; ``disagreement_mm`` the largest spread between views on any axis; ``axes_seen`` how
    many views measured each axis (3,)."""

    finger: str
    position: np.ndarray
    views: dict[str, int]
    disagreement_mm: float
    axes_seen: np.ndarray


class TipPrior:
    """Each finger's reachable fingertips (and tip directions), sampled on a grid of its (φ_P, φ_F, θ_F),
    as KD-trees: how far a measured tip (mm), or tip and direction, is from what the finger can do."""

    #: mm per rad of direction in :meth:`pose_distance`
    DIRECTION_MM = 30.0

    def __init__(self, model: HandModel, per_axis: tuple[int, int, int] = (24, 15, 50)) -> None:
        self.model = model
        self.trees: dict[str, KDTree] = {}
        self.pose_trees: dict[str, KDTree] = {}
        self.y_ref: dict[str, float] = {}
        labelled, labelled_pose = [], []
        for i, f in enumerate(FINGERS):
            b = model.finger_bounds[i]
            axes = [np.linspace(lo, hi, n) for (lo, hi), n in zip(b, per_axis, strict=True)]
            grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
            tips, dirs = model.finger_tips(f, grid)
            self.trees[f] = KDTree(tips)
            self.pose_trees[f] = KDTree(np.hstack([tips, dirs * self.DIRECTION_MM]))
            self.y_ref[f] = float(np.median(tips[:, 1]))
            label = np.full((len(tips), 1), i * self._LABEL_MM)
            labelled.append(np.hstack([tips, label]))
            labelled_pose.append(np.hstack([tips, dirs * self.DIRECTION_MM, label]))
        # all fingers in one tree, told apart by a last coordinate far larger than any hand distance:
        # the nearest point to (p, i · label) is finger i's, so one query serves every finger at once
        self._all = KDTree(np.vstack(labelled))
        self._all_pose = KDTree(np.vstack(labelled_pose))

    #: the fourth coordinate's step between fingers in the joint tree (mm)
    _LABEL_MM = 1e4

    def distance(self, finger: str, points: np.ndarray) -> np.ndarray:
        """Distances (N,) mm from tips (N, 3) to the finger's reachable tips."""
        d, _ = self.trees[finger].query(np.atleast_2d(points))
        return np.asarray(d)

    def distances(self, points: np.ndarray, max_mm: float = np.inf) -> np.ndarray:
        """Distances (6, N) mm from tips (N, 3) to each finger's reachable tips (F1..F6), a query per
        finger's tree; ``inf`` where farther than ``max_mm`` (a bound makes the search of far points cheap).
        The joint tree gives the same distances (its fourth coordinate differs by exactly 0 within a
        finger) but searched the bounded ball in four dimensions at 1.7 times the cost of six queries."""
        p = np.atleast_2d(np.asarray(points, float))
        out = np.empty((len(FINGERS), len(p)))
        for i, f in enumerate(FINGERS):
            out[i] = self.trees[f].query(p, distance_upper_bound=max_mm)[0]
        return out

    def finger_distances(self, fingers: list[str], tips: np.ndarray) -> np.ndarray:
        """Distances (K,) mm of tips (K, 3), each from its own finger's reachable tips, in one query."""
        q = np.empty((len(fingers), 4))
        q[:, :3] = tips
        q[:, 3] = [FINGERS.index(f) * self._LABEL_MM for f in fingers]
        d, _ = self._all.query(q)
        return np.asarray(d)

    def pose_distances(self, fingers: list[str], tips: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """:meth:`pose_distance` (K,) of tips (K, 3) with unit directions (K, 3), each for its own finger,
        in one query."""
        q = np.empty((len(fingers), 7))
        q[:, :3] = tips
        q[:, 3:6] = np.asarray(directions) * self.DIRECTION_MM
        q[:, 6] = [FINGERS.index(f) * self._LABEL_MM for f in fingers]
        d, _ = self._all_pose.query(q)
        return np.asarray(d)

    def directions_near(self, finger: str, tip: np.ndarray, radius_mm: float = 3.0) -> np.ndarray:
        """The unit tip directions (K, 3) of the finger's reachable poses whose tips lie within
        ``radius_mm`` of ``tip`` (3,) (K may be 0)."""
        idx = self.trees[finger].query_ball_point(np.asarray(tip, float), radius_mm)
        return self.pose_trees[finger].data[idx, 3:6] / self.DIRECTION_MM

    def pose_distance(self, finger: str, tip: np.ndarray, direction: np.ndarray) -> float:
        """Distance of a tip (3,) with its unit direction (3,) from the finger's reachable (tip, direction)."""
        d, _ = self.pose_trees[finger].query(np.hstack([tip, direction * self.DIRECTION_MM]))
        return float(d)


class _Measurements:
    """A frame's per-view measurements as arrays: ``full[view]`` (n, 3) mm with NaN on the axis the view
    does not see; ``axes`` (N, 2) and ``values`` (N, 2) of all detections stacked view by view, and
    ``segments`` [(view, start, stop)] of the views that hold any."""

    def __init__(self, meas: dict[str, list[dict[int, float]]]) -> None:
        self.full: dict[str, np.ndarray] = {}
        axes: list[list[int]] = []
        values: list[list[float]] = []
        self.segments: list[tuple[str, int, int]] = []
        for name, ms in meas.items():
            arr = np.full((len(ms), 3), np.nan)
            for k, m in enumerate(ms):
                for i, v in m.items():
                    arr[k, i] = v
            self.full[name] = arr
            if ms:
                self.segments.append((name, len(axes), len(axes) + len(ms)))
                axes += [list(m) for m in ms]
                values += [list(m.values()) for m in ms]
        self.axes = np.array(axes, dtype=np.intp).reshape(-1, 2)
        self.values = np.array(values, dtype=float).reshape(-1, 2)
        self.seg_start = np.array([a for _, a, _ in self.segments], dtype=np.intp)
        self.seg_stop = np.array([b for _, _, b in self.segments], dtype=np.intp)


class Transmitter:
    """Combines the views' tip detections into labelled 3D tips for one calibration and hand."""

    def __init__(
        self,
        calib: Calibration,
        prior: TipPrior,
        pair_tol_mm: float = 2.5,
        support_tol_mm: float = 2.0,
        reach_tol_mm: float = 3.5,
    ) -> None:
        self.calib = calib
        self.prior = prior
        self.pair_tol = pair_tol_mm
        self.support_tol = support_tol_mm
        self.reach_tol = reach_tol_mm
        names = list(calib.views)
        self._axes = {name: view_axes(view) for name, view in calib.views.items()}
        self.pairs: list[tuple[str, str, int]] = []
        for a, b in itertools.combinations(names, 2):
            ax_a = {i for i, _ in view_axes(calib.views[a])}
            ax_b = {i for i, _ in view_axes(calib.views[b])}
            if len(ax_a & ax_b) == 1 and len(ax_a | ax_b) == 3:
                self.pairs.append((a, b, next(iter(ax_a & ax_b))))

    def transmit(self, det: Detections) -> dict[str, Tip3D]:
        """Labelled 3D tips, for the fingers found (a finger absent from the result was not found)."""
        table = self._measurements(det)
        cands = self._pair_candidates(table)
        if not cands:
            return {}
        supported = self._supported(_merge_duplicates(np.array(cands)), table)
        if not supported:
            return {}
        against = self._contradicted([s[0] for s in supported], [s[1] for s in supported], det)
        cost = self._cost(supported, _owned(supported), against)
        rows, cols = linear_sum_assignment(cost)
        out: dict[str, Tip3D] = {}
        n_c = len(supported)
        for i, j in zip(rows, cols, strict=True):
            if j >= n_c or cost[i, j] >= 1e6:
                continue
            p, views, spread, seen = supported[j]
            out[FINGERS[i]] = Tip3D(FINGERS[i], p, views, spread, seen)
        return out

    def _measurements(self, det: Detections) -> _Measurements:
        """Every view's tip detections as the hand-frame coordinates (mm) on the two axes the view sees."""
        meas: dict[str, list[dict[int, float]]] = {}
        for name, vd in det.views.items():
            meas[name] = []
            if vd.tips:
                # the hand coordinates every tip of the view measures, in one conversion
                view = self.calib.views[name]
                ab = view.to_hand(np.array([t.uv for t in vd.tips], float)).tolist()
                (iu, su), (iv, sv) = self._axes[name]
                meas[name] = [{iu: su * a, iv: sv * b} for a, b in ab]
        return _Measurements(meas)

    def _pair_candidates(self, table: _Measurements) -> list[np.ndarray]:
        """Candidate tips (3,) mm hand frame: every detection of a view paired with every one of another
        view that agrees with it within ``pair_tol`` on the axis the two share."""
        index = {name: s for s, name in enumerate(table.full)}
        pairs = np.array(
            [(index[a], index[b], shared) for a, b, shared in self.pairs if a in index and b in index]
        )
        seg = np.zeros(len(table.full) + 1, np.intp)
        np.cumsum([len(m) for m in table.full.values()], out=seg[1:])
        full = np.concatenate(list(table.full.values())) if table.full else np.zeros((0, 3))
        # every pair of views in one compiled loop (numpy's arithmetic; a dozen array calls per pair were
        # its cost)
        return list(axis_pair_kernel(full, seg, pairs.astype(np.intp).reshape(-1, 3), self.pair_tol))

    def _supported(
        self, merged: list[np.ndarray], table: _Measurements
    ) -> list[tuple[np.ndarray, dict[str, int], float, np.ndarray]]:
        """The candidates that two views or more support on every axis (:meth:`_support`), one for each
        set of supporting detections (the one of least spread)."""
        supported = [self._support(p, table) for p in merged]
        supported = [s for s in supported if len(s[1]) >= 2 and (s[3] > 0).all()]
        # pairings that settled on the same views are one candidate
        unique: dict[tuple[tuple[str, int], ...], tuple[np.ndarray, dict[str, int], float, np.ndarray]] = {}
        for s_ in supported:
            key = tuple(sorted(s_[1].items()))
            if key not in unique or s_[2] < unique[key][2]:
                unique[key] = s_
        return list(unique.values())

    def _cost(
        self,
        supported: list[tuple[np.ndarray, dict[str, int], float, np.ndarray]],
        owned: list[int],
        against: list[int],
    ) -> np.ndarray:
        """The assignment cost (6, n_c + 6) of finger i to candidate j (mm and penalties; 1e6 beyond the
        prior's reach), the last six columns "not found" at 60."""
        n_c = len(supported)
        cost = np.full((len(FINGERS), n_c + len(FINGERS)), 1e6)
        n_views = len(self.calib.views)
        positions = np.array([s_[0] for s_ in supported])
        # (6, n_c) mm, inf beyond the tolerance (the bound keeps the search of far ghosts cheap)
        reach = self.prior.distances(positions, max_mm=float(np.nextafter(self.reach_tol, np.inf)))
        # every finger and candidate at once, the terms added in the same order as one by one
        seen = np.array([len(views) for _, views, _, _ in supported], float)
        y_ref = np.array([self.prior.y_ref[f] for f in FINGERS])
        total = (
            reach
            + 0.15 * np.abs(positions[None, :, 1] - y_ref[:, None])
            + 2.0 * (n_views - seen)
            + 4.0 * (seen - np.array(owned, float))
            + 3.0 * np.array(against, float)
            + np.array([spread for _, _, spread, _ in supported], float)
        )
        cost[:, :n_c] = np.where(reach > self.reach_tol, 1e6, total)
        for i in range(len(FINGERS)):
            cost[i, n_c + i] = 60.0  # "not found"
        return cost

    def _contradicted(
        self, points: list[np.ndarray], supports: list[dict[str, int]], det: Detections
    ) -> list[int]:
        """For each candidate (3,) mm of ``points``, how many views without a detection of it (not in its
        ``supports``) show open water where it would be: nothing there to hide a tip, so no tip there
        either (the negative evidence that exposes ghosts). Each view projects all candidates at once."""
        counts = [0] * len(points)
        if not points:
            return counts
        pts = np.array(points)
        out = np.zeros(len(points), np.intp)
        for name, vd in det.views.items():
            if vd.body is None or vd.marker is None:
                continue
            uvs = np.rint(self.calib.views[name].project(pts)).astype(np.intp)
            skip = np.array([name in s for s in supports], dtype=np.bool_)
            # the 5 × 5 windows looked at in one compiled loop (two array calls per candidate were its cost)
            open_water_kernel(vd.body, vd.marker, uvs, skip, out)
        return out.tolist()

    def _support(
        self, p: np.ndarray, table: _Measurements
    ) -> tuple[np.ndarray, dict[str, int], float, np.ndarray]:
        """The views supporting candidate ``p`` (3,) mm and its position from them: in each view the
        detection closest to it within ``support_tol`` (twice, ``p`` re-centred on their per-axis
        median), then the view that disagrees most dropped while that lowers the spread (a ball partly
        hidden in one view pulls its centre). Returns (position, {view: detection}, spread mm, axes
        seen (3,)). Compiled: :func:`vision.kernels.support_kernel`."""
        q, chosen, spread, seen = support_kernel(
            np.asarray(p, float), table.values, table.axes, table.seg_start, table.seg_stop, self.support_tol
        )
        views = {
            name: int(k) for (name, _, _), k in zip(table.segments, chosen.tolist(), strict=True) if k >= 0
        }
        return q, views, float(spread), seen


def _merge_duplicates(pts: np.ndarray) -> list[np.ndarray]:
    """Candidates (n, 3) mm with the duplicates (the same tip found through several view pairs, within
    1 mm) merged into their mean, in order of first appearance: each candidate not yet merged takes every
    one not yet merged within 1 mm of it (itself included). Compiled
    (:func:`vision.refit_kernels.merge_kernel`, numpy's arithmetic: its n² distances and a mean per
    candidate were a few dozen array calls a frame)."""
    return list(merge_kernel(np.ascontiguousarray(pts, dtype=float), 1.0))  # keep distinct pairings apart


def _owned(supported: list[tuple[np.ndarray, dict[str, int], float, np.ndarray]]) -> list[int]:
    """Per candidate, how many of its detections it explains: the candidates taken in turn, each time
    the one with the most detections not yet explained (then the least spread), which explains those.

    A detection explains one tip best: a candidate made of another tip's detections (a ghost of a wrong
    pairing) explains few of the detections it touches. Explained in turn, not each detection given to
    the candidate of most views that holds it: where two neighbours' balls merge in two views, the
    ghost that pairs the merged blob (the nearer finger's) with the farther finger's ball in the other
    views has as many views as the farther finger's true tip, but once the nearer finger's tip has
    explained the merged blob, it is left with the one detection it shares with the true tip, and the
    true tip, with the views only it explains (the top view where both bend ~90 deg), explains that."""
    keys = [set(views.items()) for _, views, _, _ in supported]
    spreads = [s_[2] for s_ in supported]
    owned = [0] * len(supported)
    explained: set[tuple[str, int]] = set()
    left = set(range(len(supported)))
    while left:
        j = max(left, key=lambda i: (len(keys[i] - explained), -spreads[i], -i))
        new = keys[j] - explained
        if not new:
            break
        owned[j] = len(new)
        explained |= new
        left.discard(j)
    return owned

"""Coordinate transmission through any camera model: per-view detections → rays → triangulated, labelled tips.

The orthographic :class:`~vision.transmit.Transmitter` reads two hand axes off each view; a pinhole view
measures no hand axis, only a ray from its (virtual) camera centre. :class:`RayTransmitter` does the same
steps with rays and projections, so it serves either model and a mixed calibration:

* **candidates**: every detection of a view paired with every one of another view (their viewing directions
  at least 25° apart) whose rays pass within ``pair_tol_mm`` of each other: the rays' midpoint;
* **matching** (which detection in which view is the same tip): the candidate is projected into every view
  (``project``); the nearest detection within ``support_tol_mm`` (at the candidate's local scale,
  ``mm_per_px_at``) supports it; the candidate becomes the midpoint of its supporting rays (twice); then
  the view farthest from it is dropped while that lowers the spread (a ball partly hidden in one view pulls
  its centre);
* **labels**: as the orthographic transmitter (reach in each finger's workspace, the order across the palm,
  open water where a candidate would be, one Hungarian assignment);
* **refinement**: each labelled tip moved to the least squares of its reprojection error in pixels
  (:func:`vision.triangulate.refine_points`).

A tip's ``disagreement_mm`` is twice the largest distance, at the tip's scale, between its projection and a
supporting detection: for two views, the gap between their rays (what the orthographic transmitter's spread
on the shared axis is); ``axes_seen`` counts, per hand axis, the views whose ray at the tip is not along it.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from kinematics.names import FINGERS
from vision.ball_refit import Refit, refit_balls, refit_tips
from vision.calib import Calibration, View, ViewCalib
from vision.detect import TIP_REACH_MM, Detections, TipDetection, ViewDetections
from vision.refit_kernels import nearest_kernel, pair_kernel
from vision.transmit import Tip3D, TipPrior, Transmitter
from vision.triangulate import pinhole_tables, ray_distances, ray_midpoints, refine_points

#: the least angle between two views' viewing directions for their rays to be paired
MIN_PAIR_ANGLE_DEG = 25.0
#: a view farther than this (mm at the tip) from where the tip's other views put it is dropped from it
#: after the refit (:meth:`RayTransmitter.transmit`), while three views or more remain
OUTLIER_MM = 0.5
#: a tip of two views farther than this (mm) from its finger's reachable tips is looked for again, and
#: gives way to one of as many views found nearer (:meth:`_Refitting._found_again`): half the mapping's
#: residual limit (4 mm)
DOUBT_MM = 2.0
#: a ray within this cosine of a hand axis does not measure that axis (``axes_seen``)
ALONG_AXIS_COS = 0.8

Supported = tuple[np.ndarray, dict[str, int], float, np.ndarray]


@dataclass(frozen=True)
class _Rays:
    """A frame's detections as rays, per view that holds any: ``views`` [(name, view)], and per view the
    detections' pixels ``uv`` (n, 2), ray points ``origins`` (n, 3) and unit ``dirs`` (n, 3), hand frame."""

    views: list[tuple[str, View]]
    uv: list[np.ndarray]
    origins: list[np.ndarray]
    dirs: list[np.ndarray]

    @cached_property
    def stacked(self) -> tuple[np.ndarray, np.ndarray]:
        """Every view's pixels stacked (M, 2) and each view's bounds in them (S + 1,)."""
        seg = np.zeros(len(self.uv) + 1, np.intp)
        np.cumsum([len(u) for u in self.uv], out=seg[1:])
        return np.concatenate(self.uv) if self.uv else np.zeros((0, 2)), seg

    @cached_property
    def stacked_rays(self) -> tuple[np.ndarray, np.ndarray]:
        """Every view's ray points and directions stacked (M, 3) as :attr:`stacked`'s pixels."""
        if not self.uv:
            return np.zeros((0, 3)), np.zeros((0, 3))
        return np.concatenate(self.origins), np.concatenate(self.dirs)


class _Refitting:
    """The refit and refinement shared by the transmitters of either camera model (needs ``calib``,
    ``prior``, ``pair_tol``, ``support_tol``, ``reach_tol``, ``refit`` and ``_last_err``)."""

    calib: Calibration
    prior: TipPrior
    pair_tol: float
    support_tol: float
    reach_tol: float
    refit: bool
    _last_err: dict[str, dict[str, float]]
    #: whether a tip of two views near its finger's reach is looked for again too (:meth:`_found_again`,
    #: replaced where more views see its ball): off, for its cost. eval-vision --frames 200 --occlusion
    #: --noise: bending outliers over 5 deg 57 -> 52, theta p95 4.83 -> 4.29 deg, the same rate; clean:
    #: p95 0.96 -> 0.93 deg; but +3 ms a clean frame (benchmarks vision, pinhole: a quarter of its frames
    #: hold such a tip, and each search fits a few dozen places); searched only within 6 mm of the tip,
    #: +1.5 ms for one outlier fewer
    search_near_pairs = False

    def _refit_pass(self, tips: dict[str, Tip3D], det: Detections) -> dict[str, Tip3D]:
        """Tips refined on their detections, then on their balls fitted again at the refined tips
        (:func:`vision.ball_refit.refit_tips`); views that disagree dropped; tips of two views placed
        again where more see them (:meth:`_recovered`)."""
        tips = self._refined(tips, det)
        if not self.refit:
            return tips
        tips = self._refined(refit_tips(self.calib, tips, det, self.support_tol), det)
        # a view whose ball is another's, or a fit that slid, stands out once the others agree: the
        # farthest view dropped while it is more than OUTLIER_MM off and three or more remain
        for _ in range(len(self.calib.views) - 2):
            worse = {f: t for f, t in tips.items() if len(t.views) > 2 and t.disagreement_mm > 2 * OUTLIER_MM}
            if not worse:
                break
            fewer = {}
            for f, t in worse.items():
                views = dict(t.views)
                del views[max(views, key=lambda v: self._last_err[f][v])]
                fewer[f] = Tip3D(f, t.position, views, t.disagreement_mm, t.axes_seen)
            tips.update(self._refined(fewer, det))
        weak = [f for f, t in tips.items() if len(t.views) == 2]
        if weak:
            tips.update(self._refined(self._recovered(weak, tips, det), det))
        return self._found_again(tips, det)

    def _found_again(self, tips: dict[str, Tip3D], det: Detections) -> dict[str, Tip3D]:
        """``tips`` with the missing fingers' looked for again from one view's detection
        (:func:`found_alone`), and those of two views farther than :data:`DOUBT_MM` from what the finger
        can reach (all of two views with :attr:`search_near_pairs`). A tip of two views may be a ghost
        (one true detection and another ball's; a finger given the nearest candidate where its ball is
        hidden): it is replaced by what is found when that has more views, or when it lay far and what
        is found, of as many views, lies nearer."""
        far = self._doubtful(tips)
        wanted = [f for f in FINGERS if f not in tips or f in far]
        if not wanted:
            return tips
        # a tip of two views near its finger's reach gives way only to one of more views
        need = {f: 3 if far.get(f, math.inf) <= DOUBT_MM else 2 for f in wanted}
        trusted = {f: t for f, t in tips.items() if f not in far}
        found = self._refined(found_alone(self, need, trusted, det), det)
        now = self._reach_of({f: t for f, t in found.items() if f in far})
        apart = 2.0 * self.calib.marker_radius_mm
        for f, t in found.items():
            old = tips.get(f)
            better = old is None or len(t.views) > len(old.views) or far[f] > DOUBT_MM > now[f]
            if better and _apart(t, tips, apart):
                tips[f] = t
        return tips

    def _doubtful(self, tips: dict[str, Tip3D]) -> dict[str, float]:
        """The tips of two views looked for again, each with its distance (mm) from its finger's
        reachable tips: those farther than :data:`DOUBT_MM` (all with :attr:`search_near_pairs`)."""
        far = self._reach_of({f: t for f, t in tips.items() if len(t.views) == 2})
        return far if self.search_near_pairs else {f: d for f, d in far.items() if d > DOUBT_MM}

    def _reach_of(self, tips: dict[str, Tip3D]) -> dict[str, float]:
        """Each tip's distance (mm) from its finger's reachable tips, in one query."""
        if not tips:
            return {}
        d = self.prior.finger_distances(list(tips), np.array([t.position for t in tips.values()]))
        return dict(zip(tips, d.tolist(), strict=True))

    def _recovered(self, weak: list[str], tips: dict[str, Tip3D], det: Detections) -> dict[str, Tip3D]:
        """Tips seen in two views only, placed again where three views or more see a ball.

        Two views always meet somewhere: a detection of another ball in one of them (its blob merged with
        a neighbour's, its cap too small for the first fit) puts the tip millimetres off, and the refit
        around that place finds the ball in no third view. Each of the two detections' rays is paired
        with every detection of another view it meets (within ``pair_tol``), each such midpoint that the
        finger can reach is refitted in every view (:func:`vision.ball_refit.refit_balls`) and placed on
        its fits' rays (:func:`vision.triangulate.refine_points`); the one most views fit, within
        2 · ``OUTLIER_MM`` of each other, replaces the tip when that is three or more (with its new fits
        as detections). A fit on another tip's ball (within ``TAKEN_MM`` of its detection in that view)
        does not count: where two neighbours' balls merge in two views, the nearer one's ball met the
        farther finger's ray in the other views and made a ghost of three views."""
        cands = self._recovery_candidates(weak, tips, det)
        if not cands:
            return {}
        requests = [
            (view, det.views[name].marker, p)
            for _, p in cands
            for name, view in self.calib.views.items()
            if det.views.get(name) is not None and det.views[name].marker is not None
        ]
        # the masks' outlines as they are (not moved to the image's edges): which place most views see a
        # ball at is a question of a millimetre, and there are many places
        fits = refit_balls(requests, self.calib.marker_radius_mm, 0.5 * self.support_tol)
        obs = _own_fits(cands, [view for view, _, _ in requests], fits, _balls_of_tips(tips, det))
        good = [c for c in range(len(cands)) if len(obs[c]) >= 3]
        if not good:
            return {}
        placed, err_px = refine_points(np.array([cands[c][1] for c in good]), [obs[c] for c in good])
        best = _most_supported([cands[c][0] for c in good], placed, err_px, [obs[c] for c in good])
        found = {f: Tip3D(f, p, {}, math.inf, tips[f].axes_seen) for f, p in best.items()}
        out = refit_tips(self.calib, found, det, self.support_tol)
        return {f: t for f, t in out.items() if len(t.views) >= 3}

    def _recovery_candidates(
        self, weak: list[str], tips: dict[str, Tip3D], det: Detections
    ) -> list[tuple[str, np.ndarray]]:
        """(finger, point (3,) mm) where a ray of a weak tip's detection meets another view's detection's
        within ``pair_tol``, more than 1 mm from the tip and within the finger's reach."""
        cands: list[tuple[str, np.ndarray]] = []
        # every view's rays once (the same for each weak tip's detections)
        rays = {
            other: self.calib.views[other].rays(np.array([x.uv for x in vd.tips], float).reshape(-1, 2))
            for other, vd in det.views.items()
            if vd.tips
        }
        for f in weak:
            t = tips[f]
            for name, k in t.views.items():
                view = self.calib.views[name]
                o, d = view.rays(np.asarray(det.views[name].tips[k].uv, float)[None])
                for other, (ob, db) in rays.items():
                    if other == name:
                        continue
                    for p in _meeting_points(o[0], d[0], ob, db, self.pair_tol):
                        if (
                            np.linalg.norm(p - t.position) > 1.0
                            and self.prior.distance(f, p)[0] <= self.reach_tol
                        ):
                            cands.append((f, p))
        return cands

    def _refined(self, tips: dict[str, Tip3D], det: Detections) -> dict[str, Tip3D]:
        """Each tip moved to the least squares of its reprojection error over its views' detections (the
        errors, mm at the tip per view, kept in ``_last_err``)."""
        names = list(tips)
        obs = [
            [
                (self.calib.views[v], np.asarray(det.views[v].tips[k].uv, float))
                for v, k in tips[f].views.items()
            ]
            for f in names
        ]
        refined, err_px = refine_points(np.array([tips[f].position for f in names]), obs)
        out = {}
        for f, p, o, e in zip(names, refined, obs, err_px, strict=True):
            t = tips[f]
            mm = np.array([_scale_at(v, p) for v, _ in o])  # each view's scale at the tip
            out[f] = Tip3D(f, p, t.views, 2.0 * float((e * mm).max()), t.axes_seen)
            self._last_err[f] = dict(zip(t.views, (e * mm).tolist(), strict=True))
        return out


class RayTransmitter(_Refitting, Transmitter):
    """:class:`~vision.transmit.Transmitter` through the views' rays and projections (any camera model)."""

    def __init__(
        self,
        calib: Calibration,
        prior: TipPrior,
        pair_tol_mm: float = 2.5,
        support_tol_mm: float = 2.0,
        reach_tol_mm: float = 3.5,
        refine: bool = True,
        refit: bool = True,
    ) -> None:
        self.calib = calib
        self.prior = prior
        self.pair_tol = pair_tol_mm
        self.support_tol = support_tol_mm
        self.reach_tol = reach_tol_mm
        self.refine = refine
        self.refit = refit
        self._last_err: dict[str, dict[str, float]] = {}
        cos_min = math.cos(math.radians(MIN_PAIR_ANGLE_DEG))
        self.pairs = [
            (a, b)
            for a, b in itertools.combinations(list(calib.views), 2)
            if abs(float(calib.views[a].look @ calib.views[b].look)) < cos_min
        ]
        pinhole = [name for name, view in calib.views.items() if view.model == "pinhole"]
        self._pinhole = {name: j for j, name in enumerate(pinhole)}
        self._pinhole_tables = pinhole_tables([calib.views[name] for name in pinhole])

    def transmit(self, det: Detections) -> dict[str, Tip3D]:
        """Labelled 3D tips (mm, hand frame), refined on their reprojection error: twice, the second
        time on each ball fitted again in every view with the outline the model projects at the first
        refined tip (:mod:`vision.ball_refit`, :meth:`_Refitting._refit_pass`)."""
        tips = super().transmit(det)
        if not self.refine or not tips:
            return tips
        return self._refit_pass(tips, det)

    def _measurements(self, det: Detections) -> _Rays:  # type: ignore[override]
        views, uvs, origins, dirs = [], [], [], []
        for name, vd in det.views.items():
            if not vd.tips:
                continue
            view = self.calib.views[name]
            uv = np.array([t.uv for t in vd.tips], float).reshape(-1, 2)
            o, d = view.rays(uv)
            views.append((name, view))
            uvs.append(uv)
            origins.append(o)
            dirs.append(d)
        return _Rays(views, uvs, origins, dirs)

    def _pair_candidates(self, table: _Rays) -> list[np.ndarray]:  # type: ignore[override]
        """Midpoints (3,) mm of every pair of rays of two views that pass within ``pair_tol`` mm: each of
        the closest points of two rays ``o + s d`` is where the gap between them is square to both
        directions. Compiled (:func:`vision.refit_kernels.pair_kernel`, numpy's arithmetic: a dozen array
        calls per pair of views were its cost)."""
        index = {name: s for s, (name, _) in enumerate(table.views)}
        pairs = np.array(
            [(index[a], index[b]) for a, b in self.pairs if a in index and b in index], dtype=np.intp
        ).reshape(-1, 2)
        origins, dirs = table.stacked_rays
        return list(pair_kernel(origins, dirs, table.stacked[1], pairs, self.pair_tol))

    def _supported(self, merged: list[np.ndarray], table: _Rays) -> list[Supported]:  # type: ignore[override]
        """The candidates two views or more support on every axis, one per set of supporting detections (the
        one of least spread); all candidates at once."""
        if not merged:
            return []
        p, chosen, spread, seen = self._support_all(np.array(merged), table)
        unique: dict[tuple[tuple[str, int], ...], Supported] = {}
        names = [name for name, _ in table.views]
        # the per-candidate tests on whole arrays at once (a few numpy scalar calls each were most of this)
        good = (np.isfinite(spread) & (seen != 0).all(axis=1)).tolist()
        for j, (row, s_j) in enumerate(zip(chosen.tolist(), spread.tolist(), strict=True)):
            views = {names[s]: k for s, k in enumerate(row) if k >= 0}
            if len(views) < 2 or not good[j]:
                continue
            key = tuple(sorted(views.items()))
            if key not in unique or s_j < unique[key][2]:
                unique[key] = (p[j], views, s_j, seen[j])
        return list(unique.values())

    def _support_all(
        self, p: np.ndarray, table: _Rays
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Candidates (n, 3) mm → their positions (n, 3), chosen detection per view (n, S) (−1: none), spread
        (n,) mm (inf where undetermined) and axes seen (n, 3)."""
        for _ in range(2):
            chosen = self._nearest(p, table)
            o, d, mask = _gather(table, chosen)
            q, ok = ray_midpoints(o, d, mask)
            p = np.where(ok[:, None], q, p)
        dev = np.where(mask, ray_distances(p, o, d), -np.inf)
        spread = np.where(ok, 2.0 * dev.max(axis=1), np.inf)
        # the view farthest from the tip dropped while that lowers the spread (never below two views)
        for _ in range(len(table.views)):
            todo = ok & (spread > 0.5 * self.support_tol) & (mask.sum(axis=1) > 2)
            if not todo.any():
                break
            worst = np.argmax(dev, axis=1)
            rest = mask.copy()
            rest[np.arange(len(p)), worst] = False
            q, ok2 = ray_midpoints(o, d, rest)
            dev2 = np.where(rest, ray_distances(np.where(ok2[:, None], q, p), o, d), -np.inf)
            s2 = np.where(ok2, 2.0 * dev2.max(axis=1), np.inf)
            take = todo & ok2 & (s2 < spread) & (_seen(d, rest) > 0).all(axis=1)
            if not take.any():
                break
            mask[take], p[take], spread[take], dev[take] = rest[take], q[take], s2[take], dev2[take]
            chosen[take, worst[take]] = -1
        return p, chosen, spread, _seen(d, mask)

    def _nearest(self, p: np.ndarray, table: _Rays) -> np.ndarray:
        """Per candidate (n, 3) and view, the detection nearest its projection within ``support_tol`` mm at
        its local scale (n, S), −1 for none. The pinhole views in one compiled call
        (:func:`vision.refit_kernels.nearest_kernel`; numpy's per-view calls on a few dozen candidates were
        their cost), any other view here."""
        chosen = np.full((len(p), len(table.views)), -1, dtype=np.intp)
        ids = np.array([self._pinhole.get(name, -1) for name, _ in table.views], dtype=np.intp)
        uv_all, seg = table.stacked
        nearest_kernel(
            np.ascontiguousarray(p, float), ids, *self._pinhole_tables, uv_all, seg, self.support_tol, chosen
        )
        for s in np.flatnonzero(ids < 0).tolist():
            view = table.views[s][1]
            uv = view.project(p)  # (n, 2), NaN behind the camera
            px = np.linalg.norm(uv[:, None, :] - table.uv[s][None], axis=-1)  # (n, m)
            mm = px * view.mm_per_px_at(p)[:, None]
            k = np.argmin(np.where(np.isnan(mm), np.inf, mm), axis=1)
            best = mm[np.arange(len(p)), k]
            chosen[:, s] = np.where(best < self.support_tol, k, -1)
        return chosen


#: how near (mm at the ball) a refitted ball lies to another tip's detection in its view for it to be that
#: tip's ball (:meth:`_Refitting._recovered`)
TAKEN_MM = 1.0


def _scale_at(view: View, p: np.ndarray) -> float:
    """``view.mm_per_px_at(p)`` (mm per px) at one point ``p`` (3,) mm: an orthographic view's one scale
    read directly (the array its method builds held that number, and a refinement asks a dozen times)."""
    if isinstance(view, ViewCalib):
        return view.mm_per_px
    # PinholeView.mm_per_px_at's arithmetic without its calls: depth (P Rᵀ + t)_z over the mean focal length
    k, _ = view.intrinsics
    return float((p @ view.rotation.T + view.translation)[2] / (0.5 * (k[0, 0] + k[1, 1])))


def _apart(tip: Tip3D, tips: dict[str, Tip3D], min_mm: float) -> bool:
    """Whether ``tip`` lies at least ``min_mm`` from every other finger's of ``tips``: another finger's
    tip of two views may hold the ball found (the search did not trust it), and two fingers are never
    given one ball."""
    return all(
        np.linalg.norm(tip.position - t.position) >= min_mm for g, t in tips.items() if g != tip.finger
    )


def _balls_of_tips(tips: dict[str, Tip3D], det: Detections) -> dict[str, list[tuple[str, np.ndarray]]]:
    """Per view, the (finger, uv (2,) flipped-view px) of every tip's detection there."""
    out: dict[str, list[tuple[str, np.ndarray]]] = {}
    for f, t in tips.items():
        for name, k in t.views.items():
            out.setdefault(name, []).append((f, np.asarray(det.views[name].tips[k].uv, float)))
    return out


def _own_fits(
    cands: list[tuple[str, np.ndarray]],
    views: list[View],
    fits: list[Refit | None],
    taken: dict[str, list[tuple[str, np.ndarray]]],
) -> list[list[tuple[View, np.ndarray]]]:
    """Per candidate (finger, point (3,) mm), its fits [(view, uv (2,) px)] of the requests made for each
    candidate in turn over the same ``views``, but those on another tip's ball (:func:`_anothers`)."""
    per = len(views) // len(cands)
    return [
        [
            (v, fit.uv)
            for v, fit in zip(views[:per], fits[c * per : (c + 1) * per], strict=True)
            if fit is not None and not _anothers(taken, f, v, fit.uv, p)
        ]
        for c, (f, p) in enumerate(cands)
    ]


def _anothers(
    taken: dict[str, list[tuple[str, np.ndarray]]], finger: str, view: View, uv: np.ndarray, p: np.ndarray
) -> bool:
    """Whether ``uv`` (2,) px in ``view`` is another finger's tip's ball (``taken``, of
    :func:`_balls_of_tips`), within :data:`TAKEN_MM` at ``p`` (3,) mm."""
    tol = TAKEN_MM / float(view.mm_per_px_at(p))
    return any(g != finger and np.hypot(*(q - uv)) <= tol for g, q in taken.get(view.name, []))


def _most_supported(
    fingers: list[str], points: np.ndarray, err_px: list[np.ndarray], obs: list[list[tuple[View, np.ndarray]]]
) -> dict[str, np.ndarray]:
    """Per finger, the candidate point (3,) mm seen in the most views (``obs``), the least spread between
    them breaking ties, among those whose views agree within 2 · ``OUTLIER_MM`` (``err_px`` per view, px)."""
    best: dict[str, tuple[tuple[int, float], np.ndarray]] = {}
    for f, p, e, o in zip(fingers, points, err_px, obs, strict=True):
        spread = 2.0 * max(float(e[j]) * float(v.mm_per_px_at(p)) for j, (v, _) in enumerate(o))
        key = (len(o), -spread)
        if spread < 2 * OUTLIER_MM and (f not in best or key > best[f][0]):
            best[f] = (key, p)
    return {f: p for f, (_, p) in best.items()}


def _meeting_points(
    o: np.ndarray, d: np.ndarray, ob: np.ndarray, db: np.ndarray, tol: float
) -> list[np.ndarray]:
    """Midpoints (3,) mm of the ray (``o``, ``d``) (3,) with each of the rays ``ob``, ``db`` (n, 3) that
    passes within ``tol`` mm of it and is not nearly parallel to it."""
    w = o[None] - ob
    c = db @ d
    e, f = w @ d, (db * w).sum(axis=1)
    denom = 1.0 - c * c
    ok = denom > 0.05  # rays at least ~13° apart
    s = np.where(ok, (c * f - e) / np.maximum(denom, 1e-12), 0.0)
    t = np.where(ok, (f - c * e) / np.maximum(denom, 1e-12), 0.0)
    pa, pb = o[None] + s[:, None] * d[None], ob + t[:, None] * db
    gap = np.linalg.norm(pa - pb, axis=1)
    return list(0.5 * (pa + pb)[ok & (gap < tol)])


def _gather(table: _Rays, chosen: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The chosen rays (n, S, 3) origins and directions (zero where none) and the mask (n, S)."""
    n, n_s = chosen.shape
    o, d = np.zeros((n, n_s, 3)), np.zeros((n, n_s, 3))
    mask = chosen >= 0
    for s in range(n_s):
        rows = np.flatnonzero(mask[:, s])
        o[rows, s] = table.origins[s][chosen[rows, s]]
        d[rows, s] = table.dirs[s][chosen[rows, s]]
    return o, d, mask


def _seen(dirs: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """How many of the masked rays (n, S, 3) measure each hand axis (n, 3): those not along it."""
    return ((np.abs(dirs) < ALONG_AXIS_COS) & mask[..., None]).sum(axis=1)


#: the step (mm) along a lone detection's ray at which :func:`found_alone` looks for its ball in the other
#: views, and the farthest (mm at the ball) a fit there may move (half ``support_tol``, as the refit of
#: every tip): a sample lies within half a step of the ball's centre along the ray, and the fit from it
#: reaches the ball
ALONE_STEP_MM = 1.0
ALONE_SHIFT_MM = 1.0


def found_alone(
    tx: _Refitting, need: dict[str, int], tips: dict[str, Tip3D], det: Detections
) -> dict[str, Tip3D]:
    """Tips (mm, hand frame) of the fingers of ``need`` (finger → the fewest views worth finding: 2 for a
    missing finger, 3 to replace a tip of two views) found from one view's detection and the other
    views' ball masks; ``tips`` the fingers' tips trusted as they are.

    A ball the first fits missed in all views but one (its blob merged with another ball's or with an
    object of nearly its colour, its cap fitted with the wrong radius) has no pair of detections to
    meet. Along the ray of each detection no trusted tip explains, every :data:`ALONE_STEP_MM` where a
    finger looked for can reach (:func:`_alone_candidates`), the ball is fitted again in each other view
    whose mask holds something there (:func:`vision.ball_refit.refit_balls`, the outline the model
    projects, from the predicted place); a place where enough views fit, none on a trusted tip's ball,
    is placed on the detection's ray and its fits' (:func:`vision.triangulate.refine_points`), and per
    finger the one most views see (within 2 · ``OUTLIER_MM`` of each other) becomes its tip, refitted in
    every view as any tip (:func:`vision.ball_refit.refit_tips`)."""
    cands = _alone_candidates(tx, need, tips, det)
    if not cands:
        return {}
    taken = _balls_of_tips(tips, det)
    others = _alone_fits(tx, [(p, names) for p, _, names, _ in cands], det, taken)
    # then each place that enough other views fit in the detection's own view too: its ball's size there
    # says how far along the ray it lies (a pinhole view's radius changes with depth), so the lone ray
    # meets no ball at a wrong depth
    least = [min(need[f] for f in c[3]) - 1 for c in cands]
    ask = [c for c, o in enumerate(others) if len(o) >= least[c]]
    own = _alone_fits(tx, [(cands[c][0], [cands[c][1][0]]) for c in ask], det, taken)
    keep, obs = [], []
    for c, o in zip(ask, own, strict=True):
        if o:
            keep.append(c)
            obs.append(o + others[c])
    if not keep:
        return {}
    placed, err_px = refine_points(
        np.array([cands[c][0] for c in keep]), [[(v, fit.uv) for v, fit in o] for o in obs]
    )
    best = _best_places([cands[c][3] for c in keep], placed, err_px, obs, need)
    chosen = _apart_from({f: placed[j] for f, (_, j) in best.items()}, tips, 2.0 * tx.calib.marker_radius_mm)
    found = {f: _tip_of_fits(f, placed[best[f][1]], obs[best[f][1]], det) for f in chosen}
    # refitted at the placed tip as every tip; where that holds fewer than two views, the detection
    # and the fits along the ray stand (refit_tips keeps a tip's detections then)
    out = refit_tips(tx.calib, found, det, tx.support_tol)
    return {
        f: Tip3D(f, t.position, t.views, t.disagreement_mm, _axes_seen(tx.calib, t.views, t.position))
        for f, t in out.items()
    }


def _best_places(
    fingers: list[list[str]],
    placed: np.ndarray,
    err_px: list[np.ndarray],
    obs: list[list[tuple[View, Refit]]],
    need: dict[str, int],
) -> dict[str, tuple[tuple[int, float], int]]:
    """Per finger, the place (its key (views, −spread mm) and index into ``placed`` (n, 3) mm) seen in the
    most views (``obs``), the least spread breaking ties, among the places it can hold (``fingers``) whose
    views agree within 2 · ``OUTLIER_MM`` (``err_px`` per view, px) and number at least ``need[f]``."""
    best: dict[str, tuple[tuple[int, float], int]] = {}
    for j, (fs, e, o) in enumerate(zip(fingers, err_px, obs, strict=True)):
        spread = 2.0 * max(float(e[m]) * float(v.mm_per_px_at(placed[j])) for m, (v, _) in enumerate(o))
        key = (len(o), -spread)
        if spread >= 2 * OUTLIER_MM:
            continue
        for f in fs:
            if len(o) >= need[f] and (f not in best or key > best[f][0]):
                best[f] = (key, j)
    return best


def _alone_fits(
    tx: _Refitting, places: list[tuple[np.ndarray, list[str]]], det: Detections, taken: dict
) -> list[list[tuple[View, Refit]]]:
    """Per place (point (3,) mm, views), the balls fitted there in those views
    (:func:`vision.ball_refit.refit_balls`, shifts up to :data:`ALONE_SHIFT_MM`, the outlines moved to the
    image's edges as :func:`vision.ball_refit.refit_tips` does: against an object of nearly the ball's
    colour the mask's outline strays), but those on a ``taken`` ball (:func:`_balls_of_tips`: no
    trusted tip is a finger looked for, so any of theirs is another's)."""
    views = tx.calib.views
    requests = [(views[n], det.views[n].marker, p) for p, names in places for n in names]
    images = [det.views[n].image for _, names in places for n in names]
    fits = iter(refit_balls(requests, tx.calib.marker_radius_mm, ALONE_SHIFT_MM, images=images))
    out = []
    for p, names in places:
        got = [(views[n], fit) for n in names if (fit := next(fits)) is not None]
        out.append([(v, fit) for v, fit in got if not _anothers(taken, "", v, fit.uv, p)])
    return out


def _tip_of_fits(f: str, p: np.ndarray, fits: list[tuple[View, Refit]], det: Detections) -> Tip3D:
    """Finger ``f``'s tip at ``p`` (3,) mm on its balls' ``fits`` [(view, refit)], each added to its
    view's detections (``det``, in place)."""
    views: dict[str, int] = {}
    for view, fit in fits:
        found = det.views[view.name].tips
        found.append(TipDetection(fit.uv, fit.support, float(np.pi * fit.radius_px**2 * fit.support)))
        views[view.name] = len(found) - 1
    return Tip3D(f, p, views, math.inf, np.zeros(3))


def _alone_candidates(
    tx: _Refitting, need: dict[str, int], tips: dict[str, Tip3D], det: Detections
) -> list[tuple[np.ndarray, tuple[str, int], list[str], list[str]]]:
    """(place (3,) mm, the detection (view, index) on whose ray it lies, the other views whose ball mask
    holds something near its projection, off the trusted tips' balls, and the fingers of ``need`` that
    reach it within ``reach_tol`` and need no more views) along the rays of the detections no tip
    explains (none within a ball's radius of a tip's detection in its view), every
    :data:`ALONE_STEP_MM` within the hand's reach (:data:`vision.detect.TIP_REACH_MM` of its origin).
    Every ray's places are projected into each view at once (a projection per view, not per ray)."""
    taken = _balls_of_tips(tips, det)
    wanted = list(need)
    bound = float(np.nextafter(tx.reach_tol, np.inf))
    r_mm = tx.calib.marker_radius_mm
    pts_all, seeds, owner = [], [], []
    for name, vd in det.views.items():
        view = tx.calib.views[name]
        for k, t in enumerate(vd.tips):
            if not _near_taken(taken.get(name, []), t.uv, r_mm, view):
                owner += [len(seeds)] * len(pts := _ray_samples(view, t.uv))
                pts_all.append(pts)
                seeds.append((name, k))
    if not seeds or not owner:
        return []
    pts, owner = np.concatenate(pts_all), np.array(owner)
    # the fingers looked for only (each tree's bounded query: far points cost little)
    reach = (
        np.array([tx.prior.trees[f].query(pts, distance_upper_bound=bound)[0] for f in wanted])
        <= tx.reach_tol
    )
    live = reach.any(axis=0)
    pts, owner, reach = pts[live], owner[live], reach[:, live]
    seed_look = np.array([tx.calib.views[n].look for n, _ in seeds]).reshape(-1, 3)[owner]
    cos_min = math.cos(math.radians(MIN_PAIR_ANGLE_DEG))
    names = [n for n, vd in det.views.items() if vd.marker is not None]
    # per view: whether its mask holds something at each place, the view far enough from the ray's own
    hits = np.array(
        [
            (np.abs(seed_look @ tx.calib.views[n].look) < cos_min)
            & _mask_near(tx.calib.views[n], det.views[n], pts, r_mm, taken.get(n, []))
            for n in names
        ]
    ).reshape(len(names), len(pts))
    # the fingers each place would serve: in reach, and seen in as many views as they need
    serve = reach & (1 + hits.sum(axis=0)[None] >= np.array([need[f] for f in wanted])[:, None])
    out: list[tuple[np.ndarray, tuple[str, int], list[str], list[str]]] = []
    for j in np.flatnonzero(serve.any(axis=0)).tolist():
        seen = [n for n, hit in zip(names, hits[:, j].tolist(), strict=True) if hit]
        fingers = [f for f, ok in zip(wanted, serve[:, j].tolist(), strict=True) if ok]
        out.append((pts[j], seeds[owner[j]], seen, fingers))
    return out


def _near_taken(taken: list[tuple[str, np.ndarray]], uv: np.ndarray, radius_mm: float, view: View) -> bool:
    """Whether ``uv`` (2,) px lies within a ball's radius of a tip's detection (``taken`` of its view),
    at the scale of the view's centre of the hand (the radius in px is only a guard against the same ball)."""
    if not taken:
        return False
    tol = radius_mm / float(np.atleast_1d(view.mm_per_px_at(np.zeros((1, 3))))[0])
    return any(float(np.hypot(*(q - uv))) <= tol for _, q in taken)


def _ray_samples(view: View, uv: np.ndarray) -> np.ndarray:
    """Points (M, 3) mm every :data:`ALONE_STEP_MM` along the ray of pixel ``uv`` (2,) px, inside the
    sphere of :data:`vision.detect.TIP_REACH_MM` about the hand's origin (none if it misses it)."""
    o, d = view.rays(np.asarray(uv, float)[None])
    o, d = o[0], d[0]
    b = float(o @ d)
    disc = b * b - float(o @ o) + TIP_REACH_MM**2
    if disc <= 0.0:
        return np.zeros((0, 3))
    s = np.arange(-b - math.sqrt(disc), -b + math.sqrt(disc), ALONE_STEP_MM)
    s = s[s > 0.0] if view.model == "pinhole" else s  # a camera centre: only in front of it
    return o[None] + s[:, None] * d[None]


def _mask_near(
    view: View, vd: ViewDetections, pts: np.ndarray, radius_mm: float, taken: list[tuple[str, np.ndarray]]
) -> np.ndarray:
    """Per point (M, 3) mm, whether the view's ball mask (``vd.marker`` (h, w) bool) is set at its
    projection or half a ball's radius from it on either side, across or down (a cap's centre may lie on
    its occluder), and the projection is over :data:`TAKEN_MM` from every ``taken`` ball of the view
    (a fit from there is another tip's), (M,)."""
    mask = vd.marker
    assert mask is not None
    uv = view.project(pts)
    scale = np.asarray(view.mm_per_px_at(pts), float)
    r = 0.5 * radius_mm / scale
    h, w = mask.shape
    hit = np.zeros(len(pts), np.bool_)
    for du, dv in ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)):
        q = uv + np.stack([du * r, dv * r], axis=1)
        ok = np.isfinite(q).all(axis=1)
        u = np.where(ok, np.rint(q[:, 0]), -1).astype(np.intp)
        v = np.where(ok, np.rint(q[:, 1]), -1).astype(np.intp)
        inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
        hit[inside] |= mask[v[inside], u[inside]]
    for _, q in taken:
        hit &= np.hypot(*(uv - q).T) * scale > TAKEN_MM
    return hit


def _apart_from(best: dict[str, np.ndarray], tips: dict[str, Tip3D], min_mm: float) -> dict[str, np.ndarray]:
    """``best`` (finger → place (3,) mm) without the places within ``min_mm`` of a found tip (the same ball)
    and, of two fingers' places within it of each other, the one farther from its finger's tips dropped
    later by the caller's refit; here the first kept (the fingers' order)."""
    out: dict[str, np.ndarray] = {}
    for f, p in best.items():
        others = [t.position for t in tips.values()] + list(out.values())
        if all(float(np.linalg.norm(p - q)) >= min_mm for q in others):
            out[f] = p
    return out


def _axes_seen(calib: Calibration, views: dict[str, int], p: np.ndarray) -> np.ndarray:
    """How many of ``views`` measure each hand axis (3,) at ``p`` (3,) mm: those whose line of sight there
    is not along it (``ALONG_AXIS_COS``)."""
    dirs = []
    for name in views:
        view = calib.views[name]
        d = p - view.center if view.model == "pinhole" else view.look
        dirs.append(d / max(float(np.linalg.norm(d)), 1e-12))
    return (np.abs(np.array(dirs).reshape(-1, 3)) < ALONG_AXIS_COS).sum(axis=0)


class OrthoTransmitter(_Refitting, Transmitter):
    """The paper's :class:`~vision.transmit.Transmitter` (axis reading, orthographic views), its tips then
    refined and their balls fitted again as :class:`RayTransmitter`'s (``refit=False``: the paper's tips
    as they are)."""

    def __init__(self, calib: Calibration, prior: TipPrior, refit: bool = True, **tolerances: float) -> None:
        super().__init__(calib, prior, **tolerances)
        self.refit = refit
        self._last_err = {}

    def transmit(self, det: Detections) -> dict[str, Tip3D]:
        tips = super().transmit(det)
        if not self.refit or not tips:
            return tips
        return self._refit_pass(tips, det)


def transmitter_for(calib: Calibration, prior: TipPrior) -> Transmitter:
    """The transmitter of a calibration: the paper's axis reading where every view is orthographic (its
    figures are the baseline; then refined and refitted, :class:`OrthoTransmitter`), rays and
    triangulation where any view is pinhole."""
    if calib.models == {"orthographic"}:
        return OrthoTransmitter(calib, prior)
    return RayTransmitter(calib, prior)


__all__ = ["OrthoTransmitter", "RayTransmitter", "transmitter_for"]

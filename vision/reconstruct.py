"""The per-frame pipeline: composite frame → detections → 3D fingertips, directions, thumb slopes → angles.

Stages (timed per frame, ms): ``check`` (size, black, saturated, truncated), ``detect`` (the
:class:`~vision.detect.Detector`), ``transmit`` (labelled 3D tips: :mod:`vision.transmit` for orthographic views, triangulated
through any camera model by :mod:`vision.transmit_rays`), ``boundary``
(tip directions and thumb slopes from the side boundaries, :mod:`vision.boundary`), ``mapping`` (the
workspace mapping and refinement of :mod:`kinematics.mapping`).

A frame is **reconstructed** (``FrameRecord.ok``, :mod:`vision.frame_record`) when all six fingers are: a finger is ok when its tip
was found in at least two views whose measurements agree within ``max_disagreement_mm`` and the mapping
explains it within the mapper's residual limit (``max_residual_mm``); the three palm angles then follow.
Anything less is a failure with its reason, per finger and for the frame; the pipeline never raises on a
bad frame.
"""

from __future__ import annotations

import math
import time

import cv2
import numpy as np

from kinematics import kernels as kinematics_kernels
from kinematics.mapping import FingerObservation, HandFit, HandMapper
from kinematics.model import HandConfig, HandModel
from kinematics.names import FINGERS, THUMBS
from kinematics.workspace import WorkspaceDatabase
from vision import kernels as vision_kernels
from vision.boundary import (
    AxisRequest,
    Frame,
    LocalAxis,
    combine_directions_many,
    cross3,
    image_frames,
    local_axes,
    thumb_component,
    thumb_slope,
    thumb_slope_from_component,
    trace_finger,
)
from vision.calib import Calibration
from vision.detect import Detections, Detector
from vision.errors import VisionError
from vision.frame_record import FingerResult, FrameRecord
from vision.learned.select import detector_from_calib
from vision.transmit import Tip3D, TipPrior, Transmitter
from vision.transmit_rays import transmitter_for


def _uncrossed(
    mapper: HandMapper,
    fit: HandFit,
    obs: dict[str, FingerObservation],
    tips: dict[str, Tip3D],
    extras: dict[str, tuple[np.ndarray | None, float | None]],
) -> tuple[HandFit, dict[str, Tip3D], dict[str, tuple[np.ndarray | None, float | None]]]:
    """The hand (``mapper``) mapped again with a finger that the mapping could not explain given a
    neighbour of its kind's observation in exchange, where that explains more fingers: two neighbours
    bent alike whose labels crossed (each tip within its workspace alone, but not together on the palm
    actuator they share: F2 holding F3's tip, F3 a place 5.5 mm from where it can be). Only on a frame
    that failed (a fit that is ok comes back as it is), two mappings at most per failing finger."""
    if fit.ok or len(obs) < 2:
        return fit, tips, extras
    bad = [f for f, ff in fit.fingers.items() if not ff.ok and f in obs]
    best = (sum(ff.ok for ff in fit.fingers.values()), fit, tips, extras)
    for f in bad:
        i = FINGERS.index(f)
        # its neighbours of its kind only: two or fewer mappings more per failing finger
        for g in [FINGERS[j] for j in (i - 1, i + 1) if 0 <= j < len(FINGERS)]:
            if g not in obs or (g in THUMBS) != (f in THUMBS):
                continue
            trial = {**obs, f: obs[g], g: obs[f]}
            got = mapper.map_hand(trial)
            n_ok = sum(ff.ok for ff in got.fingers.values())
            if n_ok > best[0]:
                swapped = {**tips, f: _relabel(tips[g], f), g: _relabel(tips[f], g)}
                best = (n_ok, got, swapped, {**extras, f: extras[g], g: extras[f]})
    return best[1], best[2], best[3]


def _relabel(tip: Tip3D, finger: str) -> Tip3D:
    """``tip`` as finger ``finger``'s."""
    return Tip3D(finger, tip.position, tip.views, tip.disagreement_mm, tip.axes_seen)


def _axis_key(f: str, tip: Tip3D, name: str) -> tuple:
    """The local-axis cache's key of finger ``f``'s tip in view ``name``: the same tip, as measured this
    frame (the cache is cleared for every frame's detections)."""
    return (f, name, *tip.position.tolist())


def _frame_cache(cache: dict[object, object], det: Detections) -> dict[object, object]:
    """The local-axis cache, emptied first when ``det`` is another frame's detections than it holds."""
    if cache.get("frame") is not det:
        cache.clear()
        cache["frame"] = det
    return cache


def _tip_pixels(calib: Calibration, items: list[tuple[str, np.ndarray]]) -> list[np.ndarray]:
    """The pixels (2,) of hand points (3,) mm in views [(view name, point)], one projection per view: the
    same pixels as one by one (``projectPoints`` and the orthographic matrix map each point alone)."""
    out: list[np.ndarray] = [np.zeros(2)] * len(items)
    for name in dict.fromkeys(n for n, _ in items):
        ks = [k for k, (n, _) in enumerate(items) if n == name]
        for k, uv in zip(ks, calib.views[name].project(np.array([items[k][1] for k in ks])), strict=True):
            out[k] = uv
    return out


def check_frame(calib: Calibration, frame: np.ndarray | None) -> str:
    """Why a frame cannot be used (empty when it can): missing, wrong size, black, saturated, truncated."""
    if frame is None:
        return "no image (unreadable or empty frame)"
    try:
        calib.check_frame(frame)
    except VisionError as exc:
        return str(exc)
    h, w = frame.shape[:2]
    # every eighth pixel each way, copied out by OpenCV (numpy on the strided view costs twice as much)
    if h % 8 == 0 and w % 8 == 0:
        small = cv2.resize(frame, (w // 8, h // 8), interpolation=cv2.INTER_NEAREST)
    else:
        small = np.ascontiguousarray(frame[::8, ::8])
    mean = float(small.mean())
    if mean < 12.0:
        return f"black frame (mean level {mean:.0f} of 255): camera covered, lights off or no signal"
    if mean > 240.0:
        return f"saturated frame (mean level {mean:.0f} of 255): exposure too high"
    # a truncated JPEG decodes with its missing rows filled by one flat colour: count the flat rows
    # from the bottom (a whole frame's are not looked at past its last row)
    rows = small.reshape(small.shape[0], -1)
    tail = 0
    while tail < len(rows) and rows[len(rows) - 1 - tail].std() < 0.5:
        tail += 1
    if tail * 8 >= 0.1 * frame.shape[0]:
        return f"truncated frame: the last {tail * 8} rows hold no image data"
    return ""


def direction_from_one_view(
    prior: TipPrior, f: str, tip: np.ndarray, item: tuple[Frame, np.ndarray, float], min_weight: float = 0.3
) -> np.ndarray | None:
    """Where the views do not give a direction together (one saw the finger end-on, one did not see
    it), one view's image direction still says which side the finger points: its plane (through the
    line of sight and the image direction, the finger pointing along the image direction) picks, of
    the directions the finger can have with its tip there (:meth:`TipPrior.directions_near`), the
    one nearest to lying in it. A thumb's tip position alone fits two poses bent opposite ways: this
    is what tells them apart when its slope is a few degrees off. None when the view's axis weighs
    under ``min_weight`` or no reachable pose has its tip near."""
    frame, d2, weight = item
    if weight < min_weight:
        return None
    along = d2[0] * frame.u_vec + d2[1] * frame.v_vec
    normal = cross3(frame.look, along)
    normal /= max(float(np.linalg.norm(normal)), 1e-12)
    dirs = prior.directions_near(f, tip)
    if len(dirs) == 0:
        return None
    # off the plane, and pointing against the image direction, both count against a direction
    score = np.abs(dirs @ normal) - np.minimum(dirs @ along, 0.0)
    return dirs[int(np.argmin(score))]


def _failed(index: int | None, reason: str, timings: dict[str, float]) -> FrameRecord:
    timings["total_ms"] = sum(timings.values())
    return FrameRecord.failed(index, reason, timings)


def _transmit(transmitter: Transmitter, det: Detections) -> dict[str, Tip3D]:
    """The transmitter's tips of ``det``, and the views' images (read by the ball refit) let go: the frame
    is not kept with the record, nor sent back from a reconstruction process."""
    try:
        return transmitter.transmit(det)
    finally:
        for vd in det.views.values():
            vd.image = None


class Reconstructor:
    """Reconstructs hand poses from composite frames of one calibration.

    ``database`` is the workspace database of ``model`` (built here when not given; pass the stored one,
    ``vision.store.load_workspace``, to save the build time). The measured tip directions weigh in the
    mapping as mm of tip error per rad: ``direction_scale_mm`` in the database lookup, which picks the
    pose the refinement starts from (the position alone leaves θ/φ ambiguities of many grid steps), and
    ``long_direction_scale_mm`` / ``thumb_direction_scale_mm`` in the refinement itself. Image
    directions are good to a few degrees, tips to a twentieth of a millimetre, so once the start is in
    the right basin the tips decide: F1–F4 take no weight from their directions in the refinement (a
    near-straight finger's leans toward straight), the thumbs, whose y–z positions pin them less, 2 mm
    (the figures: docs/simulated-camera.md, "The mapping"). ``slope_scale_mm`` likewise for the thumbs'
    skeleton slope (a few degrees off where the thumb is partly hidden; 1 mm, from 3).
    """

    def __init__(
        self,
        calib: Calibration,
        model: HandModel | None = None,
        database: WorkspaceDatabase | None = None,
        detector: Detector | None = None,
        mapper: HandMapper | None = None,
        max_disagreement_mm: float = 2.5,
        use_directions: bool = True,
        use_slopes: bool = True,
        direction_scale_mm: float = 5.0,
        slope_scale_mm: float = 1.0,
        long_direction_scale_mm: float = 0.0,
        thumb_direction_scale_mm: float = 2.0,
    ) -> None:
        self.calib = calib
        self.model = model or HandModel()
        if mapper is None:
            database = database or WorkspaceDatabase.build(self.model)
            refine = {
                f: thumb_direction_scale_mm if f in THUMBS else long_direction_scale_mm for f in FINGERS
            }
            mapper = HandMapper(
                self.model,
                database,
                direction_scale_mm=direction_scale_mm,
                refine_direction_scale_mm=refine,
                slope_scale_mm=slope_scale_mm,
            )
        self.mapper = mapper
        # without one given, the calibration's [detector] table chooses (the colour detector by default)
        self.detector: Detector = detector or detector_from_calib(calib)
        self.prior = TipPrior(self.model)
        self.transmitter = transmitter_for(calib, self.prior)
        self.max_disagreement_mm = max_disagreement_mm
        self.use_directions = use_directions
        self.use_slopes = use_slopes
        rest = self.model.forward(HandConfig.zeros())
        self._rest_bases = rest.bases
        self._thumb_views = {f: self._thumb_view(f) for f in THUMBS}
        # the compiled loops are loaded (or, once after an install, compiled) now, not on the first frame
        vision_kernels.warm_up()
        kinematics_kernels.warm_up()
        self._axis_cache: dict[object, object] = {}
        # per (finger, view): its rest base projected (2,) px
        self._rest_px: dict[tuple[str, str], np.ndarray] = {}
        #: "component" thins the thumb's connected body component; "trace" follows the thumb from its tip
        #: and thins that corridor (slower; α half a degree better, the thumbs' θ no better on eval frames)
        self.slope_method = "component"
        self.all_direction_views = True

    # -- the pipeline ---------------------------------------------------------------------------

    def reconstruct(self, frame: np.ndarray | None, index: int | None = None) -> FrameRecord:
        """Reconstruct one frame (H, W, 3) uint8 BGR; a frame that cannot be used gives ``ok = False``."""
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        problem = check_frame(self.calib, frame)
        timings["check_ms"] = (time.perf_counter() - t0) * 1e3
        if problem:
            return _failed(index, problem, timings)
        assert frame is not None
        try:
            return self._reconstruct(frame, index, timings)
        except Exception as exc:  # one odd frame must not end a run of thousands; its reason is kept
            return _failed(index, f"reconstruction error ({type(exc).__name__}: {exc})", timings)

    def _reconstruct(self, frame: np.ndarray, index: int | None, timings: dict[str, float]) -> FrameRecord:
        t = time.perf_counter()
        det = self.detector.detect(frame, self.calib)
        timings["detect_ms"] = (time.perf_counter() - t) * 1e3
        t = time.perf_counter()
        tips = _transmit(self.transmitter, det)
        if self.use_directions:
            tips = self._resolve_labels(tips, det)
        timings["transmit_ms"] = (time.perf_counter() - t) * 1e3
        t = time.perf_counter()
        obs: dict[str, FingerObservation] = {}
        extras: dict[str, tuple[np.ndarray | None, float | None]] = {}
        self._prefetch_axes(tips, det)
        directions = self._directions(tips, det) if self.use_directions else dict.fromkeys(tips)
        seen = [f for f, d in directions.items() if d is not None]
        if seen:
            plausible = self._plausible_many(
                seen, np.array([tips[f].position for f in seen]), np.array([directions[f] for f in seen])
            )
            for f, good in zip(seen, plausible, strict=True):
                if not good:
                    # a trace that followed another finger: worse than no direction; the best view's
                    # alone may still tell which way the finger points
                    directions[f] = self._one_view_direction(f, tips[f], det)
        for f, tip in tips.items():
            direction = directions[f]
            slope = self._slope(f, tip, det) if (self.use_slopes and f in THUMBS) else None
            extras[f] = (direction, slope)
            obs[f] = FingerObservation(tip.position, direction, slope)
        timings["boundary_ms"] = (time.perf_counter() - t) * 1e3
        t = time.perf_counter()
        fit = self.mapper.map_hand(obs)
        fit, tips, extras = _uncrossed(self.mapper, fit, obs, tips, extras)
        timings["mapping_ms"] = (time.perf_counter() - t) * 1e3
        result = self._assemble(index, fit, tips, extras, det, timings)
        timings["total_ms"] = sum(v for k, v in timings.items() if k != "total_ms")
        return result

    # -- per finger ------------------------------------------------------------------------------

    def _resolve_labels(self, tips: dict[str, Tip3D], det: Detections) -> dict[str, Tip3D]:
        """Where a finger is missing and a neighbour's tip lies in its workspace too, the tip may be the
        missing finger's (its own neighbour hidden): the tip's direction decides which finger can hold it."""
        missing = [f for f in FINGERS if f not in tips]
        for f in missing:
            best: tuple[float, str] | None = None
            for g, tip in tips.items():
                if (g in THUMBS) != (f in THUMBS):
                    continue
                if float(self.prior.distance(f, tip.position)[0]) > self.transmitter.reach_tol:
                    continue
                d_f = self._directions({f: tip}, det)[f]
                d_g = self._directions({g: tip}, det)[g]
                if d_f is None or d_g is None:
                    continue
                s_f = self.prior.pose_distance(f, tip.position, d_f)
                s_g = self.prior.pose_distance(g, tip.position, d_g)
                if s_f + 1.0 < s_g and (best is None or s_g - s_f > best[0]):
                    best = (s_g - s_f, g)
            if best is not None:
                g = best[1]
                tip = tips.pop(g)
                tips[f] = Tip3D(f, tip.position, tip.views, tip.disagreement_mm, tip.axes_seen)
        return tips

    def _axis(self, f: str, tip: Tip3D, det: Detections, name: str) -> LocalAxis | None:
        key = _axis_key(f, tip, name)
        cache = _frame_cache(self._axis_cache, det)
        if key not in cache:
            cache[key] = self._axis_uncached(f, tip, det, name)
        return cache[key]  # type: ignore[return-value]

    def _axis_uncached(self, f: str, tip: Tip3D, det: Detections, name: str) -> LocalAxis | None:
        req = self._axis_request(f, tip, det, name)
        return None if req is None else local_axes([req])[0]

    def _axis_request(
        self, f: str, tip: Tip3D, det: Detections, name: str, uv: np.ndarray | None = None
    ) -> AxisRequest | None:
        """Finger ``f``'s local-axis request in view ``name``; ``uv`` (2,) px: the tip's pixel there, if made."""
        vd = det.views.get(name)
        if vd is None or vd.body is None:
            return None
        view = self.calib.views[name]
        if uv is None:
            uv = view.project(tip.position)
        i = FINGERS.index(f)
        base = self._rest_px.get((f, name))
        if base is None:  # the finger's rest base in this view: fixed, so once
            base = self._rest_px[(f, name)] = view.project(self._rest_bases[i])
        # the annulus's sizes at the tip's own scale (the model's, at the tip: one figure per orthographic view)
        mm = float(view.mm_per_px_at(tip.position))
        return AxisRequest(
            vd.body,
            uv,
            start_px=(self.calib.marker_radius_mm + 1.0) / mm,
            stop_px=(self.calib.marker_radius_mm + 14.0) / mm,
            finger_radius_px=self.model.geometry.fingers[i].radius_mm / mm,
            prior_angle=math.atan2(base[1] - uv[1], base[0] - uv[0]),
            band_px=max(1.5, 1.0 / mm),
        )

    def _prefetch_axes(self, tips: dict[str, Tip3D], det: Detections) -> None:
        """The local axes the boundary stage will ask for (each tip in its direction views, each thumb in
        its slope view), measured in one :func:`~vision.boundary.local_axes` batch into the cache."""
        wanted: list[tuple[str, Tip3D, str]] = []
        for f, tip in tips.items():
            names = self._direction_views(tip, det) if self.use_directions else []
            thumb_view = self._thumb_views.get(f)
            if self.use_slopes and thumb_view is not None and thumb_view in tip.views:
                names = [*names, thumb_view]
            wanted += [(f, tip, name) for name in dict.fromkeys(names)]
        cache = _frame_cache(self._axis_cache, det)
        todo = [
            (f, tip, name, key) for f, tip, name in wanted if (key := _axis_key(f, tip, name)) not in cache
        ]
        uvs = _tip_pixels(self.calib, [(name, tip.position) for _, tip, name, _ in todo])
        keys, reqs = [], []
        for (f, tip, name, key), uv in zip(todo, uvs, strict=True):
            req = self._axis_request(f, tip, det, name, uv)
            if req is None:
                cache[key] = None
            else:
                keys.append(key)
                reqs.append(req)
        for key, axis in zip(keys, local_axes(reqs), strict=True):
            cache[key] = axis

    def _plausible_many(
        self, fingers: list[str], tips: np.ndarray, directions: np.ndarray, max_deg: float = 25.0
    ) -> np.ndarray:
        """Whether each finger can point its tip that way at that place (within ``max_deg``), (K,) bool for
        tips (K, 3) and directions (K, 3): the distance in (tip, direction) to its workspace, less what the
        tip alone accounts for; one KD query for the tips and one for the poses."""
        d_tip = self.prior.finger_distances(fingers, tips)
        d_pose = self.prior.pose_distances(fingers, tips, directions)
        off_rad = np.sqrt(np.maximum(d_pose**2 - d_tip**2, 0.0)) / self.prior.DIRECTION_MM
        return off_rad < np.radians(max_deg)

    def _direction_views(self, tip: Tip3D, det: Detections) -> list[str]:
        """One view per image plane (x–y, x–z, y–z: the hand axis a view looks most along): the one that sees
        the tip's ball most completely. Two views of the same plane (front and back) measure nearly the same
        projection."""
        if self.all_direction_views:
            return list(tip.views)
        best: dict[int, tuple[float, str]] = {}
        for name, k in tip.views.items():
            plane = int(np.argmax(np.abs(self.calib.views[name].look)))
            support = det.views[name].tips[k].support
            if plane not in best or support > best[plane][0]:
                best[plane] = (support, name)
        return [name for _, name in best.values()]

    def _directions(self, tips: dict[str, Tip3D], det: Detections) -> dict[str, np.ndarray | None]:
        """Each tip's 3D direction (3,) unit, or None: its views' local axes combined (all fingers in one
        :func:`~vision.boundary.combine_directions_many`)."""
        wanted: list[tuple[int, str, np.ndarray, LocalAxis]] = []
        for g, (f, tip) in enumerate(tips.items()):
            for name in self._direction_views(tip, det):
                axis = self._axis(f, tip, det, name)
                if axis is not None and axis.weight > 0.05:
                    wanted.append((g, name, tip.position, axis))
        # each image direction at its tip as a plane of hand directions (through the camera centre for a
        # pinhole view): one back-projection per view for all of them
        framed: dict[int, tuple[Frame, np.ndarray]] = {}
        for name in dict.fromkeys(w[1] for w in wanted):
            view = self.calib.views[name]
            ks = [k for k, w in enumerate(wanted) if w[1] == name]
            uv = view.project(np.array([wanted[k][2] for k in ks]))
            got = image_frames(view, uv, np.array([wanted[k][3].direction for k in ks]))
            framed.update(zip(ks, got, strict=True))
        groups: list[list[tuple[Frame, np.ndarray, float]]] = [[] for _ in tips]
        for k, (g, _, _, axis) in enumerate(wanted):
            groups[g].append((*framed[k], axis.weight))
        out: dict[str, np.ndarray | None] = {}
        for (f, tip), got, group in zip(tips.items(), combine_directions_many(groups), groups, strict=True):
            out[f] = None if got is None or got[1] < 0.02 else got[0]
            if out[f] is None and group:
                out[f] = direction_from_one_view(
                    self.prior, f, tip.position, max(group, key=lambda item: item[2])
                )
        return out

    def _one_view_direction(self, f: str, tip: Tip3D, det: Detections) -> np.ndarray | None:
        """The direction of :func:`direction_from_one_view` from the tip's best-weighed local axis (None
        when that is not plausible either)."""
        axes = [
            (n, a) for n in self._direction_views(tip, det) if (a := self._axis(f, tip, det, n)) is not None
        ]
        if not axes:
            return None
        name, axis = max(axes, key=lambda na: na[1].weight)
        view = self.calib.views[name]
        frame, d2 = image_frames(view, view.project(tip.position[None]), axis.direction[None])[0]
        got = direction_from_one_view(self.prior, f, tip.position, (frame, d2, axis.weight))
        return (
            got if got is not None and self._plausible_many([f], tip.position[None], got[None])[0] else None
        )

    def _slope(self, f: str, tip: Tip3D, det: Detections) -> float | None:
        name = self._thumb_views.get(f)
        if name is None or name not in tip.views:
            return None
        vd = det.views.get(name)
        if vd is None or vd.body is None:
            return None
        view = self.calib.views[name]
        i = FINGERS.index(f)
        g = self.model.geometry.fingers[i]
        uv = view.project(tip.position)
        mm = float(view.mm_per_px_at(tip.position))  # the scale at the tip (the model's)
        start = (self.calib.marker_radius_mm + 1.0) / mm
        r_px = g.radius_mm / mm
        length_px = g.length_mm / mm
        axis = self._axis(f, tip, det, name)
        if axis is not None and self.slope_method == "component":
            comp = thumb_component(vd.body, uv, axis.exit_angle, start, r_px, length_px)
            if comp is not None:
                got = thumb_slope_from_component(comp[0], comp[1], view, uv, start, 0.4 * length_px)
                return None if got is None else got[0]
        # the thumb touches another finger in this view: follow it from the tip instead
        prior = view.project(self._rest_bases[i]) - uv
        tr = trace_finger(
            vd.body,
            uv,
            start_px=start,
            finger_radius_px=r_px,
            max_px=length_px + 5.0 / mm,
            step_px=max(2.0, 2.0 / mm),
            prior_angle=float(np.arctan2(prior[1], prior[0])),
        )
        if tr is None:
            return None
        got = thumb_slope(vd.body, view, tr, r_px)
        if got is None or got[1] < 0.4 * length_px:
            return None
        return got[0]

    def _thumb_view(self, f: str) -> str | None:
        """The y–z view (looking along ±x) in which thumb ``f`` is nearest the camera (F5 from the grasp
        side, F6 from the back)."""
        side = 1.0 if self._rest_bases[FINGERS.index(f)][0] > 0 else -1.0
        for name, view in self.calib.views.items():
            look = np.abs(view.look)
            if int(np.argmax(look)) == 0 and float(view.look[0]) * side < 0:
                return name
        return None

    # -- results ---------------------------------------------------------------------------------

    def _assemble(
        self,
        index: int | None,
        fit: HandFit,
        tips: dict[str, Tip3D],
        extras: dict[str, tuple[np.ndarray | None, float | None]],
        det: Detections,
        timings: dict[str, float],
    ) -> FrameRecord:
        fingers: dict[str, FingerResult] = {}
        for f in FINGERS:
            tip = tips.get(f)
            if tip is None:
                fingers[f] = FingerResult.missing(f, "fingertip not found in two views that agree")
            else:
                fingers[f] = self._finger_result(f, fit, tip, *extras.get(f, (None, None)))
        theta = np.array([fingers[f].theta for f in FINGERS])
        phi = np.array([fingers[f].phi for f in FINGERS])
        # the palm angles stand on the fingers that are ok; NaN where the fit could not tell
        palm = np.array(fit.config.palm, dtype=float)
        palm_ok = np.isfinite(palm)
        palm[~palm_ok] = np.nan
        bad = [f for f in FINGERS if not fingers[f].ok]
        failure = "; ".join(f"{f}: {fingers[f].reason}" for f in bad)
        ok = not bad and bool(palm_ok.all())
        if not bad and not ok:
            failure = "palm angles not determined"
        return FrameRecord(
            index, ok, failure, HandConfig(palm, phi, theta), fingers, palm_ok, timings, det, tips
        )

    def _finger_result(
        self, f: str, fit: HandFit, tip: Tip3D, direction: np.ndarray | None, slope: float | None
    ) -> FingerResult:
        """Finger ``f`` of a frame whose tip was found: ok when mapped and its views agree."""
        ff = fit.fingers.get(f)
        ok = bool(ff is not None and ff.ok)
        reason = "" if ok else (ff.reason if ff is not None else "not mapped")
        if ok and tip.disagreement_mm > self.max_disagreement_mm:
            ok, reason = False, f"views disagree by {tip.disagreement_mm:.1f} mm on the tip"
        residual = ff.residual_mm if ff is not None else math.nan
        theta = phi = math.nan
        conf = 0.0
        if ok:
            assert ff is not None
            conf = float(
                min(1.0, len(tip.views) / 3.0)
                * math.exp(-tip.disagreement_mm / 2.0)
                * math.exp(-residual / 2.0)
                * (1.0 if direction is not None else 0.7)
            )
            theta, phi = ff.theta, ff.phi
        return FingerResult(
            f,
            ok,
            theta,
            phi,
            tip.position,
            ff.tip_mm if ff is not None else np.full(3, np.nan),
            direction,
            slope,
            residual,
            tip.disagreement_mm,
            conf,
            tuple(tip.views),
            reason,
        )

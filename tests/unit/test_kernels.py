"""The compiled loops (vision.kernels, kinematics.kernels) against independent references: a drawn
finger of known tangent, a drawn ball of known centre, and the hand model's own forward kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import KDTree

from kinematics import FINGERS, HandModel
from kinematics.mapping import FingerObservation, HandMapper, _HandProblem
from kinematics.slope import line_angle_diff
from kinematics.workspace import WorkspaceDatabase
from vision.boundary import local_axis, trace_finger
from vision.detect import fit_disks
from vision.transmit import Transmitter, _Measurements

MODEL = HandModel()


def finger_mask(tip, psi, kappa, radius, length=80.0, shape=(200, 220), ball=True):
    """A (h, w) bool mask of a tube of ``radius`` px around a circular arc leaving ``tip`` (2,) px with
    tangent angle ``psi`` (rad, image axes, into the body) and curvature ``kappa`` (1/px); the tip ball
    (radius 1.5 × the tube's) drawn on top."""
    s = np.linspace(0.0, length, 2000)
    t = np.array([math.cos(psi), math.sin(psi)])
    n = np.array([-t[1], t[0]])
    if kappa == 0.0:
        along, across = s, np.zeros_like(s)
    else:
        along, across = np.sin(kappa * s) / kappa, (1.0 - np.cos(kappa * s)) / kappa
    line = np.asarray(tip)[None, :] + along[:, None] * t + across[:, None] * n
    ys, xs = np.mgrid[: shape[0], : shape[1]]
    pix = np.stack([xs.ravel(), ys.ravel()], 1).astype(float)
    # distance of each pixel centre to the centreline, sampled every 0.04 px
    d, _ = KDTree(line).query(pix)
    mask = (d <= radius).reshape(shape)
    if ball:
        mask |= (np.hypot(xs - tip[0], ys - tip[1]) <= 1.5 * radius).reshape(shape)
    return mask


@pytest.mark.parametrize(
    ("psi_deg", "kappa"), [(0.0, 0.0), (37.0, 0.0), (-120.0, 0.004), (160.0, -0.006), (75.0, 0.008)]
)
def test_local_axis_finds_the_tangent_of_a_drawn_finger(psi_deg, kappa):
    tip = np.array([110.3, 100.6])
    psi = math.radians(psi_deg)
    body = finger_mask(tip, psi, kappa, radius=6.0)
    axis = local_axis(body, tip, start_px=12.0, stop_px=34.0, finger_radius_px=6.0)
    assert axis is not None
    # the axis points out of the tip: against the tangent into the body
    expected = -np.array([math.cos(psi), math.sin(psi)])
    err = math.degrees(math.acos(np.clip(axis.direction @ expected, -1.0, 1.0)))
    # the pixel grid biases a band's middle by up to ~0.1 px, which the extrapolation to ρ = 0 magnifies
    assert err < 1.5, err
    assert axis.weight > 0.5
    assert abs(math.degrees(line_angle_diff(axis.exit_angle, psi))) < 10.0


def test_local_axis_takes_the_finger_nearest_the_prior():
    """Two fingers leave the tip region; the prior picks which is followed, and nothing is found when
    the body leaves nowhere near it."""
    tip = np.array([110.0, 100.0])
    body = finger_mask(tip, 0.0, 0.0, 6.0) | finger_mask(tip, math.radians(150.0), 0.0, 6.0, ball=False)
    for prior in (0.0, math.radians(150.0)):
        axis = local_axis(body, tip, 12.0, 34.0, 6.0, prior_angle=prior)
        assert axis is not None
        assert abs(math.degrees(line_angle_diff(axis.exit_angle, prior))) < 10.0
    assert local_axis(body, tip, 12.0, 34.0, 6.0, prior_angle=math.radians(-100.0)) is None


def test_local_axis_of_an_empty_or_blob_mask_is_none():
    tip = np.array([50.0, 50.0])
    assert local_axis(np.zeros((100, 100), bool), tip, 12.0, 34.0, 6.0) is None
    # a body far wider than one finger fails the band-width check in every band
    assert local_axis(np.ones((100, 100), bool), tip, 12.0, 34.0, 6.0) is None


def test_local_axis_near_the_view_edge_uses_the_pixels_inside():
    """A tip near the edge: the annulus is cut by the view's border, the finger inside still counts."""
    tip = np.array([5.0, 60.0])
    body = finger_mask(tip, 0.0, 0.0, 6.0, shape=(120, 120))
    axis = local_axis(body, tip, 12.0, 34.0, 6.0)
    assert axis is not None
    assert axis.direction[0] < -0.999


def test_fit_disks_recovers_a_partly_hidden_ball():
    rng = np.random.default_rng(3)
    centre = np.array([40.37, 31.81])
    ang = np.linspace(-math.pi, math.pi, 400, endpoint=False)
    ring = centre + 12.0 * np.stack([np.cos(ang), np.sin(ang)], 1)
    # a third of the outline belongs to an occluder, a straight edge through the ball
    hidden = (ang > 0.3) & (ang < 2.4)
    occluder = np.stack([np.linspace(30, 50, 60), np.full(60, centre[1] + 6.0)], 1)
    points = np.vstack([ring[~hidden] + rng.normal(0, 0.2, (int((~hidden).sum()), 2)), occluder])
    seeds = centre + np.array([[2.5, -2.0], [-30.0, 0.0]])  # the second seed is nowhere near
    centres, support = fit_disks([points, points], 12.0, seeds)
    assert np.linalg.norm(centres[0] - centre) < 0.15
    assert 0.55 < support[0] < 0.8
    assert support[1] == 0.0 and np.array_equal(centres[1], seeds[1])


def test_hand_residual_is_the_model_forward_kinematics():
    """At the true angles the residual vanishes; elsewhere its tip part is the model's own tip minus the
    target, its direction and slope parts the model's direction and slope differences, each finger's
    direction weighed by its own scale."""
    database = WorkspaceDatabase.build(MODEL, 500)
    mapper = HandMapper(MODEL, database, refine_direction_scale_mm={"F2": 7.0})  # F2's direction weighs 7 mm
    rng = np.random.default_rng(8)
    config = MODEL.random_config(rng)
    pose = MODEL.forward(config)
    obs = {
        f: FingerObservation(
            pose.tips[i], pose.tip_directions[i], float(pose.thumb_slopes[i - 4]) if i >= 4 else None
        )
        for i, f in enumerate(FINGERS)
    }
    problem = _HandProblem(mapper, list(FINGERS), obs)
    params = np.array([config.finger_params(i, MODEL.palm_index[i]) for i in range(6)])  # (6, 3)
    palm_x = [params[list(problem.palm_of).index(a), 0] for a in range(problem.n_palm)]
    x_true = np.concatenate([palm_x, params[:, 1:].ravel()])
    at_truth = problem.residuals_batch(x_true[None])[0]
    assert np.abs(at_truth[:36]).max() < 1e-9
    assert np.abs(at_truth[36:]).max() < 1e-6  # the slopes' tabulated scatter
    x_off = x_true + rng.normal(0.0, 0.05, x_true.shape)
    res = problem.residuals_batch(np.stack([x_true, x_off]))[1]
    for k, f in enumerate(FINGERS):
        p = np.array(
            [x_off[problem.palm_of[k]], x_off[problem.n_palm + 2 * k], x_off[problem.n_palm + 2 * k + 1]]
        )
        tip, d = MODEL.finger_tips(f, p)
        np.testing.assert_allclose(res[3 * k : 3 * k + 3], tip[0] - pose.tips[k], atol=1e-9)
        scale = 7.0 if f == "F2" else mapper.direction_scale_mm
        np.testing.assert_allclose(
            res[18 + 3 * k : 21 + 3 * k], (d[0] - pose.tip_directions[k]) * scale, atol=1e-9
        )
        if k >= 4:
            slope = MODEL.finger_slopes(f, p)[0]
            want = line_angle_diff(slope, pose.thumb_slopes[k - 4]) * mapper.slope_scale_mm
            # the residual's slope comes from the arc's tabulated scatter (1e-8 of the sums)
            assert abs(res[36 + k - 4] - want) < 1e-5


def test_trace_finger_follows_a_drawn_curved_finger():
    """The arcs' middles lie on the drawn centreline, and a second finger crossing it marks the crossing."""
    tip = np.array([60.4, 100.2])
    psi, kappa, radius = math.radians(10.0), 0.01, 6.0
    body = finger_mask(tip, psi, kappa, radius, length=120.0)
    tr = trace_finger(body, tip, start_px=12.0, finger_radius_px=radius, max_px=100.0, prior_angle=psi)
    assert tr is not None and len(tr.rho) >= 25
    # the chord to the centreline point at chord length ρ turns by asin(κρ/2) from the tangent
    expected = psi + np.arcsin(kappa * tr.rho / 2.0)
    assert np.abs(np.degrees(tr.angle - expected)).max() < 2.0
    assert not tr.merged.any()
    crossing = finger_mask(np.array([120.0, 40.0]), math.radians(90.0), 0.0, radius, length=140.0, ball=False)
    tr2 = trace_finger(body | crossing, tip, 12.0, radius, 100.0, prior_angle=psi)
    assert tr2 is not None and tr2.merged.any()
    assert trace_finger(np.zeros_like(body), tip, 12.0, radius, 100.0) is None


def test_a_candidates_support_drops_the_view_that_disagrees():
    """Four views see a tip; one of them (a ball partly hidden there) is 1.5 mm off on x: within the
    support tolerance, but dropping it removes the spread, so it is dropped. A far candidate has none."""
    meas = {
        "top": [{0: 10.0, 1: 20.0}, {0: 50.0, 1: 60.0}],
        "front": [{0: 10.0, 2: 30.0}],
        "left": [{1: 20.0, 2: 30.0}],
        "back": [{0: 11.5, 2: 30.0}],
        "right": [],
    }
    table = _Measurements(meas)
    tx = Transmitter.__new__(Transmitter)  # only the tolerance is needed by _support
    tx.support_tol = 2.0
    p, views, spread, seen = tx._support(np.array([10.4, 20.3, 29.8]), table)
    assert views == {"top": 0, "front": 0, "left": 0}
    np.testing.assert_allclose(p, [10.0, 20.0, 30.0])
    assert spread == 0.0 and seen.tolist() == [2, 2, 2]
    _, views, spread, _ = tx._support(np.array([90.0, 90.0, 90.0]), table)
    assert views == {} and spread == math.inf


def test_the_median_of_the_view_count_loop_is_numpys() -> None:
    from vision.kernels import _median_min_max

    rng = np.random.default_rng(3)
    for n in range(1, 17):
        for _ in range(20):
            vals = rng.normal(0.0, 10.0, n)
            vals[rng.integers(n)] = vals[0]  # ties too
            med, lo, hi = _median_min_max(vals)
            assert (med, lo, hi) == (np.median(vals), vals.min(), vals.max())


def _outlines_by_numpy(view, p, r):
    """The pinhole outlines as vision.outline computed them before its kernel: cv2.projectPoints of the
    tangent circle's points and numpy for the rest (the reference)."""
    n, ring_a = len(p), np.linspace(0.0, 2.0 * np.pi, 4, endpoint=False)
    los = p - view.center
    d2 = np.einsum("ij,ij->i", los, los)
    k = r * r / d2
    ring_c = view.center + los * (1.0 - k)[:, None]
    ring_r = r * np.sqrt(np.maximum(1.0 - k, 0.0))
    axis = los / np.sqrt(d2)[:, None]
    helper = np.where((np.abs(axis[:, 0]) < 0.9)[:, None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(axis, e1)
    ring = ring_c[:, None] + ring_r[:, None, None] * (
        np.cos(ring_a)[None, :, None] * e1[:, None] + np.sin(ring_a)[None, :, None] * e2[:, None]
    )
    uv = view.project(np.concatenate([ring.reshape(-1, 3), p]))
    outline, at = uv[: n * 4].reshape(n, 4, 2), uv[n * 4 :]
    q = outline - outline.mean(axis=1)[:, None]
    sxx, sxy, syy = (
        2.0 * (a * b).mean(axis=1)
        for a, b in ((q[..., 0], q[..., 0]), (q[..., 0], q[..., 1]), (q[..., 1], q[..., 1]))
    )
    root = np.sqrt(np.maximum(sxx * syy - sxy * sxy, 1e-12))
    t, rho = np.sqrt(sxx + syy + 2.0 * root), np.sqrt(root)
    g = rho * t / ((sxx + root) * (syy + root) - sxy * sxy)
    shape = np.stack(
        [np.stack([g * (syy + root), -g * sxy], 1), np.stack([-g * sxy, g * (sxx + root)], 1)], 1
    )
    return outline.mean(axis=1) - at, shape, rho


def test_the_outline_kernel_is_the_projected_tangent_circle_of_every_view():
    from vision.calib import load_calib, pinhole_calib_path
    from vision.outline import outline_shapes

    calib = load_calib(pinhole_calib_path())
    rng = np.random.default_rng(5)
    # points over the hand's workspace and beyond it, to the frame's distorted edges
    p = rng.uniform([-120.0, -120.0, -20.0], [120.0, 120.0, 200.0], (400, 3))
    r = rng.uniform(3.0, 12.0, 400)
    for view in calib.views.values():
        off, shape, rho = outline_shapes(view, p, r)
        ref = _outlines_by_numpy(view, p, r)
        seen = np.isfinite(ref[2])
        assert seen.sum() > 300
        np.testing.assert_allclose(off[seen], ref[0][seen], atol=1e-7)
        np.testing.assert_allclose(shape[seen], ref[1][seen], atol=1e-9)
        np.testing.assert_allclose(rho[seen], ref[2][seen], rtol=1e-10)


def _arc_fit_by_numpy(points, centre, radius, band_in, band_out, iters=8):
    """vision.ball_refit._arc_fit as numpy computed it before its kernel (the reference)."""
    c = np.asarray(centre, float).copy()
    for _ in range(iters):
        d = points - c
        dist = np.hypot(d[:, 0], d[:, 1])
        near = (dist - radius > -band_in) & (dist - radius < band_out)
        if near.sum() < 8:
            return c
        u = d[near] / np.maximum(dist[near], 1e-9)[:, None]
        res = dist[near] - radius
        a, b, e = u[:, 0] @ u[:, 0], u[:, 0] @ u[:, 1], u[:, 1] @ u[:, 1]
        f, g = u[:, 0] @ res, u[:, 1] @ res
        det = a * e - b * b
        if det > 1e-9 * (a + e) ** 2:
            step = np.array([(e * f - b * g) / det, (a * g - b * f) / det])
        else:
            step = np.linalg.lstsq(u, res, rcond=None)[0]
        c += step
        if np.hypot(*step) < 1e-3:
            break
    return c


@pytest.mark.parametrize("span", [2.0 * math.pi, 2.5, 0.8, 1e-3])
def test_the_arc_fit_kernel_takes_the_numpy_steps(span):
    from vision.ball_refit import _arc_fit

    rng = np.random.default_rng(7)
    for _ in range(50):
        centre, r = rng.uniform(20.0, 80.0, 2), rng.uniform(4.0, 20.0)
        a = rng.uniform(0.0, 2.0 * math.pi) + np.linspace(0.0, span, 40)
        pts = centre + (r + rng.normal(0.0, 0.3, 40))[:, None] * np.stack([np.cos(a), np.sin(a)], axis=1)
        start = centre + rng.normal(0.0, 0.4, 2)
        # the shortest arc is a point, fixing one direction only: the least-norm steps
        for bands in ((0.8, 0.8), (0.4, 0.8)):
            np.testing.assert_allclose(
                _arc_fit(pts, start, r, *bands), _arc_fit_by_numpy(pts, start, r, *bands), atol=1e-9
            )


def test_the_nearest_detection_kernel_picks_numpys_detections():
    """RayTransmitter._nearest through vision.refit_kernels.nearest_kernel against its numpy path (taken
    for views the kernel does not serve): the same detection of every view for every candidate, none
    within the tolerance included, over candidates in front of and behind the views."""
    from vision.calib import load_calib, pinhole_calib_path
    from vision.transmit import TipPrior
    from vision.transmit_rays import RayTransmitter, _Rays

    calib = load_calib(pinhole_calib_path())
    tr = RayTransmitter(calib, TipPrior(MODEL, per_axis=(3, 3, 3)))
    rng = np.random.default_rng(3)
    tips = rng.uniform([-40.0, -40.0, 20.0], [40.0, 40.0, 110.0], (12, 3))
    views = list(calib.views.items())
    # each view's detections: the tips' projections, shaken by a px or two, some left out
    uv = [v.project(tips[rng.random(12) < 0.8]) + rng.normal(0.0, 1.5, (1, 2)) for _, v in views]
    table = _Rays(views, uv, [np.zeros((len(u), 3)) for u in uv], [np.zeros((len(u), 3)) for u in uv])
    p = np.vstack([tips + rng.normal(0.0, 1.0, tips.shape), rng.uniform(-300.0, 300.0, (200, 3))])
    got = tr._nearest(p, table)
    tr._pinhole = {}  # every view through numpy
    ref = tr._nearest(p, table)
    assert (ref >= 0).sum() > 30 and (ref < 0).sum() > 30
    np.testing.assert_array_equal(got, ref)


def test_the_inside_kernel_keeps_numpys_points_in_order():
    """vision.refit_kernels.inside_kernel against the numpy mask it replaced in _contour_points."""
    from vision.refit_kernels import inside_kernel

    rng = np.random.default_rng(4)
    p = rng.integers(0, 30, (300, 2)).astype(np.int32)
    x0, y0, x1, y1 = 3, 5, 25, 28
    inside = (p[:, 0] > x0) & (p[:, 0] < x1 - 1) & (p[:, 1] > y0) & (p[:, 1] < y1 - 1)
    got = inside_kernel(p, x0, y0, x1, y1)
    assert got.dtype == np.float64
    np.testing.assert_array_equal(got, p[inside].astype(float))


def _pair_candidates_by_numpy(table, pairs, tol):
    """RayTransmitter._pair_candidates as numpy computed it before its kernel (the reference)."""
    index = {name: s for s, (name, _) in enumerate(table.views)}
    cands = []
    for a, b in pairs:
        sa, sb = index.get(a), index.get(b)
        if sa is None or sb is None:
            continue
        oa, da = table.origins[sa][:, None], table.dirs[sa][:, None]
        ob, db = table.origins[sb][None], table.dirs[sb][None]
        w = oa - ob
        c = (da * db).sum(-1)
        e, f = (da * w).sum(-1), (db * w).sum(-1)
        denom = np.maximum(1.0 - c * c, 1e-12)
        s, t = (c * f - e) / denom, (f - c * e) / denom
        pa, pb = oa + s[..., None] * da, ob + t[..., None] * db
        ia, ib = np.nonzero(np.linalg.norm(pa - pb, axis=-1) < tol)
        cands.extend(0.5 * (pa[ia, ib] + pb[ia, ib]))
    return cands


def test_the_pair_kernel_is_numpys_candidates_to_the_bit():
    """vision.refit_kernels.pair_kernel (RayTransmitter._pair_candidates) against the numpy it replaced:
    the same midpoints in the same order, on a frame's worth of rays of the pinhole rig, one view empty."""
    from vision.calib import load_calib, pinhole_calib_path
    from vision.transmit import TipPrior
    from vision.transmit_rays import RayTransmitter, _Rays

    calib = load_calib(pinhole_calib_path())
    tr = RayTransmitter(calib, TipPrior(MODEL, per_axis=(3, 3, 3)))
    rng = np.random.default_rng(6)
    tips = rng.uniform([-40.0, -40.0, 20.0], [40.0, 40.0, 110.0], (8, 3))
    views = list(calib.views.items())[:-1]  # the last view holds no detection
    uv = [v.project(tips) + rng.normal(0.0, 2.0, (8, 2)) for _, v in views]
    rays = [v.rays(u) for (_, v), u in zip(views, uv, strict=True)]
    table = _Rays(views, uv, [o for o, _ in rays], [d for _, d in rays])
    got = tr._pair_candidates(table)
    ref = _pair_candidates_by_numpy(table, tr.pairs, tr.pair_tol)
    assert len(ref) > 20
    np.testing.assert_array_equal(np.array(got), np.array(ref))


def test_the_merge_kernel_is_numpys_merge_to_the_bit():
    """vision.refit_kernels.merge_kernel (vision.transmit._merge_duplicates) against the numpy it
    replaced, on clusters of candidates closer and farther than the 1 mm merge distance."""
    from vision.transmit import _merge_duplicates

    rng = np.random.default_rng(7)
    pts = np.repeat(rng.uniform(-40.0, 40.0, (15, 3)), 4, axis=0) + rng.normal(0.0, 0.5, (60, 3))
    pts = pts[rng.permutation(60)]
    near = np.linalg.norm(pts[:, None] - pts[None], axis=2) < 1.0
    ref, used = [], np.zeros(len(pts), bool)
    for k in range(len(pts)):
        if not used[k]:
            close = near[k] & ~used
            used |= close
            ref.append(pts[close].mean(axis=0))
    got = _merge_duplicates(pts)
    assert 15 <= len(ref) < 60
    np.testing.assert_array_equal(np.array(got), np.array(ref))


def test_the_open_water_kernel_counts_numpys_windows():
    """vision.refit_kernels.open_water_kernel against the windows Transmitter._contradicted looked at."""
    from vision.refit_kernels import open_water_kernel

    rng = np.random.default_rng(9)
    body, marker = rng.random((60, 80)) < 0.03, rng.random((60, 80)) < 0.01
    uv = rng.integers(-3, 85, (300, 2))
    skip = rng.random(300) < 0.2
    ref = np.zeros(300, np.intp)
    for j, (u, v) in enumerate(uv.tolist()):
        if skip[j] or not (2 <= u < 80 - 2 and 2 <= v < 60 - 2):
            continue
        if not (body[v - 2 : v + 3, u - 2 : u + 3].any() or marker[v - 2 : v + 3, u - 2 : u + 3].any()):
            ref[j] += 1
    got = np.zeros(300, np.intp)
    open_water_kernel(body, marker, uv.astype(np.intp), skip, got)
    assert 0 < ref.sum() < 200
    np.testing.assert_array_equal(got, ref)


@pytest.mark.parametrize("n", [0, 5, 8, 77, 128, 129, 250, 1000, 2777])
def test_the_pairwise_sum_is_numpys_to_the_bit(n):
    """vision.refit_kernels._pairwise_sum (the ball refit's outline means) adds as numpy's sum does."""
    from vision.refit_kernels import _pairwise_sum

    a = np.random.default_rng(n).normal(0.0, 3.0, n)
    assert _pairwise_sum(a, 0, n) == a.sum()


def test_the_growth_kernel_is_numpys_means_to_the_bit():
    """vision.refit_kernels.growth_kernel against the per-ball numpy of _outline_growth it replaced."""
    from vision.refit_kernels import growth_kernel

    rng = np.random.default_rng(12)
    pts, centres, radius = [], rng.uniform(20.0, 80.0, (12, 2)), rng.uniform(6.0, 40.0, 12)
    for c, r in zip(centres, radius, strict=True):
        t = rng.uniform(0.0, 2.0 * math.pi, int(rng.integers(3, 400)))
        pts.append(c + (r + rng.normal(0.0, 1.2, len(t)))[:, None] * np.stack([np.cos(t), np.sin(t)], 1))
    whole = rng.random(12) < 0.8
    bounds = np.concatenate([[0], np.cumsum([len(p) for p in pts])])
    got = growth_kernel(np.concatenate(pts), bounds, centres, radius, whole, 1.5)
    for j in range(12):
        dist = np.hypot(*(pts[j] - centres[j]).T)
        near = np.abs(dist - radius[j]) < 1.5
        if whole[j] and near.sum() >= 8:
            assert got[j] == (dist[near] - radius[j]).mean()
        else:
            assert np.isnan(got[j])


def test_the_axis_pair_kernel_is_numpys_candidates_to_the_bit():
    """vision.refit_kernels.axis_pair_kernel (Transmitter._pair_candidates) against the numpy it replaced,
    on the orthographic rig's views with detections near and far from agreeing, one view empty."""
    from vision.calib import sim_calib
    from vision.transmit import TipPrior

    calib = sim_calib()
    tr = Transmitter(calib, TipPrior(MODEL, per_axis=(3, 3, 3)))
    rng = np.random.default_rng(13)
    tips = rng.uniform(-40.0, 40.0, (8, 3))
    meas = {}
    for s, name in enumerate(calib.views):
        (iu, _), (iv, _) = tr._axes[name]
        pts = tips[rng.random(8) < 0.8] + rng.normal(0.0, 1.5, (1, 3))
        meas[name] = [] if s == 1 else [{iu: float(p[iu]), iv: float(p[iv])} for p in pts]
    table = _Measurements(meas)
    ref = []
    for a, b, shared in tr.pairs:
        ma, mb = table.full[a], table.full[b]
        ia, ib = np.nonzero(np.abs(ma[:, None, shared] - mb[None, :, shared]) < tr.pair_tol)
        both = np.where(np.isnan(ma[ia]), mb[ib], ma[ia])
        both[:, shared] = 0.5 * (ma[ia, shared] + mb[ib, shared])
        ref.extend(both)
    got = tr._pair_candidates(table)
    assert len(ref) > 10
    np.testing.assert_array_equal(np.array(got), np.array(ref))


def test_the_batched_arc_fits_are_each_arc_fit_to_the_bit():
    """vision.ball_refit._arc_fits (one kernel call, numpy's steps for the short arcs) against _arc_fit
    fit by fit, over arcs from whole circles to a point, some fits left out."""
    from vision.ball_refit import ARC_BAND_IN_PX, ARC_BAND_OUT_PX, _arc_fit, _arc_fits

    rng = np.random.default_rng(8)
    pts, starts, radii = [], [], []
    for span in [2.0 * math.pi, 2.5, 0.8, 1e-3] * 10:
        centre, r = rng.uniform(20.0, 80.0, 2), rng.uniform(4.0, 20.0)
        a = rng.uniform(0.0, 2.0 * math.pi) + np.linspace(0.0, span, 40)
        pts.append(
            centre + (r + rng.normal(0.0, 0.3, 40))[:, None] * np.stack([np.cos(a), np.sin(a)], axis=1)
        )
        starts.append(centre + rng.normal(0.0, 0.4, 2))
        radii.append(r)
    which = rng.random(len(pts)) < 0.8
    centres, radius = np.array(starts), np.array(radii)
    _arc_fits(pts, centres, radius, which, ARC_BAND_IN_PX)
    for j in range(len(pts)):
        ref = (
            _arc_fit(pts[j], starts[j], radius[j], ARC_BAND_IN_PX, ARC_BAND_OUT_PX) if which[j] else starts[j]
        )
        np.testing.assert_array_equal(centres[j], ref)


def _owned_by_numpy(pts, group, seeds, shapes, rho, which, owned_px):
    """vision.ball_refit._owned as numpy computed it before its kernel (the reference): each fit's points
    kept (list of (N_k,) bool)."""
    out = []
    for j, p in enumerate(pts):
        keep = np.ones(len(p), bool)
        others = [k for k in range(len(pts)) if k != j and group[k] == group[j]]
        if which[j] and others:
            centres = seeds[j] + (seeds[others] - seeds[j]) @ shapes[j]
            d = p[:, None, :] - centres[None]
            off_other = np.abs(np.hypot(d[..., 0], d[..., 1]) - (rho[others] - 0.5)).min(axis=1)
            own = np.abs(np.hypot(*(p - seeds[j]).T) - (rho[j] - 0.5))
            theirs = (off_other < owned_px) & (off_other < own)
            if (~theirs).sum() >= 8:
                keep = ~theirs
        out.append(keep)
    return out


def test_the_owned_kernel_keeps_numpys_points():
    """vision.refit_kernels.owned_kernel against its numpy reference to the point, over random groups of
    overlapping outlines (some fits left out, some masks holding one ball)."""
    from vision.refit_kernels import owned_kernel

    rng = np.random.default_rng(9)
    for _ in range(20):
        s = int(rng.integers(1, 7))
        group = rng.integers(0, 3, s)
        seeds = rng.uniform(20.0, 60.0, (s, 2))
        shapes = np.eye(2) + rng.normal(0.0, 0.03, (s, 2, 2))
        shapes = 0.5 * (shapes + shapes.transpose(0, 2, 1))
        rho = rng.uniform(8.0, 20.0, s)
        which = rng.random(s) < 0.8
        pts = []
        for j in range(s):
            a = rng.uniform(0.0, 2.0 * np.pi, 60)
            pts.append(
                seeds[j]
                + (rho[j] - 0.5 + rng.normal(0.0, 1.0, 60))[:, None] * np.stack([np.cos(a), np.sin(a)], 1)
            )
        bounds = np.zeros(s + 1, np.intp)
        np.cumsum([len(p) for p in pts], out=bounds[1:])
        keep = np.ones(int(bounds[-1]), np.bool_)
        owned_kernel(np.concatenate(pts), bounds, group.astype(np.intp), seeds, shapes, rho, which, 1.0, keep)
        ref = _owned_by_numpy(pts, group, seeds, shapes, rho, which, 1.0)
        np.testing.assert_array_equal(keep, np.concatenate(ref))

"""Identifying a channel's pressure → angle law from a sweep: ``scipy.optimize.least_squares`` on the
parameters of :class:`~actuation.law.SaturatingBacklashLaw` (the curve's gains and reference pressures on
both sides, the play half-width h) plus the lag, from (t, pressure, θ) samples of both branches.

**Why a play operator.** The loops of fibre-reinforced (water-)hydraulic bending actuators are
rate-independent and of nearly constant width over the range: on a reversal the angle stays put until
the pressure has moved far enough, then follows the curve again, offset. One play operator says exactly
that with one parameter, and its inverse (the controller's feed-forward) is closed-form on each branch.
*Two polynomials* (loading and unloading θ(p), as ``softhand analyze`` fits for the report) say nothing
about a reversal inside the loop, so they cannot be inverted for a finger that turned back half-way, and
each branch's fit carries its own noise into the width. A full *Prandtl–Ishlinskii* model (a weighted sum
of plays of several widths) is what a loop with rounded corners and a width that grows with amplitude
needs; the sweeps of the simulated rig show sharp corners and one width, so its extra weights would fit
the camera's noise. The model is checked against the data it is fitted to: the residual RMS is in the
file, and a loop that needs PI would show up there first.

The fitted model, sample by sample on the control loop's pressures (100 Hz): the static curve f(p), the
play, a first-order lag of ``lag_s``, then the angle at each camera frame's time, compared with the
reconstructed θ at the frame's time less the camera's delay (frames where the reconstruction failed are
left out). The camera's delay (from the exposure to the frame's arrival stamp, a pure delay) is fitted
beside the lag: a ramp alone cannot tell them apart, the corners of the sweep can, and without it the
first-order lag would take up the camera's delay and round the loop's corners, widening it.

**The reconstruction's shared error.** A finger and the palm actuator it stands on are seen through the
same tips, so the reconstruction can trade one's angle for the other's: a finger's θ and its palm
actuator's angle come out wrong together, in opposite senses, by an amount that changes with the pose.
Through the simulated camera that split was most of the reconstruction's error: over F1's sweep its θ
error and P2's correlated at −0.99 (and the resting F2 and F4 moved with F1 at +0.99), over F5's with
P1's at −1.00, over the palm's sweep P1's with F5's at −1.00. The channels on the other side of that
split (the *partners*: the palm actuator under a finger, the fingers on a palm actuator) are at rest
while a channel is swept (the sweep's groups), so their reconstructed angle should not move; what it does
move is the shared error, seen from the other side. The fit takes it out: one more parameter, the
coefficient β on the partners' deviation from their median (frames where no partner is at rest or seen
are left out). Through the camera it took the reconstructed θ's scatter about the truth from 0.6–1.1°
to 0.1° on F1, F2, F4, F5 and P1 (from 0.74° to 0.03° on P1).

**Frames the reconstruction got wrong.** Some frames are wrong by far more than the scatter: the
reconstruction found a mirrored pose (P2 +18°, the four long fingers −51°) or followed a finger its
neighbour hid. A soft-L1 loss at a fixed scale lets each of them still pull and counts all of them in the
residual. After a first fit at ``ROBUST_SCALE_DEG`` the scale is the data's own (1.4826 · the residuals'
median absolute deviation, at least ``MIN_SCALE_DEG``), frames beyond ``OUTLIER_SCALES`` of it are left
out, and the law is fitted again on the rest with that scale (``OUTLIER_PASSES`` times). The residual RMS
is over the frames kept; how many were left out is in the fit's statistics (``outliers``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import savgol_filter

from actuation.errors import ActuationError, TooFewFrames
from actuation.file import FitStats
from actuation.kernels import lag_kernel, play_kernel
from actuation.law import SaturatingBacklashLaw
from kinematics.geometry import HandGeometry

#: Fewer camera frames with an angle than this and a channel is not fitted.
MIN_FRAMES = 30
#: The outward side is fitted only when the sweep's pressure went this far below 0 (kPa).
MIN_SUCTION_KPA = 15.0
#: Residuals beyond this (degrees) count less (``soft_l1``): a frame the reconstruction got wrong does not
#: bend the fit.
ROBUST_SCALE_DEG = 1.0
#: The pressure readings' smoothing window (samples, odd) and where the channel counts as moving (kPa from
#: its first reading); the fit keeps REST_MARGIN_S (s) of rest on either side of the movement.
SMOOTH_SAMPLES = 9
MOVED_KPA = 3.0
REST_MARGIN_S = 1.0
#: The camera's delay (exposure to the frame's arrival stamp) is searched up to this, seconds.
MAX_DELAY_S = 0.5
#: Outliers: frames whose residual is beyond OUTLIER_SCALES robust standard deviations of the residuals
#: (1.4826·MAD, at least MIN_SCALE_DEG degrees: a near-perfect fit must not make the sensor's last tenth
#: of a degree an outlier) are left out and the law fitted again, OUTLIER_PASSES times. 4 deviations keep
#: every frame of Gaussian scatter (1 in 16 000 beyond) and drop the mirrored and hidden-finger frames.
OUTLIER_SCALES = 4.0
MIN_SCALE_DEG = 0.1
OUTLIER_PASSES = 2
#: A finger's θ from a frame where fewer views than this saw its tip is not fitted: two views triangulate
#: a tip with nothing to check it against (the reconstruction's disagreement test needs a third), and
#: through the simulated camera F3 hidden between its neighbours at −50° and seen in two views was 4.1° off
#: on all 11 such frames of the sweep (0.5° RMS in five views).
MIN_VIEWS = 3
#: A partner is a reference only when it rests on at least this fraction of the fit's frames (the sweep's
#: other groups: about 0.9, the rest being the margins that reach into the neighbouring group's ramps).
PARTNER_REST_FRACTION = 0.75
#: The partners' deviation is used only where at least this many frames of the fit have it (else no β).
MIN_PARTNER_FRAMES = MIN_FRAMES


@dataclass(frozen=True)
class ChannelSweep:
    """One channel's data: ``time_s`` (M,) and ``pressure_kpa`` (M,) the control loop's samples (s, kPa,
    measured), ``frame_time_s`` (N,) and ``angle_deg`` (N,) the camera frames' times and the reconstructed
    angle (θ for a finger, the palm angle for P1–P3; NaN where the reconstruction failed).
    ``partners``: for each of the channel's partners (:func:`partner_channels`) its reconstructed angle
    (N,) degrees and its pressure (N,) kPa at the same frames (NaN where unknown); empty: no correction."""

    channel: str
    time_s: np.ndarray
    pressure_kpa: np.ndarray
    frame_time_s: np.ndarray
    angle_deg: np.ndarray
    partners: tuple[tuple[np.ndarray, np.ndarray], ...] = ()


@dataclass(frozen=True)
class ChannelFit:
    """A channel's identified law and how well it fits: ``predicted_deg`` (N,) the law's angle at every
    frame, ``used`` (N,) bool the frames fitted (outliers not), ``shared_deg`` (N,) the reconstruction's
    shared error taken out of the measured angle (β · the partners' deviation; 0 where none), so that the
    residual is ``angle_deg − shared_deg − predicted_deg``; ``partner_gain`` β (0 without partners)."""

    law: SaturatingBacklashLaw
    stats: FitStats
    predicted_deg: np.ndarray
    used: np.ndarray
    shared_deg: np.ndarray
    partner_gain: float = 0.0


def play(curve_deg: np.ndarray, half_width_deg: float) -> np.ndarray:
    """The play (backlash) operator over a sequence (M,) of static angles, starting centred on the first."""
    return play_kernel(np.ascontiguousarray(curve_deg, dtype=np.float64), float(half_width_deg))


def lagged(time_s: np.ndarray, x: np.ndarray, lag_s: float) -> np.ndarray:
    """``x`` (M,) through a first-order lag of ``lag_s`` on the (possibly uneven) times ``time_s`` (M,)."""
    x = np.asarray(x, dtype=np.float64)
    if lag_s <= 0:
        return x.copy()
    step = 1.0 - np.exp(-np.diff(np.asarray(time_s, np.float64), prepend=time_s[0]) / lag_s)
    return lag_kernel(np.ascontiguousarray(step), np.ascontiguousarray(x))


def simulate(law: SaturatingBacklashLaw, time_s: np.ndarray, pressure_kpa: np.ndarray) -> np.ndarray:
    """The law's angle (M,) degrees along a pressure history (M,): curve, play, lag."""
    curve = _curve(law, pressure_kpa)
    return lagged(time_s, play(curve, law.half_width_deg), law.lag_s)


def _curve(law: SaturatingBacklashLaw, p: np.ndarray) -> np.ndarray:
    k, tk = law.curvature, math.tanh(law.curvature)
    pos = law.gain_pos_deg * np.tanh(k * p / law.ref_pos_kpa) / tk
    neg = law.gain_neg_deg * np.tanh(k * p / law.ref_neg_kpa) / tk
    return np.where(p >= 0, pos, neg)


def seen_enough(angle_deg: np.ndarray, views: np.ndarray | None) -> np.ndarray:
    """``angle_deg`` (N,) with NaN where ``views`` (N,), the views that saw the finger's tip, is below
    :data:`MIN_VIEWS`. Where the count is unknown (NaN: a run folder that does not write it; None: a palm
    angle) the angle is kept."""
    angle = np.asarray(angle_deg, float)
    if views is None:
        return angle.copy()
    v = np.asarray(views, float)
    return np.where(np.isfinite(v) & (v < MIN_VIEWS), np.nan, angle)


def partner_channels(channel: str, geometry: HandGeometry | None = None) -> tuple[str, ...]:
    """The channels on the other side of ``channel``'s reconstruction split: the palm actuator a finger
    stands on, or the fingers on a palm actuator (HandGeometry's ``palm`` of each finger)."""
    g = geometry or HandGeometry()
    for f in g.fingers:
        if f.name == channel:
            return (f.palm,)
    return tuple(f.name for f in g.fingers if f.palm == channel)


def fit_channel(
    data: ChannelSweep,
    start: SaturatingBacklashLaw,
    *,
    range_kpa: tuple[float, float] | None = None,
) -> ChannelFit:
    """The law of ``data.channel`` fitted from ``start`` (the nominal law: the first guess, and the outward
    side's values when the sweep had no suction). ``range_kpa`` defaults to the measured pressures' span.
    Raises :class:`ActuationError` when the data cannot identify it."""
    t, p = _clean_samples(data)
    ft, theta = np.asarray(data.frame_time_s, float), np.asarray(data.angle_deg, float)
    used = np.isfinite(ft) & np.isfinite(theta) & (ft >= t[0]) & (ft <= t[-1])
    shared = _partner_deviation(data.partners, used)
    if shared is not None and (used & np.isfinite(shared)).sum() >= MIN_FRAMES:
        used &= np.isfinite(shared)
    else:  # too few frames show a partner (a starved camera): no correction rather than no fit
        shared = None
    if used.sum() < MIN_FRAMES:
        raise TooFewFrames(
            f"identify {data.channel}: only {int(used.sum())} camera frames with an angle inside the sweep "
            f"(need {MIN_FRAMES}); check the camera and the reconstruction (frames.csv failure column); a "
            "camera that delivers few frames gets more per channel from a slower sweep (--rate-kpa-s)",
            int(used.sum()),
            MIN_FRAMES,
        )
    if np.ptp(p) < 10.0:
        raise ActuationError(
            f"identify {data.channel}: the pressure hardly moved ({np.ptp(p):.1f} kPa); no sweep"
        )
    suction = float(p.min()) < -MIN_SUCTION_KPA
    x0, lo, hi = _parameters(start, suction)
    n = len(x0)
    # after the law's parameters the camera's delay; β is not a parameter of the search: it enters
    # linearly, so for each law it is the least-squares coefficient of the partners' deviation on what the
    # law leaves (variable projection; searched beside the law it stalled at 80 % of its value)
    x0, lo, hi = np.append(x0, 0.01), np.append(lo, 0.0), np.append(hi, MAX_DELAY_S)

    def law_of(x: np.ndarray) -> SaturatingBacklashLaw:
        return _law(start, x[:n], suction, range_kpa or (float(p.min()), float(p.max())))

    def law_at(x: np.ndarray, frames: np.ndarray) -> np.ndarray:
        return np.interp(ft[frames] - x[n], t, simulate(law_of(x), t, p))

    def partner_terms(left: np.ndarray, frames: np.ndarray) -> tuple[float, float]:
        # β and an offset c: the partners' median is not their true angle, so the corrected angle is off
        # by a constant the law (through 0 at rest, ± h) cannot take up; c takes it
        if shared is None:
            return 0.0, 0.0
        a = np.column_stack([shared[frames], np.ones(int(frames.sum()))])
        (beta, c), *_ = np.linalg.lstsq(a, left, rcond=None)
        return float(np.clip(beta, -_MAX_PARTNER_GAIN, _MAX_PARTNER_GAIN)), float(c)

    def residuals_at(x: np.ndarray, frames: np.ndarray) -> np.ndarray:
        r = law_at(x, frames) - theta[frames]
        if shared is None:
            return r
        beta, c = partner_terms(-r, frames)
        return r + beta * shared[frames] + c

    def solve(x: np.ndarray, frames: np.ndarray, scale: float) -> np.ndarray:
        def residuals(y: np.ndarray) -> np.ndarray:
            return residuals_at(y, frames)

        sol = least_squares(residuals, x, bounds=(lo, hi), loss="soft_l1", f_scale=scale, x_scale="jac")
        return sol.x

    x, fitted = _without_outliers(solve(x0, used, ROBUST_SCALE_DEG), used, residuals_at, solve)
    law, delay = law_of(x), float(x[n])
    gain, offset = partner_terms(theta[fitted] - law_at(x, fitted), fitted)
    predicted = np.interp(ft - delay, t, simulate(law, t, p))
    shared_deg = np.zeros_like(theta) if shared is None else gain * np.nan_to_num(shared) + offset
    resid = predicted[fitted] + shared_deg[fitted] - theta[fitted]
    stats = FitStats(
        residual_rms_deg=float(np.sqrt(np.mean(resid**2))),
        range_deg=(float(theta[fitted].min()), float(theta[fitted].max())),
        samples=int(fitted.sum()),
        camera_delay_s=delay,
        outliers=int(used.sum() - fitted.sum()),
    )
    return ChannelFit(law, stats, predicted, fitted, shared_deg, gain)


def _without_outliers(
    x: np.ndarray,
    used: np.ndarray,
    residuals_at: Callable[[np.ndarray, np.ndarray], np.ndarray],
    solve: Callable[[np.ndarray, np.ndarray, float], np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    """The parameters ``x`` fitted again without the frames beyond OUTLIER_SCALES robust deviations of the
    residuals over ``used`` (N,) bool, at the data's own scale, OUTLIER_PASSES times: (x, frames kept)."""
    fitted = used
    for _ in range(OUTLIER_PASSES):
        r = residuals_at(x, used)
        centre = float(np.median(r))
        scale = max(1.4826 * float(np.median(np.abs(r - centre))), MIN_SCALE_DEG)
        keep = used.copy()
        keep[used] = np.abs(r - centre) <= OUTLIER_SCALES * scale
        if keep.sum() < MIN_FRAMES:
            # too few frames would be left (a starved camera): the fit stays on the frames of the pass
            # before, and its residual RMS shows what the outliers cost
            break
        fitted = keep
        x = solve(x, fitted, scale)
    return x, fitted


#: β's bounds: the split's lever between a finger and its palm actuator is a few degrees per degree
_MAX_PARTNER_GAIN = 10.0


def _partner_deviation(
    partners: tuple[tuple[np.ndarray, np.ndarray], ...], window: np.ndarray
) -> np.ndarray | None:
    """(N,) the mean deviation (degrees) of the partners at rest from their median over ``window`` (N,)
    bool, NaN at frames where no partner is at rest and seen; None when too few frames have one.

    A partner is at rest at a frame when its pressure is within MOVED_KPA of its median over the window:
    the sweep holds the other groups at 0 kPa, but the window's rest margins reach into the neighbouring
    groups' ramps. A partner at rest on less than PARTNER_REST_FRACTION of the window's frames is not
    one (a trial that moves it too, analysed with ``softhand analyze``: at one pressure its angle still
    differs by its own hysteresis, which β would take for the camera's error)."""
    devs = []
    for angle, kpa in partners:
        angle, kpa = np.asarray(angle, float), np.asarray(kpa, float)
        inside = window & np.isfinite(kpa)
        if not inside.any():
            continue
        rest = np.abs(kpa - np.median(kpa[inside])) <= MOVED_KPA
        if (rest & inside).sum() < PARTNER_REST_FRACTION * inside.sum():
            continue
        a = np.where(rest & np.isfinite(angle), angle, np.nan)
        seen = window & np.isfinite(a)
        if seen.sum() >= MIN_PARTNER_FRAMES:
            devs.append(a - np.median(a[seen]))
    if not devs:
        return None
    stack = np.vstack(devs)
    count = np.isfinite(stack).sum(axis=0)
    dev = np.where(count > 0, np.nansum(stack, axis=0) / np.maximum(count, 1), np.nan)
    return dev if int((window & np.isfinite(dev)).sum()) >= MIN_PARTNER_FRAMES else None


def _clean_samples(data: ChannelSweep) -> tuple[np.ndarray, np.ndarray]:
    """The samples in time order, smoothed and cut to where the channel's pressure moved.

    Why: the play operator ratchets on sensor noise. Fed the raw readings, every noise excursion pushes
    its state outward, and over a long rest (the other groups' sweeps) the state drifts by the noise's
    extreme, which the fit then reads as a wider loop (1.2° on the simulated rig). The readings are
    smoothed (Savitzky–Golay, ``SMOOTH_SAMPLES``, order 2: ramps and corners kept) and the rest outside
    the channel's own movement, beyond ``REST_MARGIN_S``, is left out.
    """
    t, p = np.asarray(data.time_s, float), np.asarray(data.pressure_kpa, float)
    ok = np.isfinite(t) & np.isfinite(p)
    if ok.sum() < 2:
        raise ActuationError(f"identify {data.channel}: no pressure samples (samples.csv) to fit against")
    order = np.argsort(t[ok], kind="stable")
    t, p = t[ok][order], p[ok][order]
    if p.size > SMOOTH_SAMPLES:
        p = savgol_filter(p, SMOOTH_SAMPLES, 2)
    moving = np.flatnonzero(np.abs(p - p[0]) > MOVED_KPA)
    if moving.size:
        keep = (t >= t[moving[0]] - REST_MARGIN_S) & (t <= t[moving[-1]] + REST_MARGIN_S)
        t, p = t[keep], p[keep]
    return t, p


#: the parameters fitted, in order; the outward pair only with suction in the sweep
_NAMES = ("gain_pos_deg", "ref_pos_kpa", "half_width_deg", "lag_s", "gain_neg_deg", "ref_neg_kpa")
_LOWER = (0.5, 5.0, 0.0, 0.0, 0.0, 5.0)
_UPPER = (300.0, 5000.0, 30.0, 2.0, 300.0, 5000.0)


def _parameters(start: SaturatingBacklashLaw, suction: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = len(_NAMES) if suction else 4
    x0 = np.array([getattr(start, k) for k in _NAMES[:n]], dtype=float)
    lo, hi = np.array(_LOWER[:n]), np.array(_UPPER[:n])
    return np.clip(x0, lo + 1e-9, hi - 1e-9), lo, hi


def _law(
    start: SaturatingBacklashLaw, x: np.ndarray, suction: bool, range_kpa: tuple[float, float]
) -> SaturatingBacklashLaw:
    values = dict(zip(_NAMES, (float(v) for v in x), strict=False))
    if not suction:  # no suction in the sweep: the outward side is unknown, the law never commands it
        values.update(gain_neg_deg=0.0, ref_neg_kpa=start.ref_neg_kpa)
        range_kpa = (max(0.0, range_kpa[0]), range_kpa[1])
    return SaturatingBacklashLaw(
        channel=start.channel,
        range_kpa=range_kpa,
        curvature=start.curvature,
        **values,
    )


def sensitivity(law: SaturatingBacklashLaw, reference: SaturatingBacklashLaw) -> float:
    """The law's bending per kPa at low pressure relative to ``reference``'s (the simulator's ``gain``)."""
    return (law.gain_pos_deg / law.ref_pos_kpa) / (reference.gain_pos_deg / reference.ref_pos_kpa)

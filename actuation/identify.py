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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import savgol_filter

from actuation.errors import ActuationError
from actuation.file import FitStats
from actuation.law import SaturatingBacklashLaw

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


@dataclass(frozen=True)
class ChannelSweep:
    """One channel's data: ``time_s`` (M,) and ``pressure_kpa`` (M,) the control loop's samples (s, kPa,
    measured), ``frame_time_s`` (N,) and ``angle_deg`` (N,) the camera frames' times and the reconstructed
    angle (θ for a finger, the palm angle for P1–P3; NaN where the reconstruction failed)."""

    channel: str
    time_s: np.ndarray
    pressure_kpa: np.ndarray
    frame_time_s: np.ndarray
    angle_deg: np.ndarray


@dataclass(frozen=True)
class ChannelFit:
    """A channel's identified law and how well it fits: ``predicted_deg`` (N,) the law's angle at every
    frame, ``used`` (N,) bool the frames fitted."""

    law: SaturatingBacklashLaw
    stats: FitStats
    predicted_deg: np.ndarray
    used: np.ndarray


def play(curve_deg: np.ndarray, half_width_deg: float) -> np.ndarray:
    """The play (backlash) operator over a sequence (M,) of static angles, starting centred on the first."""
    out = np.empty_like(curve_deg)
    y = float(curve_deg[0])
    h = float(half_width_deg)
    for k, f in enumerate(curve_deg.tolist()):
        if y < f - h:
            y = f - h
        elif y > f + h:
            y = f + h
        out[k] = y
    return out


def lagged(time_s: np.ndarray, x: np.ndarray, lag_s: float) -> np.ndarray:
    """``x`` (M,) through a first-order lag of ``lag_s`` on the (possibly uneven) times ``time_s`` (M,)."""
    if lag_s <= 0:
        return x.copy()
    a = 1.0 - np.exp(-np.diff(time_s, prepend=time_s[0]) / lag_s)
    out = np.empty_like(x)
    y = float(x[0])
    for k, (ak, xk) in enumerate(zip(a.tolist(), x.tolist(), strict=True)):
        y += ak * (xk - y)
        out[k] = y
    return out


def simulate(law: SaturatingBacklashLaw, time_s: np.ndarray, pressure_kpa: np.ndarray) -> np.ndarray:
    """The law's angle (M,) degrees along a pressure history (M,): curve, play, lag."""
    curve = _curve(law, pressure_kpa)
    return lagged(time_s, play(curve, law.half_width_deg), law.lag_s)


def _curve(law: SaturatingBacklashLaw, p: np.ndarray) -> np.ndarray:
    k, tk = law.curvature, math.tanh(law.curvature)
    pos = law.gain_pos_deg * np.tanh(k * p / law.ref_pos_kpa) / tk
    neg = law.gain_neg_deg * np.tanh(k * p / law.ref_neg_kpa) / tk
    return np.where(p >= 0, pos, neg)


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
    if used.sum() < MIN_FRAMES:
        raise ActuationError(
            f"identify {data.channel}: only {int(used.sum())} camera frames with an angle inside the sweep "
            f"(need {MIN_FRAMES}); check the camera and the reconstruction (frames.csv failure column)"
        )
    if np.ptp(p) < 10.0:
        raise ActuationError(
            f"identify {data.channel}: the pressure hardly moved ({np.ptp(p):.1f} kPa); no sweep"
        )
    suction = float(p.min()) < -MIN_SUCTION_KPA
    x0, lo, hi = _parameters(start, suction)

    def law_of(x: np.ndarray) -> SaturatingBacklashLaw:
        return _law(start, x, suction, range_kpa or (float(p.min()), float(p.max())))

    def residuals(x: np.ndarray) -> np.ndarray:
        return np.interp(ft[used] - x[-1], t, simulate(law_of(x[:-1]), t, p)) - theta[used]

    sol = least_squares(
        residuals,
        np.append(x0, 0.01),
        bounds=(np.append(lo, 0.0), np.append(hi, MAX_DELAY_S)),
        loss="soft_l1",
        f_scale=ROBUST_SCALE_DEG,
        x_scale="jac",
    )
    law, delay = law_of(sol.x[:-1]), float(sol.x[-1])
    predicted = np.interp(ft - delay, t, simulate(law, t, p))
    resid = predicted[used] - theta[used]
    stats = FitStats(
        residual_rms_deg=float(np.sqrt(np.mean(resid**2))),
        range_deg=(float(theta[used].min()), float(theta[used].max())),
        samples=int(used.sum()),
        camera_delay_s=delay,
    )
    return ChannelFit(law, stats, predicted, used)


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

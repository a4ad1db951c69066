"""Pressure against bending per channel: loading/unloading branches, fits, hysteresis width, lag.

For a finger channel the angle is its bending θ; for a palm channel its φ. The branches are taken from the
measured pressure's rate of change (the pressure smoothed by Savitzky–Golay first, so sensor noise does not
flip the direction): *loading* where it rises faster than ``min_rate_kpa_s``, *unloading* where it falls
faster; holds belong to neither. Each branch gets a least-squares polynomial θ(p) with its R². The hysteresis
width is the gap |θ_load(p) − θ_unload(p)| between the two fits over the pressure range both branches cover
(max and mean) and, model-free, the largest gap between the branches' mean angles in pressure bins. The lag
is the shift of the bending behind the command (setpoint) that maximises their Pearson correlation, computed
over the frames where both have values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.config import PressureAngleConfig
from analysis.smoothing import smooth


@dataclass(frozen=True)
class BranchFit:
    """θ(p) ≈ polyval(coefficients, p) (highest power first; deg per kPa^k) over ``pressure_range_kpa``."""

    coefficients: np.ndarray
    r2: float
    n_points: int
    pressure_range_kpa: tuple[float, float]

    def __call__(self, p: np.ndarray) -> np.ndarray:
        return np.polyval(self.coefficients, p)


@dataclass(frozen=True)
class ChannelLoop:
    """The pressure–angle analysis of one channel; ``notes`` says why a figure is missing (NaN / None)."""

    channel: str
    loading: BranchFit | None
    unloading: BranchFit | None
    hysteresis_max_deg: float
    hysteresis_mean_deg: float
    hysteresis_binned_deg: float
    lag_s: float
    lag_correlation: float
    loading_mask: np.ndarray
    unloading_mask: np.ndarray
    notes: tuple[str, ...]


def pressure_rate(time_s: np.ndarray, pressure_kpa: np.ndarray, window: int) -> np.ndarray:
    """dp/dt (N,) kPa/s of the Savitzky–Golay-smoothed pressure (order 1); NaN where it has no value."""
    p = smooth(pressure_kpa, window=window, polyorder=1).values
    if p.size < 2:
        return np.full(p.shape, np.nan)
    return np.gradient(p, time_s)


def fit_branch(p: np.ndarray, theta: np.ndarray, degree: int, min_points: int) -> BranchFit | None:
    """Least-squares polynomial θ(p) of ``degree`` with R² = 1 − SS_res/SS_tot; None if too few points."""
    ok = np.isfinite(p) & np.isfinite(theta)
    p, theta = p[ok], theta[ok]
    if p.size < max(min_points, degree + 2) or np.ptp(p) == 0:
        return None
    coeffs = np.polyfit(p, theta, degree)
    resid = theta - np.polyval(coeffs, p)
    ss_tot = float(np.sum((theta - theta.mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / ss_tot if ss_tot > 0 else float("nan")
    return BranchFit(coeffs, r2, int(p.size), (float(p.min()), float(p.max())))


def hysteresis_width(load: BranchFit, unload: BranchFit, points: int = 101) -> tuple[float, float]:
    """(max, mean) of |θ_load(p) − θ_unload(p)| deg over the pressures both fits cover; NaN if they don't
    meet."""
    lo = max(load.pressure_range_kpa[0], unload.pressure_range_kpa[0])
    hi = min(load.pressure_range_kpa[1], unload.pressure_range_kpa[1])
    if not hi > lo:
        return float("nan"), float("nan")
    grid = np.linspace(lo, hi, points)
    gap = np.abs(load(grid) - unload(grid))
    return float(gap.max()), float(gap.mean())


def binned_hysteresis(
    p_load: np.ndarray, a_load: np.ndarray, p_unload: np.ndarray, a_unload: np.ndarray, bins: int = 10
) -> float:
    """Model-free hysteresis width (deg): the largest |mean θ_unload − mean θ_load| over ``bins`` equal
    pressure bins spanning the range both branches cover, using bins with at least two samples of each;
    NaN if no bin qualifies."""
    ok_l = np.isfinite(p_load) & np.isfinite(a_load)
    ok_u = np.isfinite(p_unload) & np.isfinite(a_unload)
    if ok_l.sum() < 2 or ok_u.sum() < 2:
        return float("nan")
    pl, al, pu, au = p_load[ok_l], a_load[ok_l], p_unload[ok_u], a_unload[ok_u]
    lo, hi = max(pl.min(), pu.min()), min(pl.max(), pu.max())
    if not hi > lo:
        return float("nan")
    edges = np.linspace(lo, hi, bins + 1)
    il = np.clip(np.searchsorted(edges, pl, side="right") - 1, 0, bins - 1)
    iu = np.clip(np.searchsorted(edges, pu, side="right") - 1, 0, bins - 1)
    inside_l = (pl >= lo) & (pl <= hi)
    inside_u = (pu >= lo) & (pu <= hi)
    gaps = []
    for k in range(bins):
        ml, mu = inside_l & (il == k), inside_u & (iu == k)
        if ml.sum() >= 2 and mu.sum() >= 2:
            gaps.append(abs(au[mu].mean() - al[ml].mean()))
    return float(max(gaps)) if gaps else float("nan")


def masked_pearson(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson r over the entries where both are finite; NaN if fewer than 3 or either is constant."""
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3:
        return float("nan")
    a, b = a[ok] - a[ok].mean(), b[ok] - b[ok].mean()
    den = np.sqrt(np.sum(a * a) * np.sum(b * b))
    return float(np.sum(a * b) / den) if den > 0 else float("nan")


def command_lag(
    time_s: np.ndarray, command: np.ndarray, response: np.ndarray, max_lag_s: float
) -> tuple[float, float]:
    """(lag_s, r): the shift of ``response`` behind ``command`` (both (N,) on the same frames) within
    ±``max_lag_s`` that maximises their Pearson r. Positive lag: the response follows the command."""
    dt = float(np.nanmedian(np.diff(time_s))) if time_s.size > 1 else float("nan")
    if not (np.isfinite(dt) and dt > 0):
        return float("nan"), float("nan")
    max_k = min(round(max_lag_s / dt), command.size - 3)
    best = (float("nan"), -np.inf)
    for k in range(-max_k, max_k + 1):
        if k >= 0:
            r = masked_pearson(command[: command.size - k], response[k:])
        else:
            r = masked_pearson(command[-k:], response[: response.size + k])
        if np.isfinite(r) and r > best[1]:
            best = (k * dt, r)
    return (best[0], best[1]) if np.isfinite(best[1]) else (float("nan"), float("nan"))


def analyse_channel(
    channel: str,
    time_s: np.ndarray,
    pressure_kpa: np.ndarray,
    setpoint_kpa: np.ndarray,
    angle_deg: np.ndarray,
    config: PressureAngleConfig,
    window: int = 11,
) -> ChannelLoop:
    """The loop of one channel: ``pressure_kpa``, ``setpoint_kpa`` and ``angle_deg`` (N,) on the frames."""
    notes: list[str] = []
    rate = pressure_rate(time_s, pressure_kpa, window)
    with np.errstate(invalid="ignore"):
        loading = rate > config.min_rate_kpa_s
        unloading = rate < -config.min_rate_kpa_s
    load = fit_branch(pressure_kpa[loading], angle_deg[loading], config.degree, config.min_points)
    unload = fit_branch(pressure_kpa[unloading], angle_deg[unloading], config.degree, config.min_points)
    for name, fit in (("loading", load), ("unloading", unload)):
        if fit is None:
            notes.append(
                f"{name} branch: fewer than {config.min_points} frames with pressure and angle, no fit"
            )
        elif not np.isfinite(fit.r2):
            notes.append(f"{name} branch: the angle is constant, R² undefined")
    h_max = h_mean = float("nan")
    if load is not None and unload is not None:
        h_max, h_mean = hysteresis_width(load, unload)
        if not np.isfinite(h_max):
            notes.append("branches cover no common pressure range: no hysteresis width")
    binned = binned_hysteresis(
        pressure_kpa[loading], angle_deg[loading], pressure_kpa[unloading], angle_deg[unloading]
    )
    lag, r = command_lag(time_s, setpoint_kpa, angle_deg, config.max_lag_s)
    if not np.isfinite(lag):
        notes.append("command or angle constant or missing: no lag")
    return ChannelLoop(channel, load, unload, h_max, h_mean, binned, lag, r, loading, unloading, tuple(notes))

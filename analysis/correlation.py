"""Correlation of soft and human fingers on normalised time axes.

Alignment: the robot's time axis is normalised linearly to τ ∈ [0, 1] over the run. Where the human sequence
carries the same stage names as the run's marks, the human axis is warped piecewise linearly so that each
common stage starts at the same τ as the robot's; otherwise it is normalised linearly over its own span (and
the report says that the stages were not aligned). Both series are then resampled on ``points`` evenly spaced
τ by linear interpolation between valid samples; a τ that falls into a hole longer than ``max_gap_s`` stays
NaN.

Pearson r is :func:`scipy.stats.pearsonr` over the τ where both series have values. With fewer than three
such τ or a constant series r is NaN and the reason is returned with it.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.stats import ConstantInputWarning, NearConstantInputWarning, pearsonr

from analysis.runfolder import Stage


@dataclass(frozen=True)
class Alignment:
    """Piecewise-linear maps from each clock (s) to τ: ``tau_knots`` (K,) at ``robot_knots_s`` and
    ``human_knots_s`` (K,); ``aligned_stages`` the stage names that share a τ; ``note`` for the report."""

    robot_knots_s: np.ndarray
    human_knots_s: np.ndarray
    tau_knots: np.ndarray
    aligned_stages: tuple[str, ...]
    note: str

    def robot_tau(self, t: np.ndarray) -> np.ndarray:
        return np.interp(t, self.robot_knots_s, self.tau_knots)

    def human_tau(self, t: np.ndarray) -> np.ndarray:
        return np.interp(t, self.human_knots_s, self.tau_knots)

    def robot_time(self, tau: np.ndarray) -> np.ndarray:
        return np.interp(tau, self.tau_knots, self.robot_knots_s)

    def human_time(self, tau: np.ndarray) -> np.ndarray:
        return np.interp(tau, self.tau_knots, self.human_knots_s)


def align(
    robot_stages: list[Stage],
    robot_span: tuple[float, float],
    human_stages: list[Stage],
    human_span: tuple[float, float],
) -> Alignment:
    """The :class:`Alignment` of the two clocks by their common stages (see the module notes)."""
    r0, r1 = robot_span
    h0, h1 = human_span
    human_start = {}
    for st in human_stages:
        human_start.setdefault(st.name, st.start_s)
    rk, hk, names = [r0], [h0], []
    for st in robot_stages:
        if st.name in human_start and st.name not in names:
            rt, ht = st.start_s, human_start[st.name]
            if rk[-1] < rt < r1 and hk[-1] < ht < h1:
                rk.append(rt)
                hk.append(ht)
                names.append(st.name)
    rk.append(r1)
    hk.append(h1)
    rk_a, hk_a = np.asarray(rk), np.asarray(hk)
    tau = (rk_a - r0) / (r1 - r0) if r1 > r0 else np.linspace(0.0, 1.0, rk_a.size)
    if names:
        note = f"time axes normalised and aligned at the starts of the stages {', '.join(names)}"
    else:
        note = "time axes normalised linearly over each recording (no common stage marks to align them)"
    return Alignment(rk_a, hk_a, tau, tuple(names), note)


def resample(t_src: np.ndarray, y: np.ndarray, t_query: np.ndarray, max_gap_s: float) -> np.ndarray:
    """``y`` (N,) at ``t_src`` (N, increasing) linearly interpolated at ``t_query`` (M,); NaN outside
    the valid samples and inside holes between valid samples wider than ``max_gap_s``."""
    ok = np.isfinite(y) & np.isfinite(t_src)
    out = np.full(t_query.shape, np.nan)
    if ok.sum() < 2:
        return out
    ts, ys = t_src[ok], y[ok]
    out = np.interp(t_query, ts, ys, left=np.nan, right=np.nan)
    right = np.clip(np.searchsorted(ts, t_query), 1, ts.size - 1)
    wide = (ts[right] - ts[right - 1]) > max_gap_s
    exact = np.isin(t_query, ts)
    out[wide & ~exact] = np.nan
    return out


@dataclass(frozen=True)
class Correlation:
    r: float
    p_value: float
    n: int
    note: str = ""


def pearson(a: np.ndarray, b: np.ndarray) -> Correlation:
    """:func:`scipy.stats.pearsonr` over the entries where both ``a`` and ``b`` (N,) are finite."""
    ok = np.isfinite(a) & np.isfinite(b)
    n = int(ok.sum())
    if n < 3:
        return Correlation(float("nan"), float("nan"), n, "fewer than 3 common samples")
    x, y = a[ok], b[ok]
    if np.ptp(x) == 0 or np.ptp(y) == 0:
        return Correlation(float("nan"), float("nan"), n, "a series is constant")
    with warnings.catch_warnings():
        warnings.simplefilter("error", NearConstantInputWarning)
        warnings.simplefilter("error", ConstantInputWarning)
        try:
            res = pearsonr(x, y)
        except (NearConstantInputWarning, ConstantInputWarning):
            return Correlation(float("nan"), float("nan"), n, "a series is nearly constant")
    return Correlation(float(res.statistic), float(res.pvalue), n)


def sliding_pearson(
    a: np.ndarray, b: np.ndarray, window: int, min_valid: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(centre index (M,), r (M,)) of Pearson r over each run of ``window`` consecutive samples of a and b.

    A window with fewer than ``min_valid`` (default: half the window, at least 3) samples where both have a
    value gets NaN: a correlation of a handful of points is noise, not a finding.
    """
    window = max(3, min(int(window), a.size))
    need = max(3, window // 2) if min_valid is None else max(3, int(min_valid))
    both = np.isfinite(a) & np.isfinite(b)
    centres = np.arange(a.size - window + 1) + (window - 1) / 2.0
    r = np.array(
        [
            pearson(a[i : i + window], b[i : i + window]).r if both[i : i + window].sum() >= need else np.nan
            for i in range(a.size - window + 1)
        ]
    )
    return centres, r

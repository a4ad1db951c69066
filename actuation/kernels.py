"""Compiled loops of the law's simulation (numba, cached on disk after the first compilation).

The fit (:mod:`actuation.identify`) simulates a channel's law along its whole pressure history (100 Hz, a
few thousand samples) for every parameter set it tries, a few thousand times per channel: the play
operator and the lag are sequential recurrences, which as Python loops cost ~1 ms per simulation, the
most of an identification's and a report's fitting time. The loops here are the same recurrences.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def play_kernel(curve_deg: np.ndarray, half_width_deg: float) -> np.ndarray:
    """The play (backlash) operator over ``curve_deg`` (M,) degrees, starting centred on the first."""
    out = np.empty_like(curve_deg)
    if curve_deg.size == 0:
        return out
    y = curve_deg[0]
    h = half_width_deg
    for k in range(curve_deg.size):
        f = curve_deg[k]
        if y < f - h:
            y = f - h
        elif y > f + h:
            y = f + h
        out[k] = y
    return out


@njit(cache=True, nogil=True)
def lag_kernel(step: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``x`` (M,) through a first-order lag whose step factor at sample k is ``step[k]`` (1 − e^(−Δt/τ))."""
    out = np.empty_like(x)
    if x.size == 0:
        return out
    y = x[0]
    for k in range(x.size):
        y += step[k] * (x[k] - y)
        out[k] = y
    return out


def warm_up() -> None:
    """Compile (or load from the cache) both loops now, not in the first fit."""
    x = np.linspace(0.0, 1.0, 4)
    play_kernel(x, 0.1)
    lag_kernel(np.full(4, 0.5), x)

"""One channel's static pressure → angle law with backlash hysteresis, and its inverse.

Units: pressures gauge kPa, angles degrees, times seconds. The model is the simulator's family on purpose
(a saturating curve through a backlash/play operator, then a first-order lag) because it is also what the
literature on fibre-reinforced soft actuators fits (a monotone static curve plus rate-independent play);
identification (:mod:`actuation.identify`) fits its parameters per channel from a sweep.

Branches: on the **loading** branch (pressure rising) the angle trails the curve by the play half-width
``h``, θ = f(p) − h; on **unloading** it leads it, θ = f(p) + h. The loop's full width is 2·h.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol, runtime_checkable

import numpy as np

from kinematics.geometry import HandGeometry
from kinematics.names import CHANNELS


class Branch(StrEnum):
    """Which side of the hysteresis loop a channel is on."""

    LOADING = "loading"  # pressure rising: θ = f(p) − h
    UNLOADING = "unloading"  # pressure falling: θ = f(p) + h


@runtime_checkable
class PressureAngleLaw(Protocol):
    """The role of one channel's law (what the angle controller and the report need)."""

    channel: str
    #: pressures (kPa) the law was identified over / may be commanded in: (lo, hi)
    range_kpa: tuple[float, float]
    #: full width of the hysteresis loop, degrees (2·h for a play operator)
    hysteresis_deg: float
    #: first-order lag from the static angle to the angle, seconds
    lag_s: float

    def theta_deg(self, pressure_kpa: float, branch: Branch) -> float:
        """Static angle (degrees) at ``pressure_kpa`` on ``branch``."""
        ...

    def pressure_kpa(self, theta_deg: float, branch: Branch) -> float:
        """The pressure (kPa) that holds ``theta_deg`` on ``branch``, clipped into :attr:`range_kpa`."""
        ...


_K = 1.5  # curvature of the saturation (the simulator's); tanh(k)/k keeps the slope at 0 the same both ways


@dataclass(frozen=True)
class SaturatingBacklashLaw:
    """θ = f(p) ∓ h with f(p) = A⁺·tanh(k·p/p⁺)/tanh(k) for p ≥ 0 and −A⁻·tanh(k·p/p⁻)/tanh(k) below.

    ``gain_pos_deg`` (A⁺, > 0) is the angle reached at ``ref_pos_kpa`` (p⁺, > 0); ``gain_neg_deg`` (A⁻, ≥ 0)
    the outward angle's magnitude at −``ref_neg_kpa``. ``half_width_deg`` is the play h (≥ 0).
    """

    channel: str
    gain_pos_deg: float
    ref_pos_kpa: float
    gain_neg_deg: float
    ref_neg_kpa: float
    half_width_deg: float
    lag_s: float
    range_kpa: tuple[float, float]
    curvature: float = _K

    @property
    def hysteresis_deg(self) -> float:
        return 2.0 * self.half_width_deg

    def curve_deg(self, pressure_kpa: float) -> float:
        """The loop's centre line f(p), degrees."""
        k, p = self.curvature, float(pressure_kpa)
        if p >= 0:
            return self.gain_pos_deg * math.tanh(k * p / self.ref_pos_kpa) / math.tanh(k)
        return self.gain_neg_deg * math.tanh(k * p / self.ref_neg_kpa) / math.tanh(k)

    def theta_deg(self, pressure_kpa: float, branch: Branch) -> float:
        sign = -1.0 if branch is Branch.LOADING else 1.0
        return self.curve_deg(pressure_kpa) + sign * self.half_width_deg

    def pressure_kpa(self, theta_deg: float, branch: Branch) -> float:
        # undo the play first, then the saturating curve; targets beyond the curve's asymptote map to the
        # range's end (the controller reports such a finger as unable to reach, it never drives past)
        sign = -1.0 if branch is Branch.LOADING else 1.0
        f = float(theta_deg) - sign * self.half_width_deg
        k, tk = self.curvature, math.tanh(self.curvature)
        lo, hi = self.range_kpa
        if f >= 0:
            x = f * tk / self.gain_pos_deg
            p = hi if x >= 1.0 else self.ref_pos_kpa / k * math.atanh(x)
        else:
            if self.gain_neg_deg <= 0:
                return max(lo, min(hi, 0.0))
            x = f * tk / self.gain_neg_deg
            p = lo if x <= -1.0 else self.ref_neg_kpa / k * math.atanh(x)
        return max(lo, min(hi, p))


def nominal_laws(
    geometry: HandGeometry | None = None,
    *,
    reach: float = 0.92,
    bend_ref_kpa: float = 150.0,
    suction_ref_kpa: float = 60.0,
    hysteresis_half_deg: float = 2.5,
    lag_s: float = 0.03,
    range_kpa: tuple[float, float] = (-60.0, 150.0),
) -> dict[str, SaturatingBacklashLaw]:
    """The design law of every channel (the hand as drawn, before identification), by channel name.

    The defaults are the simulator's nominal :class:`sim.plant.PlantParams`; a finger reaches ``reach`` of
    its geometric θ range at ``bend_ref_kpa`` (inward) and at −``suction_ref_kpa`` (outward).
    """
    g = geometry or HandGeometry()
    lo = [f.theta_range_deg[0] for f in g.fingers] + [p.range_deg[0] for p in g.palm]
    hi = [f.theta_range_deg[1] for f in g.fingers] + [p.range_deg[1] for p in g.palm]
    out = {}
    for name, a_lo, a_hi in zip(CHANNELS, np.asarray(lo, float), np.asarray(hi, float), strict=True):
        out[name] = SaturatingBacklashLaw(
            channel=name,
            gain_pos_deg=float(a_hi * reach),
            ref_pos_kpa=bend_ref_kpa,
            gain_neg_deg=float(-a_lo * reach),
            ref_neg_kpa=suction_ref_kpa,
            half_width_deg=hysteresis_half_deg,
            lag_s=lag_s,
            range_kpa=range_kpa,
        )
    return out

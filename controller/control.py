"""Per-channel control law: setpoint pass-through (the valve board regulates pressure) or a PID on the
measured pressure, with output limits and anti-windup.

All arrays are (9,) in CHANNELS order, kPa. The PID's output is the pressure command written to the valve
board: ``u = sp + kp·e + ki·∫e + kd·de/dt`` (setpoint feed-forward plus correction), clamped to
``[output_min, output_max]``. Anti-windup by conditional integration: the integrator does not grow while
the output is saturated in the direction the error pushes, and it is clamped so that its share alone
cannot exceed the output range.
"""

from __future__ import annotations

import numpy as np

from controller.trial import ChannelControl
from kinematics.names import CHANNELS


class ChannelController:
    """Computes outputs (9,) kPa from setpoints and measurements once per cycle."""

    def __init__(self, control: tuple[ChannelControl, ...], p_min: list[float], p_max: list[float]) -> None:
        n = len(CHANNELS)
        self.pid = np.array([c.mode == "pid" for c in control], dtype=bool)
        self.kp = np.array([c.kp for c in control], dtype=float)
        self.ki = np.array([c.ki for c in control], dtype=float)
        self.kd = np.array([c.kd for c in control], dtype=float)
        lo = [
            c.output_min_kpa if c.output_min_kpa is not None else p
            for c, p in zip(control, p_min, strict=True)
        ]
        hi = [
            c.output_max_kpa if c.output_max_kpa is not None else p
            for c, p in zip(control, p_max, strict=True)
        ]
        # never beyond the rig's limits, whatever the trial asks
        self.out_min = np.maximum(np.array(lo, dtype=float), np.array(p_min, dtype=float))
        self.out_max = np.minimum(np.array(hi, dtype=float), np.array(p_max, dtype=float))
        self.integral = np.zeros(n)
        self._last_error: np.ndarray | None = None

    def reset(self) -> None:
        self.integral[:] = 0.0
        self._last_error = None

    def update(self, setpoint: np.ndarray, measured: np.ndarray, dt: float) -> np.ndarray:
        """Outputs (9,) kPa. ``measured`` may hold NaN (no reading): those channels pass the setpoint."""
        out = np.clip(setpoint, self.out_min, self.out_max)
        if not self.pid.any():
            return out
        ok = self.pid & np.isfinite(measured)
        error = np.where(ok, setpoint - np.nan_to_num(measured), 0.0)
        deriv = np.zeros_like(error)
        if self._last_error is not None and dt > 0:
            deriv = (error - self._last_error) / dt
        self._last_error = error
        unsat = setpoint + self.kp * error + self.ki * self.integral + self.kd * deriv
        trial_integral = self.integral + error * dt
        u = setpoint + self.kp * error + self.ki * trial_integral + self.kd * deriv
        # conditional integration: freeze where the output saturates and the error pushes further out
        high = (unsat >= self.out_max) & (error > 0)
        low = (unsat <= self.out_min) & (error < 0)
        grow = ok & ~high & ~low
        self.integral = np.where(grow, trial_integral, self.integral)
        span = self.out_max - self.out_min
        with np.errstate(divide="ignore", invalid="ignore"):
            cap = np.where(self.ki > 0, span / np.where(self.ki > 0, self.ki, 1.0), 0.0)
        self.integral = np.clip(self.integral, -cap, cap)
        u = setpoint + self.kp * error + self.ki * self.integral + self.kd * deriv
        return np.where(ok, np.clip(u, self.out_min, self.out_max), out)

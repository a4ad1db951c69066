"""The simulated water-hydraulic plant: nine chambers, their valves, sensors and the bending they cause.

Per channel (arrays are (9,) in CHANNELS order, pressures gauge kPa):

- a proportional valve between the supply (positive) and the suction line (negative), driven by the
  valve board's own pressure loop: opening ``u = clip((setpoint - p) / band, -1, 1)`` with a first-order
  spool lag; flow through it goes as the square root of the pressure drop (orifice law);
- chamber compliance (``flow_gain`` folds the orifice coefficient and the compliance into kPa/s);
- a leak to atmosphere (``leak_per_s``·p) and a relief valve above ``relief_kpa``;
- venting: the chamber opens to atmosphere with time constant ``vent_tau_s``;
- a sensor with Gaussian noise and ADC quantisation (``adc_step_kpa``).

Bending follows pressure through a smooth saturating curve, inward (θ > 0) for positive pressure and
outward (θ < 0) for suction, through a backlash (play) operator for hysteresis and a first-order lag.
Each channel has its own pressure sensitivity (``gain``, the cast fingers differ: :data:`DEFAULT_GAIN`),
all of them lowered by ``wear``; an object may block chosen channels at an angle (``block``): the angle
stops there while the pressure keeps rising.
Palm actuators bend the palm the same way. The deflection φ of a finger is a small fixed bias plus a
coupling to its own pressure. Everything stays inside the ranges of :class:`kinematics.HandGeometry`.

The plant is deterministic: the same seed and the same sequence of calls give the same numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from hal.errors import RigConfigError
from kinematics.geometry import HandGeometry
from kinematics.model import HandConfig
from kinematics.names import CHANNELS, FINGERS, PALM

N = len(CHANNELS)
#: A step that moves no pressure (kPa), spool opening or angle (degrees) by more than this is at rest:
#: far below the sensors' noise and ADC step, and the remaining motion of a decaying mode is at most
#: about tau/dt times this.
REST_TOL = 1e-9
#: While integrating a long interval, check for rest every this many steps (a sim left alone after a
#: valve change catches up in a bounded time).
REST_CHECK = 32
#: The sensors' noise is drawn this many readings ahead.
NOISE_BLOCK = 256


#: Each channel's pressure sensitivity relative to the nominal finger (F1..F6, P1..P3): cast fingers
#: differ, by up to ±20 % here. ``[sim.gain]`` in rig.toml overrides single channels.
DEFAULT_GAIN: tuple[float, ...] = (1.00, 1.15, 0.85, 1.20, 0.80, 1.10, 1.00, 0.90, 1.10)
#: The gains rig.toml may set, and the largest wear: beyond them the "finger" is not one any more.
GAIN_RANGE = (0.5, 1.5)
WEAR_MAX = 0.9
NO_BLOCK: tuple[float, ...] = (math.inf,) * N


@dataclass(frozen=True)
class PlantParams:
    """Physical constants of the simulated rig (all may be overridden from rig.toml's ``[sim]``)."""

    supply_kpa: float = 250.0
    suction_kpa: float = -85.0
    band_kpa: float = 20.0
    flow_gain: float = 60.0  # kPa/s per sqrt(kPa) of drop, valve fully open
    spool_tau_s: float = 0.008
    leak_per_s: float = 0.05
    relief_kpa: float = 180.0
    relief_per_s: float = 60.0
    vent_tau_s: float = 0.04
    noise_kpa: float = 0.15
    adc_step_kpa: float = 0.2
    # bending: angle at +bend_ref_kpa and at -suction_ref_kpa (fraction of each range's end)
    bend_ref_kpa: float = 150.0
    suction_ref_kpa: float = 60.0
    reach: float = 0.92  # fraction of the geometry's range reached at the reference pressures
    hysteresis_deg: float = 2.5
    bend_tau_s: float = 0.03
    phi_coupling_deg_per_kpa: float = 0.02
    max_step_s: float = 0.002
    leak_fault_per_s: float = 3.0
    #: 0 = new; the sensitivity of every channel is multiplied by (1 − wear): wear = 0.2 bends 20 % less
    #: per kPa (at low pressure; the pressure that holds an angle rises by 1/(1 − wear))
    wear: float = 0.0
    #: (9,) each channel's pressure sensitivity: its curve is the nominal one at gain·(1 − wear)·p
    gain: tuple[float, ...] = DEFAULT_GAIN
    #: (9,) degrees: an object stops the channel's angle here (inward); inf = nothing in the way
    block: tuple[float, ...] = NO_BLOCK

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "[sim]") -> PlantParams:
        names = {f.name for f in fields(cls)} - {"gain", "block"}
        changes: dict[str, Any] = {}
        for key, value in data.items():
            if key in ("gain", "block"):
                changes[key] = _per_channel(key, value, where, getattr(cls(), key))
                continue
            if key not in names:
                raise RigConfigError(
                    f"{where}.{key}: unknown key (expected one of {', '.join(sorted(names))}, "
                    "or the tables [sim.gain] and [sim.block])"
                )
            changes[key] = _number(f"{where}.{key}", value)
        params = replace(cls(), **changes)
        if not params.suction_kpa < 0 < params.supply_kpa:
            raise RigConfigError(f"{where}: need suction_kpa < 0 < supply_kpa")
        if params.max_step_s <= 0 or params.band_kpa <= 0:
            raise RigConfigError(f"{where}: max_step_s and band_kpa must be positive")
        if not 0.0 <= params.wear <= WEAR_MAX:
            raise RigConfigError(f"{where}.wear: must be in 0..{WEAR_MAX} (0 = new), got {params.wear}")
        return params

    def sensitivity(self) -> np.ndarray:
        """(9,) the factor on each channel's pressure axis: gain·(1 − wear)."""
        return np.asarray(self.gain, dtype=float) * (1.0 - self.wear)


def _number(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise RigConfigError(f"{where}: must be a finite number, got {value!r}")
    return float(value)


def _per_channel(key: str, table: Any, where: str, base: tuple[float, ...]) -> tuple[float, ...]:
    """``[sim.gain]`` / ``[sim.block]``: channel → number, over ``base`` (the defaults)."""
    if not isinstance(table, dict):
        raise RigConfigError(f"{where}.{key}: expected a table of channels (e.g. [sim.{key}] F2 = 1.1)")
    out = list(base)
    g = HandGeometry()
    lo = [f.theta_range_deg[0] for f in g.fingers] + [pa.range_deg[0] for pa in g.palm]
    hi = [f.theta_range_deg[1] for f in g.fingers] + [pa.range_deg[1] for pa in g.palm]
    for name, value in table.items():
        if name not in CHANNELS:
            raise RigConfigError(
                f"{where}.{key}.{name}: unknown channel (expected one of {', '.join(CHANNELS)})"
            )
        i = CHANNELS.index(name)
        v = _number(f"{where}.{key}.{name}", value)
        if key == "gain" and not GAIN_RANGE[0] <= v <= GAIN_RANGE[1]:
            raise RigConfigError(f"{where}.gain.{name}: must be in {GAIN_RANGE[0]}..{GAIN_RANGE[1]}, got {v}")
        if key == "block" and not lo[i] <= v <= hi[i]:
            raise RigConfigError(
                f"{where}.block.{name}: {v}° is outside the channel's range {lo[i]}..{hi[i]}°"
            )
        out[i] = v
    return tuple(out)


#: Fixed deflection bias per finger, degrees: the fingers splay slightly, as cast ones do.
PHI_BIAS_DEG = np.array([3.0, 1.0, -1.0, -3.0, 4.0, -4.0])


@dataclass(frozen=True)
class TrueState:
    """The plant's ground truth at ``t_ns`` (monotonic ns).

    ``pressure_kpa`` (9,) true chamber pressures, ``measured_kpa`` (9,) what the sensors read,
    ``setpoint_kpa`` (9,), ``theta_deg`` (6,) and ``phi_deg`` (6,) for F1..F6, ``palm_deg`` (3,) for P1..P3.
    """

    t_ns: int
    pressure_kpa: np.ndarray
    measured_kpa: np.ndarray
    setpoint_kpa: np.ndarray
    theta_deg: np.ndarray
    phi_deg: np.ndarray
    palm_deg: np.ndarray
    relief_open: np.ndarray
    vented: bool
    pump_on: bool

    def hand_config(self) -> HandConfig:
        return HandConfig.from_degrees(palm=self.palm_deg, phi=self.phi_deg, theta=self.theta_deg)

    def to_dict(self) -> dict[str, Any]:
        return {
            "t_ns": self.t_ns,
            "pressure_kpa": self.pressure_kpa.tolist(),
            "measured_kpa": self.measured_kpa.tolist(),
            "setpoint_kpa": self.setpoint_kpa.tolist(),
            "theta_deg": self.theta_deg.tolist(),
            "phi_deg": self.phi_deg.tolist(),
            "palm_deg": self.palm_deg.tolist(),
            "relief_open": self.relief_open.tolist(),
            "vented": self.vented,
            "pump_on": self.pump_on,
        }


class Plant:
    """Nine chambers and the hand they bend. Advance it with :meth:`advance_to` (monotonic ns).

    Inputs: :attr:`setpoint` (9,) kPa, :attr:`pump_on`, :attr:`vented`. Faults: :attr:`stuck` (9,) bool
    freezes a sensor, :attr:`leak` (9,) bool adds a leak, :attr:`pump_failed` cuts supply and suction.
    """

    def __init__(
        self,
        params: PlantParams | None = None,
        seed: int = 0,
        geometry: HandGeometry | None = None,
        t0_ns: int = 0,
    ) -> None:
        self.p = params or PlantParams()
        self.rng = np.random.default_rng(seed)
        g = geometry or HandGeometry()
        self.t_ns = t0_ns
        self.pressure = np.zeros(N)
        self.spool = np.zeros(N)
        self.setpoint = np.zeros(N)
        self.pump_on = True
        self.vented = False
        self.pump_failed = False
        self.stuck = np.zeros(N, dtype=bool)
        self.leak = np.zeros(N, dtype=bool)
        self.relief_open = np.zeros(N, dtype=bool)
        self._stuck_value = np.zeros(N)
        # angle ranges, degrees: fingers' θ, then palm φ, so one (9,) vector drives all bending
        lo = [f.theta_range_deg[0] for f in g.fingers] + [pa.range_deg[0] for pa in g.palm]
        hi = [f.theta_range_deg[1] for f in g.fingers] + [pa.range_deg[1] for pa in g.palm]
        self.angle_lo = np.array(lo, dtype=float)
        self.angle_hi = np.array(hi, dtype=float)
        self.phi_lim = np.array([min(-f.phi_range_deg[0], f.phi_range_deg[1]) for f in g.fingers]) * 0.9
        self.angle = np.zeros(N)  # θ_F1..F6, φ_P1..P3, degrees (stopped by the blocking object)
        self._free = np.zeros(N)  # the angle without the object (the lag's state)
        self._sens = self.p.sensitivity()
        self._block = np.asarray(self.p.block, dtype=float)
        self._play = np.zeros(N)  # backlash output (before the lag)
        self._rest_inputs: tuple | None = None  # the inputs when the state came to rest, else None
        self._noise = np.empty((0, N))  # sensor noise (NOISE_BLOCK, N) kPa drawn ahead, used row by row
        self._noise_next = 0
        self.measured = self._sense()

    # -- dynamics -------------------------------------------------------------------------------------
    def advance_to(self, t_ns: int) -> None:
        """Integrate from the current time to ``t_ns`` in steps of at most ``max_step_s``.

        At rest (the last step changed no state variable by more than :data:`REST_TOL`, and no input
        changed since) the state is a fixed point of the step, so time just moves on: an idle rig costs
        no integration. Only the sensors are read again (fresh noise).
        """
        dt_total = (t_ns - self.t_ns) * 1e-9
        if dt_total <= 0:
            return
        if not self.resting():
            self._rest_inputs = None
            n = max(1, math.ceil(dt_total / self.p.max_step_s))
            dt = dt_total / n
            for k in range(n):
                if k == n - 1 or k % REST_CHECK == REST_CHECK - 1:
                    # every REST_CHECK steps and on the last one: did the state stop moving?
                    if self._settling_step(dt):
                        break  # a fixed point: the remaining steps would change nothing
                else:
                    self._step(dt)
        self.t_ns = t_ns
        self.measured = self._sense()

    def resting(self) -> bool:
        """Whether the plant is at rest and its inputs are as they were when it came to rest."""
        return self._rest_inputs is not None and self._rest_inputs == self._inputs()

    def _inputs(self) -> tuple:
        """Everything the dynamics depend on besides the state (the sensors' faults do not count)."""
        return (self.setpoint.tobytes(), self.leak.tobytes(), self.vented, self.pump_on, self.pump_failed)

    def _settling_step(self, dt: float) -> bool:
        """One step; True (and the rest noted) when it changed no state variable by more than REST_TOL."""
        before = (self.pressure, self.spool.copy(), self._free.copy(), self._play.copy())
        self._step(dt)
        after = (self.pressure, self.spool, self._free, self._play)
        if all(float(np.max(np.abs(a - b))) <= REST_TOL for a, b in zip(after, before, strict=True)):
            self._rest_inputs = self._inputs()
            return True
        return False

    def _step(self, dt: float) -> None:
        p, prm = self.pressure, self.p
        if self.vented:
            self.spool[:] = 0.0
            dp = -p / prm.vent_tau_s
        else:
            target = np.clip((self.setpoint - p) / prm.band_kpa, -1.0, 1.0)
            self.spool += (target - self.spool) * min(dt / prm.spool_tau_s, 1.0)
            powered = self.pump_on and not self.pump_failed
            supply = prm.supply_kpa if powered else 0.0
            suction = prm.suction_kpa if powered else 0.0
            u = self.spool
            fill = np.where(u > 0, u * np.sqrt(np.maximum(supply - p, 0.0)), 0.0)
            drain = np.where(u < 0, u * np.sqrt(np.maximum(p - suction, 0.0)), 0.0)
            dp = prm.flow_gain * (fill + drain)
        leak = prm.leak_per_s + np.where(self.leak, prm.leak_fault_per_s, 0.0)
        dp = dp - leak * p
        self.relief_open = p > prm.relief_kpa
        dp = dp - np.where(self.relief_open, prm.relief_per_s * (p - prm.relief_kpa), 0.0)
        self.pressure = p + dp * dt
        # bending: saturating curve → backlash (hysteresis) → first-order lag
        eq = self._angle_of(self.pressure)
        h = prm.hysteresis_deg
        self._play = np.clip(self._play, eq - h, eq + h)
        self._free += (self._play - self._free) * min(dt / prm.bend_tau_s, 1.0)
        # the object stops the finger, not the actuator: the pressure (and the free angle) keep rising
        self.angle = np.minimum(self._free, self._block)

    def _angle_of(self, kpa: np.ndarray) -> np.ndarray:
        """Equilibrium angle (9,) degrees of each channel at pressure ``kpa`` (9,): the nominal curve at
        the channel's sensitivity times the pressure, stopped at the geometry's range."""
        prm = self.p
        kpa = kpa * self._sens
        k = 1.5  # curvature of the saturation; tanh(k)/k scaling keeps the slope at 0 the same both ways
        pos = self.angle_hi * prm.reach * np.tanh(k * kpa / prm.bend_ref_kpa) / math.tanh(k)
        neg = -self.angle_lo * prm.reach * np.tanh(k * kpa / prm.suction_ref_kpa) / math.tanh(k)
        out = np.where(kpa >= 0, pos, neg)
        return np.clip(out, self.angle_lo, self.angle_hi)

    def _sense(self) -> np.ndarray:
        prm = self.p
        if self._noise_next == len(self._noise):  # the sensors' noise drawn in blocks: one draw costs
            self._noise = self.rng.normal(0.0, prm.noise_kpa, (NOISE_BLOCK, N))  # as much as a block
            self._noise_next = 0
        noisy = self.pressure + self._noise[self._noise_next]
        self._noise_next += 1
        value = np.round(noisy / prm.adc_step_kpa) * prm.adc_step_kpa
        if self.stuck.any():
            value[self.stuck] = self._stuck_value[self.stuck]
        self._stuck_value = value
        return value

    # -- inputs and faults ----------------------------------------------------------------------------
    def vent(self, on: bool = True) -> None:
        self.vented = on
        if on:
            self.setpoint[:] = 0.0

    # -- outputs --------------------------------------------------------------------------------------
    def phi_deg(self) -> np.ndarray:
        """Finger deflections (6,) degrees: bias plus coupling to the finger's own pressure."""
        phi = PHI_BIAS_DEG + self.p.phi_coupling_deg_per_kpa * self.pressure[: len(FINGERS)]
        return np.clip(phi, -self.phi_lim, self.phi_lim)

    def state(self) -> TrueState:
        nf = len(FINGERS)
        return TrueState(
            t_ns=self.t_ns,
            pressure_kpa=self.pressure.copy(),
            measured_kpa=self.measured.copy(),
            setpoint_kpa=self.setpoint.copy(),
            theta_deg=self.angle[:nf].copy(),
            phi_deg=self.phi_deg(),
            palm_deg=self.angle[nf : nf + len(PALM)].copy(),
            relief_open=self.relief_open.copy(),
            vented=self.vented,
            pump_on=self.pump_on and not self.pump_failed,
        )

    def hand_config(self) -> tuple[int, HandConfig]:
        """``(t_ns, HandConfig)``: the hand's true configuration now (radians inside HandConfig)."""
        s = self.state()
        return s.t_ns, s.hand_config()

"""Closed-loop bending-angle control: angle targets per finger in, pressure setpoints out.

Units: angles θ in degrees, pressures gauge kPa, times ``time.monotonic_ns()`` (one clock for every process
of the machine, so a pose's capture time from the camera's side compares with the loop's). Arrays of
fingers are (6,) in :data:`kinematics.names.FINGERS` order; a finger's channel has the same name.

Per finger under angle control (:class:`FingerLoop`), every control cycle:

1. **Branch.** The hysteresis branch follows the commanded direction: a target rising → loading, falling →
   unloading (a still target keeps the branch it is on).
2. **Model.** The finger's law (:class:`actuation.PressureAngleLaw`) is run on the *measured* pressure:
   its centre curve through a play operator of the law's half-width and its first-order lag give the angle
   the law predicts now, kept for the last second (a pose is compared with the prediction at its own
   capture time, so the camera's latency never reads as a model error).
3. **Feed-forward.** The pressure is the law's inverse on the branch, ``p = law⁻¹(target − m̂ + i)``,
   clipped to the channel's limits; the pressure loop below (the valve board's, or the trial's PID) and the
   safety layer (limits, slew, interlocks) take it as any other setpoint.

On every pose (the reconstructed θ, at most one per camera frame), the **outer loop**:

- ``m = θ_pose − θ_model(t_capture)`` is the law's error at the finger's operating point; ``m̂`` follows it
  with a first-order filter (integral action on the model error) of time constant
  ``τ = outer_periods · (latency + frame period)``, both measured online from the poses (the latency as
  arrival − capture, the period between captures), so the outer loop's bandwidth 1/(2πτ) stays well under
  1/(latency + frame period), the rate at which it can see its own effect;
- ``i`` integrates the remaining tracking error ``target − θ_pose`` (what a pressure loop that does not
  reach its setpoint leaves), ``i += residual_gain · e``, and only on a pose captured at least ``settle_s``
  (the pressure loop and the bending lag) after the previous correction, with the target unchanged since
  that correction: each correction is judged on poses that already show the previous one, so corrections
  come at most once per latency + settle + frame period;
- anti-windup: neither moves while the pressure is at a limit in the direction the error asks for, and
  ``|−m̂ + i|`` never exceeds ``max_correction_deg``.

**Pressure ratio.** Poses at rest also estimate the finger's pressure ratio (the pressure it takes for
an angle over its law's: wear scales the law's pressure axis, so its error differs from angle to angle);
a new target (a step, or control starting again) begins with the ``m̂`` that ratio predicts there, plus
what ``m̂`` held beyond it at the old target. Kept for the trial; dropped when the finger is found blocked.

**Blocked.** A finger whose θ (smoothed with the time constant ``pose_smooth_s`` on the poses' capture
times, so the check takes as long at any frame rate) stays short of its target by more than ``block_tol_deg`` for
``block_time_s`` while θ moves less than ``block_motion_deg`` and its pressure is at its limit, or the
correction is at its bound, or the model's angle (the pressure) rises without θ following, is *blocked*:
it holds the pressure it has, its corrections stop, and it is reported ("F3 blocked at 35.2°") once, until
its next target.

**Vision loss.** No pose of a finger for longer than ``pose_hold_s``: its pressure is held where it is
(one event); for longer than ``pose_fault_s``: a trip (the runner vents and latches FAULT). A pose back
releases the hold.

It runs in the control loop's process, beside the trial program (see docs/controller.md, "Angle control").
"""

from __future__ import annotations

import collections
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from actuation import Branch, PressureAngleLaw
from kinematics.names import CHANNELS, FINGERS

NF = len(FINGERS)


@dataclass(frozen=True)
class AngleSettings:
    """The outer loop's tuning (see the module docstring) and the vision-loss times (rig.toml's
    ``[rig] pose_hold_s``, ``pose_fault_s``)."""

    outer_periods: float = 2.0
    residual_gain: float = 0.1
    settle_s: float = 0.08
    max_correction_deg: float = 15.0
    rest_deg: float = 0.2
    learn_rest_deg: float = 3.0
    #: how far below the play's output a target must be before the finger is unloaded (and above, loaded
    #: again): noise on the correction must not walk it across the play and back (deg)
    reverse_deg: float = 0.6
    learnt_deg: float = 0.5
    residual_deadband_deg: float = 0.3
    pressure_smooth_s: float = 0.02
    residual_window_deg: float = 3.0
    block_tol_deg: float = 2.0
    block_time_s: float = 0.5
    block_motion_deg: float = 1.0
    #: the poses' θ is smoothed (for the blocked check and the residual's error) with this time constant
    #: (s), on the poses' capture times: the share of 0.3 per pose it had at 30 fps. A share per pose
    #: made the smoothing's memory, and with it the blocked check's delay, grow with the time between
    #: poses: some eight poses to settle, 4.5 s at a starved camera's 2.5 poses/s
    pose_smooth_s: float = 0.0934
    direction_eps_deg: float = 0.05
    #: how far a frame's stamp (its arrival at the reader) may be from its exposure (s): the model error
    #: is learnt only where the model moves less than rest_deg in that time
    stamp_uncertainty_s: float = 0.1
    #: how far a frame's exposure may be before its stamp when the host is loaded (s): the model error is
    #: learnt only where the target moved less than learn_rest_deg in that time, the settling time and
    #: the law's lag before the stamp (under load frames came
    #: 0.2–0.3 s after their exposure, and the first pose after a step, exposed before it, read as a
    #: 60° model error: the next step overshot by 15°)
    target_uncertainty_s: float = 0.35
    #: a pose whose capture time is its frame's exposure, stamped by the camera (hal.jpeg_stamp): the two
    #: uncertainties above are this instead (the exposure's own length and the clocks'), and the outer
    #: loop's time constant is exact_outer_periods · (latency + frame period): compared with the model at
    #: the true capture time, the camera's latency no longer reads as a model error in a transient
    exact_uncertainty_s: float = 0.02
    exact_outer_periods: float = 1.0
    pose_hold_s: float = 0.3
    pose_fault_s: float = 1.5
    #: the finger's pressure ratio (the pressure it takes for an angle against its law's) is learnt from
    #: poses at rest at this angle or more (deg): below, the reconstruction's own error (half a degree at
    #: 10° is 5 % of the ratio) would be carried, four times over, to a 40° step
    ratio_min_deg: float = 15.0
    #: each estimate weighs |θ| / ratio_ref_deg (one at a small angle rests on little bend) and the older
    #: ones fade by ratio_memory per estimate; its bounds
    ratio_ref_deg: float = 30.0
    ratio_memory: float = 0.95
    ratio_bounds: tuple[float, float] = (0.5, 2.0)
    #: estimates before a new target is fed forward through the ratio, and the least change of target
    #: that is (deg; a ramp's cycle-by-cycle change is not: the outer loop follows it)
    ratio_poses: int = 3
    seed_step_deg: float = 1.0
    #: a ratio this far from 1 on at least ratio_note_poses estimates is said once a trial (a "ratio"
    #: note): the finger's law is that far off, and identifying it again is the lasting remedy
    ratio_note: float = 0.1
    ratio_note_poses: int = 10
    #: assumed before the first poses measure them (s): a 30 fps camera and a typical latency
    default_period_s: float = 1 / 30
    default_latency_s: float = 0.05

    def outer_tau_s(self, latency_s: float, period_s: float, exact: bool) -> float:
        """The outer loop's time constant (s) for a camera of this latency and frame period, its poses
        timed by their stamped exposure (``exact``) or by their arrival."""
        return (self.exact_outer_periods if exact else self.outer_periods) * (latency_s + period_s)

    @classmethod
    def feed_forward(cls, **changes: float) -> AngleSettings:
        """The law's inverse alone, the open loop a closed one is compared with: no outer loop (either
        timing), no residual integral and no pressure ratio; ``changes`` as the other fields."""
        return cls(
            outer_periods=1e12, exact_outer_periods=1e12, residual_gain=0.0, ratio_poses=2**31, **changes
        )


@dataclass
class AngleNote:
    """Something to tell the operator: ``kind`` "blocked", "pose-hold", "pose-back", "ratio" or "fault"."""

    kind: str
    finger: str
    message: str


@dataclass
class AngleOutput:
    """One cycle: ``kpa`` (6,) pressure setpoints (NaN for fingers not under angle control), ``notes``
    (each said once), ``trip`` a reason to vent and latch FAULT (vision lost too long)."""

    kpa: np.ndarray
    notes: list[AngleNote] = field(default_factory=list)
    trip: str | None = None


class _Timing:
    """The camera's frame period and frame-to-pose latency, measured from the poses (exponential means)."""

    def __init__(self, settings: AngleSettings) -> None:
        self.period_s = settings.default_period_s
        self.latency_s = settings.default_latency_s
        self._last_capture: int | None = None
        self.poses = 0

    def seen(self, capture_ns: int, arrival_ns: int) -> None:
        a = 0.1
        if self._last_capture is not None and capture_ns > self._last_capture:
            dt = (capture_ns - self._last_capture) / 1e9
            if dt < 1.0:  # a gap (no frames) is not the camera's rate
                self.period_s += a * (dt - self.period_s)
        self._last_capture = max(capture_ns, self._last_capture or capture_ns)
        self.latency_s += a * (max(0.0, (arrival_ns - capture_ns) / 1e9) - self.latency_s)
        self.poses += 1


class FingerLoop:
    """One finger's angle loop on its ``law``, its channel's limits ``p_min``/``p_max`` (kPa)."""

    def __init__(
        self, name: str, law: PressureAngleLaw, p_min: float, p_max: float, s: AngleSettings
    ) -> None:
        self.name = name
        self.law = law
        self.p_min, self.p_max = float(p_min), float(p_max)
        self.s = s
        self.half = law.hysteresis_deg / 2.0
        self.branch = Branch.LOADING
        self.target = math.nan  # degrees; NaN: not under angle control
        self.m_hat = 0.0  # the law's error at the operating point (deg)
        self.integral = 0.0  # the residual tracking correction (deg)
        self.kpa = 0.0  # the last pressure commanded
        self.at_limit = 0  # +1 at p_max, -1 at p_min, 0 inside
        self.blocked = False
        self.held = False
        self._play: float | None = None  # the play operator's output (deg)
        self._kpa_f: float | None = None  # the measured pressure, smoothed (kPa)
        self._model = 0.0  # the law's angle now, lagged (deg)
        # 4 s of cycles: a loaded host's poses arrive a second or more after their capture
        self._model_hist: collections.deque[tuple[int, float, float]] = collections.deque(maxlen=400)
        self._last_correction_ns = 0
        self._target_since_ns = 0
        self._last_pose_ns = 0  # capture time of the newest pose (or the start of control)
        self._last_arrival_ns = 0  # ... and when the newest pose arrived
        self._stall: tuple[int, float, float] | None = None  # (since ns, θ then, model then)
        self.theta: float = math.nan  # the newest pose's θ
        self.theta_f: float = math.nan  # the poses' θ, smoothed (for the blocked check: noise is not motion)
        self._centre = math.nan  # the law's centre line at the smoothed pressure (deg)
        self.forget()

    def forget(self) -> None:
        """The pressure ratio learnt so far is dropped (a new trial starts from the identified law)."""
        self.ratio = 1.0  # the pressure the finger takes for an angle / its law's pressure for it
        self.ratio_poses = 0  # the estimates it rests on
        self._ratio_weight = 0.0
        self._ratio_said = False

    def ratio_note(self) -> AngleNote | None:
        """Once a trial, when the learnt pressure ratio says the finger's law is off (see AngleSettings)."""
        s = self.s
        if self._ratio_said or self.ratio_poses < s.ratio_note_poses or abs(self.ratio - 1.0) < s.ratio_note:
            return None
        self._ratio_said = True
        return AngleNote(
            "ratio",
            self.name,
            f"{self.name} takes {self.ratio:.2f}× the pressure its law gives for its angle (from "
            f"{self.ratio_poses} poses at rest): the law is {abs(self.ratio - 1.0) * 100:.0f} % off; angle "
            "control makes up for it, `softhand identify` measures it again",
        )

    # -- targets -------------------------------------------------------------------------------------
    def start(self, now_ns: int, kpa_now: float) -> None:
        """Angle control begins now, from the pressure the channel holds. The model starts again from the
        pressure (its history, the play and the poses' smoothing too): kept from an earlier stretch of
        control (before a vent, say), the model's stale angle and the poses taken while control was off
        read as a model error of the finger's whole travel (a 60° step after a vent overshot by 12–15°)."""
        self.kpa = kpa_now
        self.m_hat = self.integral = 0.0
        self._model_hist.clear()
        self._play = self._kpa_f = None
        self.theta = self.theta_f = math.nan
        self._last_pose_ns = self._last_arrival_ns = now_ns
        self._last_correction_ns = now_ns
        self._target_since_ns = now_ns
        self.blocked = self.held = False
        self._stall = None

    def set_target(self, now_ns: int, target: float) -> None:
        old, old_branch = self.target, self.branch
        jump = not math.isfinite(old)  # control (re)starts
        if not jump:
            d = target - self.target
            if d > 1e-9:
                self.branch = Branch.LOADING
            elif d < -1e-9:
                self.branch = Branch.UNLOADING
            if abs(d) > 1e-9:
                self._target_since_ns = now_ns
                self.blocked = False
                self._stall = None
            jump = abs(d) >= self.s.seed_step_deg
        self.target = target
        if jump and self.ratio_poses >= self.s.ratio_poses:
            # the model error at the new target: the ratio's share there, and what the old one held beyond it
            # (so that a law right but for an offset keeps the offset it has learnt; none when control
            # starts). Worked out only here, not every cycle: a ramp sets a new target each one
            offset = 0.0 if not math.isfinite(old) else self.m_hat - self._ratio_error(old, old_branch)
            self.m_hat = self._ratio_error(target, self.branch) + offset
            self._bound()

    def _ratio_error(self, target: float, branch: Branch) -> float:
        """The model error the learnt pressure ratio predicts at ``target`` on ``branch``: less the law's
        angle at the pressure the finger takes for it (the ratio times the law's; deg). A new target is
        fed forward through it, as the finger bends and not as its law says: a worn finger's whole error
        would otherwise wait for the outer loop, which learns only once the target has stood still for
        longer than a frame can be late."""
        lo, hi = max(self.p_min, self.law.range_kpa[0]), min(self.p_max, self.law.range_kpa[1])
        p = min(max(self.ratio * self.law.pressure_kpa(target, branch), lo), hi)
        return target - self.law.theta_deg(p, branch)

    # -- the model on the measured pressure ---------------------------------------------------------
    def observe_pressure(self, now_ns: int, kpa: float, dt: float) -> None:
        # smoothed first: the play operator follows the extremes of its input, so the sensor's noise
        # would ratchet it up (and down) by its peaks
        if self._kpa_f is None:
            self._kpa_f = kpa
        self._kpa_f += (kpa - self._kpa_f) * (1.0 - math.exp(-dt / self.s.pressure_smooth_s))
        kpa = self._kpa_f
        centre = (self.law.theta_deg(kpa, Branch.LOADING) + self.law.theta_deg(kpa, Branch.UNLOADING)) / 2
        self._centre = centre
        if self._play is None:
            self._play = self._model = centre  # where in the play it starts is unknown: its middle
        self._play = min(max(self._play, centre - self.half), centre + self.half)
        lag = max(self.law.lag_s, 1e-6)
        self._model += (self._play - self._model) * (1.0 - math.exp(-dt / lag))
        self._model_hist.append((now_ns, self._model, self.target))

    def model_at(self, t_ns: int) -> float:
        """The model's angle at ``t_ns`` (the nearest kept; NaN before any)."""
        return self._history_at(t_ns, 1)

    def target_at(self, t_ns: int) -> float:
        """The target at ``t_ns`` (the nearest kept; NaN before the history, e.g. before control began)."""
        if not self._model_hist or t_ns < self._model_hist[0][0]:
            return math.nan
        return self._history_at(t_ns, 2)

    def _history_at(self, t_ns: int, k: int) -> float:
        if not self._model_hist:
            return math.nan
        # newest first: a pose's capture time is a few cycles back, so the walk is short
        later = None
        for h in reversed(self._model_hist):
            if h[0] <= t_ns:
                return h[k] if later is None or t_ns - h[0] <= later[0] - t_ns else later[k]
            later = h
        return later[k]  # older than the history kept: its oldest

    # -- poses -------------------------------------------------------------------------------------
    def pose(
        self,
        theta: float,
        capture_ns: int,
        timing: _Timing,
        arrival_ns: int | None = None,
        exact: bool = False,
    ) -> None:
        """A reconstructed θ captured at ``capture_ns`` (arrived at ``arrival_ns``, default the capture;
        ``exact``: the capture is the frame's stamped exposure, not its arrival): the outer loop's
        corrections."""
        since_s = (capture_ns - self._last_pose_ns) / 1e9
        self._last_pose_ns = max(self._last_pose_ns, capture_ns)
        self._last_arrival_ns = max(self._last_arrival_ns, capture_ns if arrival_ns is None else arrival_ns)
        self.theta = theta
        self.theta_f = self._smoothed(theta, since_s)
        if not math.isfinite(self.target) or self.blocked:
            return
        e = self.target - theta
        pushing = (e > 0 and self.at_limit > 0) or (e < 0 and self.at_limit < 0)
        model = self.model_at(capture_ns)
        still, moved = self._still(capture_ns, model, exact)
        if not pushing and math.isfinite(model) and still:
            g = min(1.0, timing.period_s / self.s.outer_tau_s(timing.latency_s, timing.period_s, exact))
            self.m_hat += g * ((theta - model) - self.m_hat)
        steady = capture_ns >= self._target_since_ns + int((self.s.settle_s + self.law.lag_s) * 1e9)
        if steady and still and not pushing:
            self._residual(theta, model, capture_ns, timing)
            if moved < self.s.learnt_deg:
                self._learn_ratio(theta, model)
        self._bound()

    def _smoothed(self, theta: float, since_s: float) -> float:
        """The smoothed θ (deg) with a pose ``theta`` captured ``since_s`` after the one before: a
        first-order filter of time constant ``pose_smooth_s`` (a pose no newer than the last: no weight)."""
        if not math.isfinite(self.theta_f):
            return theta
        share = 1.0 - math.exp(-max(since_s, 0.0) / self.s.pose_smooth_s)
        return self.theta_f + share * (theta - self.theta_f)

    def _residual(self, theta: float, model: float, capture_ns: int, timing: _Timing) -> None:
        """The slow integral's correction from a pose at rest after the target's settling time."""
        settled = capture_ns >= self._last_correction_ns + int(self.s.settle_s * 1e9)
        # the residual only once the plant has come to rest near the target (the model error m̂ does the
        # transient; an integral of a transient's error is what overshoots)
        # and only once the model error is learnt: what is left is the pressure loop's (m̂ does the rest)
        learnt = math.isfinite(model) and abs((theta - model) - self.m_hat) < self.s.learnt_deg
        e_f = self.target - self.theta_f  # the poses smoothed: one pose's noise is not an error to correct
        wanted = self.s.residual_deadband_deg < abs(e_f) < self.s.residual_window_deg
        wanted = wanted and abs(theta - self.theta_f) < self.s.learnt_deg  # the smoothing caught up
        if settled and learnt and wanted:
            self.integral += self.s.residual_gain * e_f
            self._last_correction_ns = capture_ns + int(timing.latency_s * 1e9)

    def _still(self, capture_ns: int, model: float, exact: bool) -> tuple[bool, float]:
        """Whether the model error may be learnt from a pose captured at ``capture_ns`` (the model's angle
        ``model`` then; ``exact``: an exposure stamp), and how far the model moved over the stamp's
        uncertainty before it (deg)."""
        s = self.s
        stamp_s, target_s = (
            (s.exact_uncertainty_s, s.exact_uncertainty_s)
            if exact
            else (s.stamp_uncertainty_s, s.target_uncertainty_s)
        )
        earlier = self.model_at(capture_ns - int(stamp_s * 1e9))
        # a frame stamped on arrival came an unknown time after its exposure (a stamped exposure: to the
        # exposure's length): learn the model's error only where the model stood still over that time (in
        # a transient, the stamp's error would read as a model error and overshoot)
        moved = abs(model - earlier)
        # and only where the target stood still over the longer time a loaded host may take to deliver a
        # frame, and the plant's response to it (the pressure loop, the bending lag): a pose exposed
        # before a step or in the rise after it must not read as the model's error after it (the model's
        # own stillness is not asked for that long: each correction of m̂ moves it)
        window_s = target_s + s.settle_s + self.law.lag_s
        before = self.target_at(capture_ns - int(window_s * 1e9))
        still = moved < s.learn_rest_deg and abs(self.target - before) < s.learn_rest_deg
        return still, moved  # not still when either is NaN

    def _learn_ratio(self, theta: float, model: float) -> None:
        """One estimate of the pressure ratio from a pose ``theta`` at rest and the model's angle ``model`` at
        its capture: the law's pressure for the model's angle (what the finger had then,
        lag included) over the law's pressure for the angle seen, on the branch the finger is on. Only
        where the model sits on that branch (not inside the play) and both pressures are well inside the
        law's range (its inverse saturates at the ends)."""
        edge = self._centre - self.half if self.branch is Branch.LOADING else self._centre + self.half
        if self._play is None or abs(self._play - edge) > 0.05 or abs(theta) < self.s.ratio_min_deg:
            return
        lo, hi = self.law.range_kpa
        had, law_p = self.law.pressure_kpa(model, self.branch), self.law.pressure_kpa(theta, self.branch)
        if had * law_p <= 0.0 or not (lo < had < hi and lo < law_p < hi):
            return
        r = min(max(had / law_p, self.s.ratio_bounds[0]), self.s.ratio_bounds[1])
        w = abs(theta) / self.s.ratio_ref_deg
        self._ratio_weight = self.s.ratio_memory * self._ratio_weight + w
        self.ratio += w / self._ratio_weight * (r - self.ratio)  # a weighted mean that forgets slowly
        self.ratio_poses += 1

    def _bound(self) -> None:
        c = self.integral - self.m_hat
        bound = self.s.max_correction_deg
        if abs(c) > bound:
            excess = c - math.copysign(bound, c)
            self.integral -= excess  # the residual gives way first, the model error is measured
            if abs(self.integral - self.m_hat) > bound:
                self.m_hat = self.integral - math.copysign(bound, c)

    def at_bound(self) -> bool:
        return abs(self.integral - self.m_hat) >= self.s.max_correction_deg - 1e-9

    # -- the command ---------------------------------------------------------------------------------
    def command(self) -> float:
        """The pressure (kPa) for this cycle (the one it holds while blocked or without poses)."""
        if self.blocked or self.held:
            return self.kpa
        want = self.target - self.m_hat + self.integral  # in the law's terms
        z = self._play
        eps = self.s.direction_eps_deg
        if z is not None:  # the branch the finger is on is the side of the play it must move to
            if self.branch is Branch.LOADING and want < z - self.s.reverse_deg:
                self.branch = Branch.UNLOADING
            elif self.branch is Branch.UNLOADING and want > z + self.s.reverse_deg:
                self.branch = Branch.LOADING
        going = want - z if z is not None else math.inf
        if z is not None and (abs(going) <= eps or (going < 0) == (self.branch is Branch.LOADING)):
            p = self.kpa  # the play holds it there (within reverse_deg): any pressure across it would do
        else:
            p = self.law.pressure_kpa(want, self.branch)
        lo, hi = max(self.p_min, self.law.range_kpa[0]), min(self.p_max, self.law.range_kpa[1])
        self.kpa = min(max(p, lo), hi)
        self.at_limit = 1 if self.kpa >= hi - 1e-9 else -1 if self.kpa <= lo + 1e-9 else 0
        return self.kpa

    def check_blocked(self, now_ns: int) -> AngleNote | None:
        """Whether the finger has just been found blocked (see the module docstring)."""
        th = self.theta_f
        if self.blocked or not (math.isfinite(th) and math.isfinite(self.target)):
            return None
        e = self.target - th
        if abs(e) <= self.s.block_tol_deg:
            self._stall = None
            return None
        # on the poses' own clock (their capture times), against the model at those times: poses that come
        # late or seldom (a loaded host, a slow camera) must not look like a finger that stopped moving
        t = self._last_pose_ns
        if self._stall is None or abs(th - self._stall[1]) > self.s.block_motion_deg:
            self._stall = (t, th, self.model_at(t))
            return None
        since, _, model_then = self._stall
        if t - since < self.s.block_time_s * 1e9:
            return None
        rising = (self.model_at(t) - model_then) * math.copysign(1.0, e) > self.s.block_tol_deg
        if not (self.at_limit * e > 0 or self.at_bound() or rising):
            return None
        self.blocked = True
        self.forget()  # what the poses taught while the object held the finger was the object's, not its
        why = (
            f"{self.kpa:.0f} kPa at its limit"
            if self.at_limit * e > 0
            else f"{self.kpa:.0f} kPa, θ not following"
        )
        return AngleNote(
            "blocked", self.name, f"{self.name} blocked at {th:.1f}° (target {self.target:g}°, {why})"
        )

    def check_vision(self, now_ns: int) -> tuple[AngleNote | None, str | None]:
        """The vision-loss hold and fault of this finger: (a note, a trip reason)."""
        # how long since a pose came, not since the newest was exposed: a camera that stamps its exposures
        # delivers them its latency later, and that latency is no loss of vision
        age = (now_ns - self._last_arrival_ns) / 1e9
        if age > self.s.pose_fault_s:
            return None, (
                f"no pose of {self.name} for {age:.2f} s (rig pose_fault_s = {self.s.pose_fault_s:g} s) while "
                "under angle control; vented"
            )
        if age > self.s.pose_hold_s and not self.held:
            self.held = True
            return AngleNote(
                "pose-hold",
                self.name,
                f"no pose of {self.name} for {age:.2f} s (pose_hold_s = {self.s.pose_hold_s:g} s): holding "
                f"{self.kpa:.1f} kPa",
            ), None
        if age <= self.s.pose_hold_s and self.held:
            self.held = False
            return AngleNote("pose-back", self.name, f"pose of {self.name} back: angle control resumes"), None
        return None, None


class AngleController:
    """Every finger's :class:`FingerLoop`. ``laws`` by channel name (at least F1..F6); ``p_min``/``p_max``
    (9,) kPa, the rig's limits. Thread use: :meth:`offer` from any thread (the reconstruction's), the rest
    on the control loop's."""

    def __init__(
        self,
        laws: Mapping[str, PressureAngleLaw],
        p_min: np.ndarray,
        p_max: np.ndarray,
        settings: AngleSettings | None = None,
    ) -> None:
        self.settings = settings or AngleSettings()
        self.loops = [
            FingerLoop(f, laws[f], p_min[CHANNELS.index(f)], p_max[CHANNELS.index(f)], self.settings)
            for f in FINGERS
        ]
        self.timing = _Timing(self.settings)
        self._inbox: collections.deque[tuple[np.ndarray, int, int, bool]] = collections.deque(maxlen=64)
        self.active = np.zeros(NF, dtype=bool)
        self._exact = False  # whether the last pose came with its exposure (its τ rule: figures())

    def offer(self, theta_deg: np.ndarray, capture_ns: int, arrival_ns: int, exact: bool = False) -> None:
        """A pose (6,) θ, NaN where a finger was not reconstructed, captured at ``capture_ns`` (``exact``:
        the frame's exposure as the camera stamped it; else its arrival at the camera reader)."""
        self._inbox.append(
            (np.asarray(theta_deg, dtype=float).copy(), int(capture_ns), int(arrival_ns), bool(exact))
        )

    def reset(self) -> None:
        """No finger under angle control (a new trial, a vent)."""
        self.active[:] = False
        for loop in self.loops:
            loop.target = math.nan
            loop.forget()

    def update(
        self,
        now_ns: int,
        dt: float,
        targets: np.ndarray,
        held_kpa: np.ndarray,
        measured: np.ndarray | None,
        closed: bool = True,
    ) -> AngleOutput:
        """One cycle. ``targets`` (6,) degrees, NaN: not under angle control; ``held_kpa`` (9,) the
        setpoints the channels hold now (where a finger's control starts); ``measured`` (9,) kPa or None.
        ``closed`` False: the feed-forward alone, without the vision-loss checks (IDLE's manual angles: the
        camera reconstructs only during trials)."""
        out = AngleOutput(np.full(NF, np.nan))
        for k, loop in enumerate(self.loops):
            t = float(targets[k])
            if not math.isfinite(t):
                self.active[k] = False
                loop.target = math.nan
                continue
            if not self.active[k]:
                self.active[k] = True
                loop.start(now_ns, float(held_kpa[CHANNELS.index(loop.name)]))
            loop.set_target(now_ns, t)
            if measured is not None and math.isfinite(measured[CHANNELS.index(loop.name)]):
                loop.observe_pressure(now_ns, float(measured[CHANNELS.index(loop.name)]), dt)
        self._drain()
        for k, loop in enumerate(self.loops):
            if not self.active[k]:
                continue
            note, trip = loop.check_vision(now_ns) if closed else (None, None)
            if trip is not None and out.trip is None:
                out.trip = trip
            for n in (note, loop.check_blocked(now_ns), loop.ratio_note()):
                if n is not None:
                    out.notes.append(n)
            out.kpa[k] = loop.command()
        return out

    def _drain(self) -> None:
        while self._inbox:
            theta, capture, arrival, exact = self._inbox.popleft()
            self.timing.seen(capture, arrival)
            self._exact = exact
            for k, loop in enumerate(self.loops):
                if math.isfinite(theta[k]):
                    loop.pose(float(theta[k]), capture, self.timing, arrival, exact)

    def estimates(self, held_kpa: np.ndarray) -> dict[str, float]:
        """Each finger's θ by its law at the pressure ``held_kpa`` (9,) of its channel (loading branch),
        by signal name (``F1_theta_deg``): where an angle ramp starts before any pose."""
        return {
            f"{lp.name}_theta_deg": lp.law.theta_deg(float(held_kpa[CHANNELS.index(lp.name)]), Branch.LOADING)
            for lp in self.loops
        }

    def figures(self) -> dict[str, float | str]:
        """The measured camera timing and what it made of the outer loop, by the rule of the last pose:
        τ = exact_outer_periods · (latency + period) for a pose timed by its exposure, outer_periods · … for
        one timed by its arrival (``timed_by`` says which)."""
        t, s = self.timing, self.settings
        tau = s.outer_tau_s(t.latency_s, t.period_s, self._exact)
        return {
            "timed_by": "exposure" if self._exact else "arrival",
            "poses": t.poses,
            "frame_period_ms": t.period_s * 1e3,
            "latency_ms": t.latency_s * 1e3,
            "outer_tau_s": tau,
            "outer_bandwidth_hz": 1.0 / (2 * math.pi * tau),
        }

"""The angle controller (controller.angle) on the simulator's plant, with poses delayed and noisy as a
camera's: feed-forward, the outer loop, the branch, anti-windup, blocked fingers and vision loss."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from actuation import Branch, nominal_laws
from controller.angle import AngleController, AngleSettings
from kinematics.names import CHANNELS, FINGERS
from sim.plant import Plant, PlantParams

P_MIN = np.full(len(CHANNELS), -60.0)
P_MAX = np.full(len(CHANNELS), 150.0)
SLEW = 600.0  # kPa/s, the example rig's
#: the plant as the nominal laws draw it (the simulator's fingers differ from it by default)
NOMINAL = replace(PlantParams(), gain=(1.0,) * len(CHANNELS))


class Loop:
    """A 100 Hz loop around ``controller`` on a plant; poses every ``period_s`` with ``latency_s`` and
    Gaussian noise ``noise_deg`` (seeded); ``camera`` False: no poses at all."""

    def __init__(
        self,
        controller,
        params=None,
        period_s=1 / 30,
        latency_s=0.05,
        noise_deg=0.3,
        camera=True,
        exact=False,
    ):
        self.c = controller
        self.plant = Plant(params or NOMINAL, seed=1)
        self.t_ns = 0
        self.cmd = np.zeros(len(CHANNELS))
        self.period_ns = int(period_s * 1e9)
        self.latency_ns = int(latency_s * 1e9)
        self.noise = noise_deg
        self.rng = np.random.default_rng(2)
        self.camera = camera
        self.exact = exact  # the poses' capture times are their exposures, stamped by the camera
        self.next_frame = 0
        self.pending: list[tuple[int, np.ndarray]] = []
        self.notes = []
        self.trip = None
        self.max_cmd = np.full(len(CHANNELS), -np.inf)
        self.blocks: dict[int, float] = {}  # finger index → the angle an object stops it at

    def run(self, seconds: float, targets: dict[str, float]) -> np.ndarray:
        """Run ``seconds`` holding ``targets`` (finger → deg); the true θ (6,) of every cycle, (T, 6)."""
        want = np.full(len(FINGERS), np.nan)
        for f, v in targets.items():
            want[FINGERS.index(f)] = v
        out = []
        for _ in range(round(seconds * 100)):
            self.t_ns += 10_000_000
            self.plant.advance_to(self.t_ns)
            for k, at in self.blocks.items():  # the object: θ cannot pass it, the pressure still rises
                self.plant.angle[k] = min(self.plant.angle[k], at)
            if self.camera and self.t_ns >= self.next_frame:
                theta = self.plant.state().theta_deg + self.rng.normal(0, self.noise, len(FINGERS))
                self.pending.append((self.t_ns, theta))
                self.next_frame = self.t_ns + self.period_ns
            while self.pending and self.pending[0][0] + self.latency_ns <= self.t_ns:
                cap, theta = self.pending.pop(0)
                self.c.offer(theta, cap, self.t_ns, self.exact)
            res = self.c.update(self.t_ns, 0.01, want, self.cmd, self.plant.measured)
            self.notes += res.notes
            self.trip = self.trip or res.trip
            target = self.cmd.copy()
            for k, f in enumerate(FINGERS):
                if math.isfinite(res.kpa[k]):
                    target[CHANNELS.index(f)] = res.kpa[k]
            # the safety layer's shaping: limits, then slew
            target = np.clip(target, P_MIN, P_MAX)
            self.cmd = np.clip(target, self.cmd - SLEW * 0.01, self.cmd + SLEW * 0.01)
            self.max_cmd = np.maximum(self.max_cmd, self.cmd)
            self.plant.setpoint[:] = self.cmd
            out.append(self.plant.state().theta_deg.copy())
        return np.array(out)


def controller(settings=None, p_max=P_MAX):
    return AngleController(nominal_laws(), P_MIN, p_max, settings)


def test_feed_forward_alone_on_a_matched_plant_is_close():
    loop = Loop(controller(), camera=False, noise_deg=0)
    theta = loop.run(1.0, {"F2": 30.0})
    # with no pose the hold/fault logic would act: this checks the first 0.25 s only (before the hold)
    assert abs(theta[24, 1] - 30.0) < 2.0


def test_outer_loop_removes_a_gain_error_the_feed_forward_leaves():
    weak = replace(NOMINAL, wear=0.2)  # the fingers bend 20 % less per kPa than the nominal law says
    closed = Loop(controller(), weak)
    th = closed.run(3.0, {"F2": 30.0, "F5": 60.0})
    err_closed = np.abs(th[-100:, [1, 4]] - [30.0, 60.0]).max()
    # feed-forward alone: the same loop with the outer loop's corrections disabled
    ff = Loop(
        controller(AngleSettings.feed_forward(pose_fault_s=60, pose_hold_s=59)),
        weak,
    )
    th_ff = ff.run(3.0, {"F2": 30.0, "F5": 60.0})
    err_ff = np.abs(th_ff[-100:, [1, 4]] - [30.0, 60.0]).max()
    assert err_ff > 2.0  # the mismatch is real
    assert err_closed < 1.0
    assert err_closed * 3 < err_ff
    assert closed.trip is None
    # said once per finger: their laws are 25 % off (the pressure ratio)
    assert sorted((n.finger, n.kind) for n in closed.notes) == [("F2", "ratio"), ("F5", "ratio")]


@pytest.mark.parametrize("restart", [False, True], ids=["next-step", "after-control-stopped"])
def test_a_worn_finger_s_pressure_ratio_carries_to_its_next_target(restart):
    # a slow camera (12 fps, 150 ms late): the outer loop alone takes seconds to learn a 20 % gain error
    # at each new target; the ratio learnt at 30° feeds the 60° step forward as the finger bends
    c = controller()
    loop = Loop(c, replace(NOMINAL, wear=0.2), period_s=0.08, latency_s=0.15)
    loop.run(3.0, {"F2": 30.0})
    assert c.loops[1].ratio == pytest.approx(1 / 0.8, rel=0.02)
    if restart:
        loop.run(1.0, {})  # no angle control for a while: the model error is dropped, the ratio kept
    th = loop.run(1.0, {"F2": 60.0})
    assert np.abs(th[40:, 1] - 60.0).max() < 1.0  # from 0.4 s after the step (3.2° / 10.4° without)
    said = [n for n in loop.notes if n.kind == "ratio"]  # once, for the worn finger only
    assert [n.finger for n in said] == ["F2"] and "F2 takes 1.2" in said[0].message
    c.reset()  # a new trial starts from the identified law
    assert c.loops[1].ratio == 1.0 and c.loops[1].ratio_poses == 0


def test_poses_timed_by_their_exposure_correct_a_worn_finger_through_a_slow_camera():
    # 11 fps, 300 ms from exposure to pose: with the capture known exactly, the model error is learnt as
    # soon as the pose shows the step, not after the 0.35 s an arrival stamp may be late by
    errors = {}
    for exact in (True, False):
        loop = Loop(controller(), replace(NOMINAL, wear=0.2), period_s=0.09, latency_s=0.3, exact=exact)
        loop.run(1.0, {"F2": 0.0})
        th = loop.run(3.0, {"F2": 40.0})
        errors[exact] = float(np.median(np.abs(th[-80:, 1] - 40.0)))
    assert errors[True] < 1.0
    assert errors[True] < errors[False] / 1.5, errors


def test_a_falling_target_switches_to_the_unloading_branch_and_holds_it():
    c = controller()
    loop = Loop(c)
    loop.run(0.05, {"F1": 50.0})
    assert c.loops[0].branch is Branch.LOADING
    loop.run(1.5, {"F1": 50.0})
    th = loop.run(2.0, {"F1": 20.0})
    assert c.loops[0].branch is Branch.UNLOADING
    assert abs(th[-50:, 0] - 20.0).max() < 1.0


def test_a_finger_at_its_pressure_limit_is_reported_blocked_and_never_driven_past_it():
    p_max = P_MAX.copy()
    p_max[CHANNELS.index("F3")] = 40.0  # the law needs ~63 kPa for 60°
    loop = Loop(controller(p_max=p_max))
    th = loop.run(2.0, {"F3": 60.0})
    blocked = [n for n in loop.notes if n.kind == "blocked"]
    assert len(blocked) == 1 and blocked[0].finger == "F3"
    assert (
        blocked[0].message.startswith(f"F3 blocked at {th[-1, 2]:.0f}")
        or "F3 blocked at" in blocked[0].message
    )
    assert loop.max_cmd[CHANNELS.index("F3")] <= 40.0
    assert loop.trip is None


def test_a_finger_held_by_an_object_is_blocked_where_it_stopped():
    c = controller()
    loop = Loop(c)
    loop.run(1.0, {"F4": 20.0})
    loop.blocks[3] = 25.0
    loop.run(1.5, {"F4": 45.0})
    notes = [n for n in loop.notes if n.kind == "blocked"]
    assert [n.finger for n in notes] == ["F4"]
    assert notes[0].message.startswith("F4 blocked at 2")  # 25° and the poses' noise
    kpa = c.loops[3].kpa
    assert kpa <= nominal_laws()["F4"].pressure_kpa(45.0 + 15.0, Branch.LOADING) + 1e-6  # bounded correction
    loop.run(0.5, {"F4": 45.0})
    assert c.loops[3].kpa == kpa  # held where it was found blocked
    assert c.loops[3].ratio_poses == 0  # what the object taught is not the finger's pressure ratio


def test_no_pose_holds_the_pressure_then_trips():
    c = controller(AngleSettings(pose_hold_s=0.3, pose_fault_s=1.5))
    loop = Loop(c)
    loop.run(1.0, {"F2": 30.0})
    held = c.loops[1].kpa
    loop.camera = False
    loop.run(0.5, {"F2": 30.0})
    holds = [n for n in loop.notes if n.kind == "pose-hold"]
    assert [n.finger for n in holds] == ["F2"] and loop.trip is None
    assert c.loops[1].kpa == pytest.approx(held, abs=2.0)
    loop.run(0.5, {"F2": 50.0})  # a new target while held: the pressure stays
    assert c.loops[1].kpa == pytest.approx(held, abs=2.0)
    loop.run(0.6, {"F2": 50.0})
    assert loop.trip is not None and "no pose of F2" in loop.trip and "pose_fault_s = 1.5" in loop.trip


def test_a_pose_back_releases_the_hold():
    c = controller(AngleSettings(pose_hold_s=0.3, pose_fault_s=1.5))
    loop = Loop(c)
    loop.run(0.5, {"F2": 30.0})
    loop.camera = False
    loop.run(0.5, {"F2": 30.0})
    loop.camera = True
    loop.run(1.0, {"F2": 30.0})
    assert [n.kind for n in loop.notes] == ["pose-hold", "pose-back"]
    assert loop.trip is None


def test_the_timing_is_measured_from_the_poses():
    c = controller()
    Loop(c, period_s=0.05, latency_s=0.12).run(2.0, {"F1": 10.0})
    fig = c.figures()
    assert fig["frame_period_ms"] == pytest.approx(50, abs=6)
    assert fig["latency_ms"] == pytest.approx(120, abs=12)
    assert fig["outer_bandwidth_hz"] < 1 / (0.05 + 0.12) / 5
    s = c.settings
    assert fig["timed_by"] == "arrival"
    assert fig["outer_tau_s"] == pytest.approx(
        s.outer_periods * (fig["latency_ms"] + fig["frame_period_ms"]) / 1e3
    )
    # poses timed by their exposure: the outer loop's τ by its own rule
    exact = controller()
    Loop(exact, period_s=0.05, latency_s=0.12, exact=True).run(2.0, {"F1": 10.0})
    fig = exact.figures()
    assert fig["timed_by"] == "exposure"
    assert fig["outer_tau_s"] == pytest.approx(
        s.exact_outer_periods * (fig["latency_ms"] + fig["frame_period_ms"]) / 1e3
    )


def test_fingers_not_under_angle_control_get_no_pressure():
    c = controller()
    out = c.update(0, 0.01, np.full(6, np.nan), np.zeros(9), np.zeros(9))
    assert np.isnan(out.kpa).all() and out.trip is None


def test_a_pose_exposed_before_a_step_does_not_read_as_the_model_error_after_it():
    # a loaded host: frames stamped on arrival 0.25 s after their exposure, poses 0.2 s after that, at
    # 9 fps; the model matches the plant, so any model error learnt is the stamp's. The first poses after
    # the step were exposed before it: taken as the model's error they had overshot the step by 15°
    loop = Loop(controller(), period_s=0.11, latency_s=0.0, noise_deg=0.0)
    stamp_late_ns, latency_ns = 250_000_000, 200_000_000
    offer = loop.c.offer
    loop.c.offer = lambda theta, cap, now, exact: offer(
        theta, cap + stamp_late_ns, cap + stamp_late_ns + latency_ns
    )
    loop.latency_ns = stamp_late_ns + latency_ns
    th = loop.run(2.0, {"F2": 60.0})
    assert th[:, 1].max() < 60.0 + 3.0
    assert abs(loop.c.loops[1].m_hat) < 1.0


def test_a_step_after_a_vent_starts_from_the_pressure_not_the_model_before_it():
    # 40°, then vented with angle control off (as a trial's pressure step does), then 60°: the model of
    # the stretch before the vent and the poses of the vented finger had read as a 40-60° model error
    loop = Loop(controller(), period_s=0.1, latency_s=0.15, noise_deg=0.0)
    loop.run(2.0, {"F2": 40.0})
    loop.cmd[:] = 0.0
    loop.run(1.5, {})
    th = loop.run(2.0, {"F2": 60.0})
    assert th[:, 1].max() < 60.0 + 3.0
    assert abs(th[-1, 1] - 60.0) < 1.0


@pytest.mark.parametrize("period_s", [1 / 30, 0.4])
def test_a_blocked_finger_is_found_as_soon_through_a_slow_camera_as_through_a_fast_one(period_s):
    # the poses' smoothing has a time constant, not a share per pose: at 2.5 poses/s a share of 0.3 took
    # some eight poses (3 s) to settle after the finger stopped before the check's 0.5 s could start
    c = controller()
    loop = Loop(c, period_s=period_s)
    loop.run(1.0, {"F4": 20.0})
    loop.blocks[3] = 25.0
    waited = 0.0
    while not any(n.kind == "blocked" for n in loop.notes) and waited < 6.0:
        loop.run(0.1, {"F4": 45.0})
        waited += 0.1
    assert [n.finger for n in loop.notes if n.kind == "blocked"] == ["F4"]
    assert waited <= 2.2

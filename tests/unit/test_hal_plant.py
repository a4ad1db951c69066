"""The simulated plant: dynamics, hysteresis, faults, determinism, and a hand pose inside the geometry."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal.errors import RigConfigError
from kinematics.geometry import HandGeometry
from kinematics.names import FINGERS
from sim.plant import Plant, PlantParams

MS = 1_000_000


def run(plant: Plant, seconds: float, step_ms: int = 10) -> None:
    t = plant.t_ns
    for _ in range(round(seconds * 1000 / step_ms)):
        t += step_ms * MS
        plant.advance_to(t)


def test_step_response_rises_then_settles_at_the_setpoint() -> None:
    p = Plant(seed=1)
    p.setpoint[:] = 100.0
    run(p, 0.05)
    early = p.pressure.copy()
    assert np.all((early > 10) & (early < 90)), "a chamber fills over time, not at once"
    run(p, 1.0)
    assert np.allclose(p.pressure, 100.0, atol=1.0)
    p.setpoint[:] = -50.0
    run(p, 1.0)
    assert np.allclose(p.pressure, -50.0, atol=1.0)


def test_same_seed_same_numbers_different_seed_different_noise() -> None:
    def trace(seed: int) -> np.ndarray:
        p = Plant(seed=seed)
        p.setpoint[:] = 40.0
        out = []
        for k in range(1, 50):
            p.advance_to(k * 7 * MS)
            out.append(p.measured.copy())
        return np.array(out)

    assert np.array_equal(trace(3), trace(3))
    assert not np.array_equal(trace(3), trace(4))


def test_sensor_noise_and_quantisation() -> None:
    p = Plant(seed=0)
    run(p, 0.1)
    readings = []
    for _ in range(200):
        run(p, 0.001, step_ms=1)
        readings.append(p.measured.copy())
    r = np.array(readings)
    step = p.p.adc_step_kpa
    assert np.allclose(r / step, np.round(r / step))
    assert 0.05 < r.std() < 0.5


def test_bending_inward_for_pressure_outward_for_suction_with_hysteresis() -> None:
    p = Plant(seed=0)
    up, down = [], []
    for kpa in np.linspace(-60, 150, 15):
        p.setpoint[:] = kpa
        run(p, 0.4)
        up.append(p.angle[0])
    for kpa in np.linspace(150, -60, 15):
        p.setpoint[:] = kpa
        run(p, 0.4)
        down.append(p.angle[0])
    up, down = np.array(up), np.array(down)[::-1]
    assert up[0] < -30 and up[-1] > 80
    assert np.all(np.diff(up) > 0)
    # hysteresis: on the way down the finger lags behind (more bent) at the same pressure
    middle = slice(2, -2)
    assert np.all(down[middle] - up[middle] > 1.0)
    assert np.all(down[middle] - up[middle] < 2 * p.p.hysteresis_deg + 0.5)


def test_relief_valve_vent_leak_stuck_sensor_and_pump_failure() -> None:
    p = Plant(PlantParams(relief_kpa=120.0), seed=0)
    p.setpoint[:] = 200.0
    run(p, 1.0)
    assert np.all(p.pressure < 140) and p.relief_open.all()
    p.vent(True)
    run(p, 0.3)
    assert np.all(np.abs(p.pressure) < 2.0) and np.all(p.setpoint == 0)
    p.vent(False)
    p.setpoint[:] = 80.0
    p.leak[1] = True
    p.stuck[2] = True
    p.pump_failed = True
    stuck_at = p.measured[2]
    run(p, 0.5)
    assert np.all(np.abs(p.pressure) < 2.0), "no supply, no pressure"
    p.pump_failed = False
    run(p, 1.0)
    assert p.pressure[0] > 78 and p.pressure[1] < p.pressure[0] - 3
    assert p.measured[2] == stuck_at and p.pressure[2] > 78


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-85, 250), min_size=9, max_size=9), st.integers(0, 2**31))
def test_the_true_hand_configuration_stays_inside_the_geometry(setpoints: list[float], seed: int) -> None:
    g = HandGeometry()
    p = Plant(seed=seed)
    p.setpoint[:] = setpoints
    run(p, 0.5, step_ms=50)
    t_ns, config = p.hand_config()
    assert t_ns == p.t_ns
    deg = config.as_degrees()
    for f in g.fingers:
        lo, hi = f.theta_range_deg
        assert lo <= deg[f"{f.name}_theta_deg"] <= hi
        lo, hi = f.phi_range_deg
        assert lo <= deg[f"{f.name}_phi_deg"] <= hi
    for pa in g.palm:
        lo, hi = pa.range_deg
        assert lo <= deg[f"{pa.name}_phi_deg"] <= hi


def test_finger_deflection_is_a_bias_plus_coupling() -> None:
    p = Plant(seed=0)
    phi0 = p.phi_deg()
    assert np.all(np.abs(phi0) > 0.5) and np.all(np.abs(phi0) < 6)
    p.setpoint[: len(FINGERS)] = 100.0
    run(p, 1.0)
    assert np.all(p.phi_deg() > phi0)


def test_plant_params_from_rig_file_are_checked() -> None:
    assert PlantParams.from_dict({"supply_kpa": 300}).supply_kpa == 300.0
    with pytest.raises(RigConfigError, match=r"\[sim\]\.bogus"):
        PlantParams.from_dict({"bogus": 1})
    with pytest.raises(RigConfigError, match="finite number"):
        PlantParams.from_dict({"noise_kpa": "loud"})
    with pytest.raises(RigConfigError, match="suction_kpa < 0 < supply_kpa"):
        PlantParams.from_dict({"suction_kpa": 10})


def test_a_plant_at_rest_is_not_integrated_until_an_input_changes() -> None:
    p = Plant(seed=2)
    p.setpoint[:] = 60.0
    run(p, 2.0)
    assert p.resting(), "settled within two seconds"
    still = (p.pressure.copy(), p.angle.copy())
    # what integrating would have done: the resting state is a fixed point of the step, to far below noise
    twin = Plant(seed=2)
    twin.__dict__.update({k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in p.__dict__.items()})
    for _ in range(500):
        twin._step(0.002)
    run(p, 1.0)
    assert np.array_equal(p.pressure, still[0]) and np.array_equal(p.angle, still[1])
    assert np.allclose(twin.pressure, still[0], atol=1e-6) and np.allclose(twin.angle, still[1], atol=1e-6)
    assert not np.array_equal(p.measured, p._sense()), "the sensors still read fresh noise"
    for change in (lambda: p.setpoint.__setitem__(2, 90.0), lambda: p.vent(True)):
        change()
        assert not p.resting()
        run(p, 0.05)
        assert not np.array_equal(p.pressure, still[0]), "moving again"
        run(p, 2.0)
        assert p.resting()
        still = (p.pressure.copy(), p.angle.copy())
    p.leak[4] = True  # a fault the device sets is an input too
    assert not p.resting()

"""The simulator's own finger laws: per-channel gains, wear and a blocking object, read from [sim]."""

from __future__ import annotations

import numpy as np
import pytest

from hal.errors import RigConfigError
from kinematics.names import CHANNELS
from sim.plant import DEFAULT_GAIN, Plant, PlantParams

MS = 1_000_000


def settle(plant: Plant, kpa: float, seconds: float = 1.5) -> None:
    plant.setpoint[:] = kpa
    t = plant.t_ns
    for _ in range(round(seconds * 100)):
        t += 10 * MS
        plant.advance_to(t)


def test_the_default_fingers_differ_by_up_to_twenty_percent() -> None:
    g = np.asarray(DEFAULT_GAIN)
    assert g.shape == (len(CHANNELS),)
    assert np.all(np.abs(g - 1.0) <= 0.2 + 1e-12) and g.max() - g.min() >= 0.3
    p = Plant(seed=0)
    settle(p, 40.0)
    theta = p.state().theta_deg
    # F2 (1.15) bends more than F1 (1.00), F3 (0.85) less, at the same pressure
    assert theta[1] > theta[0] + 2.0 and theta[2] < theta[0] - 2.0


def test_a_gain_scales_the_pressure_axis_of_the_curve() -> None:
    same = PlantParams(gain=(1.0,) * len(CHANNELS))
    a, b = Plant(same, seed=0), Plant(PlantParams.from_dict({"gain": {"F1": 1.0, "F2": 1.2}}), seed=0)
    # the equilibrium curve of F2 at gain 1.2 and pressure p is the nominal one at 1.2·p
    kpa = np.full(len(CHANNELS), 50.0)
    assert b._angle_of(kpa)[1] == pytest.approx(a._angle_of(kpa * 1.2)[1])
    assert b._angle_of(kpa)[0] == pytest.approx(a._angle_of(kpa)[0])


def test_wear_lowers_the_bending_per_kpa_of_every_channel() -> None:
    new, worn = Plant(seed=0), Plant(PlantParams.from_dict({"wear": 0.2}), seed=0)
    small = np.full(len(CHANNELS), 2.0)  # at low pressure the curve is linear: the slope is 20 % lower
    ratio = worn._angle_of(small) / new._angle_of(small)
    assert np.allclose(ratio, 0.8, atol=2e-3)
    settle(new, 60.0)
    settle(worn, 60.0)
    assert np.all(worn.state().theta_deg < new.state().theta_deg - 1.0)


def test_a_blocked_finger_stops_at_its_angle_while_the_pressure_rises() -> None:
    p = Plant(PlantParams.from_dict({"block": {"F3": 35.0}}), seed=0)
    settle(p, 140.0)
    s = p.state()
    assert s.theta_deg[2] == pytest.approx(35.0)
    assert s.pressure_kpa[2] == pytest.approx(140.0, abs=2.0)
    assert s.theta_deg[0] > 60.0, "the others are free"
    assert s.hand_config().as_degrees()["F3_theta_deg"] == pytest.approx(35.0)
    settle(p, 0.0, seconds=2.0)
    assert p.state().theta_deg[2] < 5.0, "released, it comes back"


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"wear": 1.5}, r"\[sim\]\.wear: must be in 0\.\.0\.9"),
        ({"wear": "old"}, r"\[sim\]\.wear: must be a finite number"),
        ({"gain": {"F9": 1.0}}, r"\[sim\]\.gain\.F9: unknown channel"),
        ({"gain": {"F2": 3.0}}, r"\[sim\]\.gain\.F2: must be in 0\.5\.\.1\.5"),
        ({"gain": 1.1}, r"\[sim\]\.gain: expected a table of channels"),
        ({"block": {"F3": 500.0}}, r"\[sim\]\.block\.F3: 500\.0° is outside the channel's range"),
        ({"block": {"F3": True}}, r"\[sim\]\.block\.F3: must be a finite number"),
    ],
)
def test_bad_finger_tables_are_refused_naming_the_key(data: dict, match: str) -> None:
    with pytest.raises(RigConfigError, match=match):
        PlantParams.from_dict(data)

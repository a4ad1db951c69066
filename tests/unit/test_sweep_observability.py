"""The identification sweep keeps the hand where its tips say its angles: along every ramp, the spread of
each finger's θ and each palm angle that the tips alone leave (the Gauss–Newton covariance of the
tips-only mapping for a given tip noise) stays small. The fingers F1–F4 share one palm actuator (P2):
bent alike all together, their tips move as a bend of P2 would, and near one outward angle the palm
angle and the fingers' θ cannot be told apart (actuation/sweep.py says why the groups are pairs).

Geometry only (kinematics.model), no camera: it holds for any renderer or real camera whose tips are good
to ``TIP_SD_MM``. Checked on F1–F4 and P2: a thumb is alone on its palm actuator, its tip alone fixes no
more than it measures (three coordinates for P1/P3, φ and θ), and its slope in the images (not modelled
here) is what tells them apart."""

from __future__ import annotations

import numpy as np
import pytest

from actuation import Branch, nominal_laws
from actuation.sweep import ChannelLimits, Sweep, plan_sweep
from kinematics.model import HandModel
from kinematics.names import CHANNELS, FINGERS, PALM

SIM_LIMITS = ChannelLimits(-60.0, 150.0, 600.0)
TIP_SD_MM = 0.1  # a tip's error per coordinate (the reconstruction's is some 0.05 mm)
MAX_SD_DEG = 2.0
SAMPLES_PER_RAMP = 12
CHECKED = ("F1", "F2", "F3", "F4", "P2")  # see the module docstring


def _configs(plan: Sweep) -> np.ndarray:
    """(N, 9) degrees: every channel's static angle (the nominal law's loop centre) along the ramps."""
    laws = nominal_laws()
    level = np.zeros(len(CHANNELS))
    rows = []
    for s in plan.steps:
        if s.kind != "ramp":
            continue
        goal = level.copy()
        for c, v in s.pressures_kpa.items():
            goal[CHANNELS.index(c)] = v
        for f in np.linspace(0.0, 1.0, SAMPLES_PER_RAMP)[1:]:
            kpa = level + (goal - level) * f
            rows.append(
                [
                    (laws[c].theta_deg(p, Branch.LOADING) + laws[c].theta_deg(p, Branch.UNLOADING)) / 2
                    for c, p in zip(CHANNELS, kpa, strict=True)
                ]
            )
        level = goal
    return np.radians(np.array(rows))


def _spread_deg(model: HandModel, angles: np.ndarray) -> np.ndarray:
    """(N, 9) degrees: the spread of θ_F1..F6 and φ_P1..P3 that tip errors of TIP_SD_MM leave, at the
    configurations ``angles`` (N, 9) rad (fingers' φ at 0). Parameters: the 3 palm angles, each finger's
    φ and θ; measurements: the 6 tips (mm)."""
    nf, n_palm = len(FINGERS), len(PALM)
    n, k = len(angles), n_palm + 2 * nf
    x = np.zeros((n, k))
    x[:, :n_palm] = angles[:, nf:]
    x[:, n_palm + 1 :: 2] = angles[:, :nf]  # θ; φ stays 0
    h = 1e-6
    steps = np.concatenate([np.eye(k), -np.eye(k)]) * h  # (2k, k)
    xs = (x[:, None, :] + steps[None]).reshape(-1, k)  # (n·2k, k)
    tips = []
    for i, f in enumerate(FINGERS):
        params = np.stack([xs[:, model.palm_index[i]], xs[:, n_palm + 2 * i], xs[:, n_palm + 2 * i + 1]], 1)
        tips.append(model.finger_tips(f, params)[0])
    t = np.concatenate(tips, axis=1).reshape(n, 2 * k, 3 * nf)
    jac = np.transpose((t[:, :k] - t[:, k:]) / (2 * h), (0, 2, 1))  # (n, 18, k)
    cov = TIP_SD_MM**2 * np.linalg.pinv(np.transpose(jac, (0, 2, 1)) @ jac, rcond=1e-12, hermitian=True)
    sd = np.sqrt(np.clip(np.diagonal(cov, axis1=1, axis2=2), 0.0, None))
    return np.degrees(np.concatenate([sd[:, n_palm + 1 :: 2], sd[:, :n_palm]], axis=1))


def test_along_the_sweep_the_tips_tell_every_angle() -> None:
    model = HandModel()
    plan = plan_sweep(dict.fromkeys(CHANNELS, SIM_LIMITS))
    worst = dict(zip(CHANNELS, _spread_deg(model, _configs(plan)).max(axis=0).tolist(), strict=True))
    checked = {c: round(worst[c], 2) for c in CHECKED}
    assert max(checked.values()) < MAX_SD_DEG, checked


def test_the_four_fingers_bent_together_leave_the_palm_angle_unknown(monkeypatch: pytest.MonkeyPatch) -> None:
    # the check above has teeth: the sweep with F1–F4 bending alike fails it, on F1–F4 and P2
    import actuation.sweep as sweep

    monkeypatch.setattr(sweep, "GROUPS", (("F1", "F2", "F3", "F4"), ("F5",), ("F6",), ("P1", "P2", "P3")))
    plan = sweep.plan_sweep(dict.fromkeys(CHANNELS, SIM_LIMITS))
    worst = _spread_deg(HandModel(), _configs(plan)).max(axis=0)
    bad = {c for c, w in zip(CHANNELS, worst, strict=True) if w >= 2 * MAX_SD_DEG}
    assert {"F1", "F2", "F3", "F4"} <= bad

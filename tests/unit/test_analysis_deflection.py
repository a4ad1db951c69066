"""The φ threshold of the analysis config ([deflection] min_theta_deg): validated, and it decides which
frames' deflection φ is left out of the plots, the figures and the simulator comparison."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from analysis.config import AnalysisConfig, config_from_dict
from analysis.deflection import PHI_MIN_THETA_DEG
from analysis.errors import AnalysisError
from analysis.metrics import deflection_metrics
from analysis.pipeline import compute
from analysis.runfolder import read_run
from evaluation.rig_truth import compare
from kinematics.names import FINGERS
from sim.synthetic_run import write_synthetic_run


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return read_run(write_synthetic_run(tmp_path_factory.mktemp("run") / "run", seed=3))


def test_the_default_is_the_threshold_used_so_far() -> None:
    assert AnalysisConfig().deflection.min_theta_deg == PHI_MIN_THETA_DEG == 10.0
    assert config_from_dict({"deflection": {"min_theta_deg": 4}}).deflection.min_theta_deg == 4.0


@pytest.mark.parametrize("value", [-1.0, 90.0, "10"])
def test_a_threshold_out_of_range_is_named(value) -> None:
    with pytest.raises(AnalysisError, match=r"x\.toml.*deflection.*min_theta_deg"):
        config_from_dict({"deflection": {"min_theta_deg": value}}, "x.toml")


def test_the_threshold_decides_the_masked_frames(run, tmp_path) -> None:
    low = compute(run, config_from_dict({"deflection": {"min_theta_deg": 5.0}}), None, tmp_path)
    high = compute(run, config_from_dict({"deflection": {"min_theta_deg": 30.0}}), None, tmp_path)
    for f in FINGERS:
        theta, phi = run.theta_deg[f], run.phi_deg[f]
        known = np.isfinite(phi) & np.isfinite(theta)
        for result, limit in ((low, 5.0), (high, 30.0)):
            kept = np.isfinite(result.phi_defined[f])
            assert np.array_equal(kept, known & (np.abs(theta) >= limit)), (f, limit)
    left_low = deflection_metrics(low)
    left_high = deflection_metrics(high)
    assert (left_low["min_theta_deg"], left_high["min_theta_deg"]) == (5.0, 30.0)
    more = sum(left_high["frames_left_out"].values()) - sum(left_low["frames_left_out"].values())
    assert more > 0, "a higher threshold leaves more frames' φ out"


def test_the_simulator_comparison_uses_the_threshold() -> None:
    """Two frames, F1 bent 8° then 25° (true); the reconstruction's φ is 10° off in both."""
    true_theta = {f"{f}_theta_deg": 40.0 for f in FINGERS} | {"F1_theta_deg": 8.0}
    truth = {0: {"angles_deg": true_theta | {f"{f}_phi_deg": 0.0 for f in FINGERS}}}
    truth[1] = {"angles_deg": truth[0]["angles_deg"] | {"F1_theta_deg": 25.0}}
    outcomes = [
        SimpleNamespace(code=c, ok=True, theta_deg=np.full(6, 40.0), phi_deg=np.full(6, 10.0)) for c in (0, 1)
    ]
    counted = {
        limit: compare(outcomes, truth, limit)["deflection_error_deg"]["n"] for limit in (5.0, 10.0, 30.0)
    }
    assert counted == {5.0: 12, 10.0: 11, 30.0: 10}
    assert compare(outcomes, truth, 30.0)["deflection_min_theta_deg"] == 30.0

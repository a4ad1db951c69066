"""``softhand warm-up`` as make runs it: after one warm-up, nothing is compiled or built again.

This is what lets a fresh clone's first trial behave as its second: ``make`` warms up before any trial, and
a second warm-up in another process must find every compiled loop in numba's cache and the workspace
database in the softhand cache.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

KERNELS = (
    "actuator laws",
    "kinematics kernels",
    "vision kernels",
    "transmit kernels",
    "learned tip refinement",
    "learned thumb sides",
    "simulated camera",
)


def warm_up(cache) -> dict:
    env = dict(os.environ, SOFTHAND_CACHE=str(cache))
    result = subprocess.run(
        [sys.executable, "-m", "softhand", "warm-up", "--json"],
        capture_output=True,
        text=True,
        env=env,
        timeout=280,
    )
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


@pytest.mark.timeout(600)
def test_a_second_warm_up_compiles_and_builds_nothing(tmp_path):
    first = warm_up(tmp_path)
    assert set(first) == {*KERNELS, "workspace database"}
    assert first["workspace database"]["result"].startswith("built ")
    second = warm_up(tmp_path)
    for name in KERNELS:
        assert second[name]["result"] == "loaded from the cache", (name, second[name])
    assert second["workspace database"]["result"].startswith("up to date")

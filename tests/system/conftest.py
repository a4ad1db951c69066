"""Fixtures for system tests: ``sim_rig`` is a running ``softhand sim`` (no camera) in a subprocess."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from tests.system.simrig import SimRig


@pytest.fixture
def sim_rig() -> Iterator[SimRig]:
    """A fresh simulated rig on a free port with RTU on a pty and the valve board on a pty."""
    with SimRig(rtu_pty=True, board_pty=True) as sim:
        yield sim

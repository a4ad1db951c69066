"""The simulated rig's idle schedule: when its ticker must next advance the plant, and what wakes it."""

from __future__ import annotations

import asyncio
import io
import math

import numpy as np

import hal
from sim.app import TICK_S, SimApp, SimOptions
from sim.process import SIM_TOML


def _app() -> SimApp:
    app = SimApp(hal.load_rig(SIM_TOML), SimOptions(camera=False), out=io.StringIO())
    app.device.sync()
    app.device.sync()
    return app


def test_at_rest_the_ticker_waits_for_the_watchdog_or_a_write() -> None:
    app = _app()
    assert app.device.plant.resting()
    assert app._next_tick_s() == math.inf, "nothing to do: no watchdog, nothing moving"
    app.device.set_watchdog(400)
    assert 0.3 < app._next_tick_s() <= 0.402, "just past the watchdog's deadline"
    app.device.set_setpoints(np.full(9, 50.0))
    assert app._next_tick_s() == TICK_S, "a moving plant is ticked"


def test_a_write_wakes_the_ticker_only_when_it_must_run_sooner() -> None:
    async def scenario() -> list[bool]:
        app = _app()
        loop = asyncio.get_running_loop()
        app._loop = loop
        seen = []
        app._wake_at = loop.time() + 3600.0  # asleep with nothing planned
        app.device.set_watchdog(0)  # no deadline, still at rest: no need to wake
        seen.append(app._wake.is_set())
        app.device.set_watchdog(300)  # a deadline sooner than the planned wake-up
        seen.append(app._wake.is_set())
        app._wake.clear()
        app._wake_at = loop.time() + 0.3
        app.device.set_watchdog(300)  # fed: the deadline moves later, the planned wake-up stands
        seen.append(app._wake.is_set())
        app.device.set_setpoints(np.full(9, 20.0))  # the plant leaves rest: ticked from now on
        seen.append(app._wake.is_set())
        return seen

    assert asyncio.run(scenario()) == [False, True, False, True]

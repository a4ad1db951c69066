"""The simulated I/O module: the plant behind the rig's register map, with the device watchdog.

:class:`SimRigDevice` is what every endpoint of ``softhand sim`` talks to (the Modbus servers through
their ``action`` hook, the valve board through its line protocol) and what the in-process twin wraps.
It is not thread-safe by itself; the servers call it from one asyncio loop, the twin under a lock.

The watchdog: ``watchdog.register`` (holding) holds the timeout in ms (0 = off, the power-on state).
Every valid write (a holding register or a coil) feeds it. When no valid write arrives within the
timeout every channel vents and the ``watchdog_tripped`` status bit latches until a 1 is written to
``watchdog.clear_coil``; clearing leaves the setpoints at 0 kPa, so nothing jumps back to where it was.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from hal.codec import decode, encode, raw_range
from hal.config import RigConfig
from kinematics.names import CHANNELS
from sim.faults import FaultBoard
from sim.plant import Plant, PlantParams, TrueState


class SimRigDevice:
    """Plant + register map + watchdog. ``clock`` returns monotonic ns (injectable for unit tests)."""

    def __init__(
        self,
        config: RigConfig,
        seed: int = 0,
        clock: Callable[[], int] = time.monotonic_ns,
        faults: FaultBoard | None = None,
    ) -> None:
        self.config = config
        self.clock = clock
        self.faults = faults or FaultBoard()
        self.plant = Plant(
            PlantParams.from_dict(config.sim, f"{config.path}: [sim]"), seed=seed, t0_ns=clock()
        )
        self.watchdog_ms = 0
        self.tripped = False
        self.trips = 0
        self.trip_ns: int | None = None
        self.last_write_ns = clock()
        self.vent_coil = False
        self.t0_ns = self.plant.t_ns  # power-up: the valve board's READ counts its t_ms from here
        self.trigger_pulses = 0
        self.trigger_width_ms: float | None = None  # the width the last pulse asked for (TRIG <ms>)
        self.writes = 0
        self._holding: dict[int, int] = {}
        self._coils: dict[int, bool] = {}
        self._sp_addr = {}
        for i, c in enumerate(config.channels):
            if c.setpoint_register is not None:
                for k in range(c.width):
                    self._sp_addr[c.setpoint_register + k] = i
                    self._holding[c.setpoint_register + k] = 0
        # the channels with an input register: their indexes, the physical range each register holds
        read = [(i, c) for i, c in enumerate(config.channels) if c.pressure_register is not None]
        ranges = np.array([_clip_range(c) for _, c in read], dtype=float).reshape(-1, 2)
        self._inputs = ([i for i, _ in read], ranges[:, 0], ranges[:, 1], [c for _, c in read])
        self._latest = self.plant.state()
        #: Called after every valid write (the simulated rig's app wakes its idle ticker with it).
        self.on_change: Callable[[], None] | None = None

    # -- time ---------------------------------------------------------------------------------------
    def sync(self) -> TrueState:
        """Advance the plant to now, apply faults and the watchdog; returns the true state."""
        self.advance()
        self._latest = self.plant.state()
        return self._latest

    def advance(self) -> None:
        """What :meth:`sync` does, without building the true state (a request that only needs the
        registers: the Modbus servers' hook)."""
        now = self.clock()
        p = self.plant
        p.stuck[:] = False
        p.leak[:] = False
        for f in self.faults.peek("stuck_sensor"):
            p.stuck[CHANNELS.index(f.params["channel"])] = True
        for f in self.faults.peek("leak"):
            p.leak[CHANNELS.index(f.params["channel"])] = True
        p.pump_failed = bool(self.faults.peek("pump_failure"))
        if not self.tripped and self.faults.peek("device_trip") and self.faults.take("device_trip"):
            self._trip(max(now, p.t_ns))  # the injected trip: as if the watchdog expired now
        self._expire(now)  # the trip happened at the deadline, not when we noticed it
        p.advance_to(now)

    def watchdog_deadline_ns(self) -> int | None:
        """When the watchdog trips if no valid write comes first (monotonic ns); None when off or tripped."""
        if not self.watchdog_ms or self.tripped:
            return None
        return self.last_write_ns + self.watchdog_ms * 1_000_000

    def latest(self) -> TrueState:
        """The last true state :meth:`sync` computed (thread-safe to read: a fresh immutable object each
        sync)."""
        return self._latest

    def _trip(self, t_ns: int) -> None:
        self.tripped = True
        self.trips += 1
        self.trip_ns = t_ns
        self.plant.vent(True)
        self._zero_setpoint_registers()

    def _zero_setpoint_registers(self) -> None:
        """The setpoint registers hold 0 kPa, as the plant does after a trip (what a client reads back
        agrees with the device's state)."""
        for c in self.config.channels:
            if c.setpoint_register is not None:
                for k, w in enumerate(encode(0.0, c.data_type, c.scale, c.offset, c.word_order)):
                    self._holding[c.setpoint_register + k] = w

    def _expire(self, now: int) -> None:
        """The watchdog's trip, at its deadline, if that passed before ``now`` unnoticed."""
        deadline = self.watchdog_deadline_ns()
        if deadline is not None and now > deadline:
            self.plant.advance_to(max(deadline, self.plant.t_ns))
            self._trip(deadline)

    def _restart(self) -> None:
        """For a write that (re)starts the watchdog's count (its timeout written, a trip cleared): a
        deadline that passed before it trips first, with the old timeout; the count then starts now."""
        now = self.clock()
        self._expire(now)
        self.last_write_ns = now

    def _fed(self) -> None:
        now = self.clock()
        # a write that comes after the deadline does not feed the watchdog: it has tripped at the
        # deadline. A real module's watchdog fires while its I/O is hung; ours lives in the same process,
        # so a stall between a request's sync and its write (SIGSTOP, a starved host) would otherwise let
        # a write from before the stall, applied after it, feed a dead deadline
        self._expire(now)
        self.last_write_ns = now
        self.writes += 1
        if self.on_change is not None:
            self.on_change()

    # -- physical-level operations (the valve board and the twin use these) --------------------------
    def set_setpoints(self, kpa: np.ndarray) -> None:
        prm = self.plant.p
        self.plant.setpoint[:] = np.clip(np.asarray(kpa, dtype=float), prm.suction_kpa, prm.supply_kpa)
        if self.tripped or self.vent_coil:
            self.plant.setpoint[:] = 0.0
        self._fed()

    def set_setpoint(self, channel: int, kpa: float) -> None:
        values = self.plant.setpoint.copy()
        values[channel] = kpa
        self.set_setpoints(values)

    def set_vent(self, on: bool) -> None:
        self.vent_coil = bool(on)
        self.plant.vent(self.vent_coil or self.tripped)
        self._fed()

    def set_pump(self, on: bool) -> None:
        self.plant.pump_on = bool(on)
        self._fed()

    def set_watchdog(self, ms: int) -> None:
        self._restart()
        self.watchdog_ms = int(ms)
        self._fed()

    def clear_trip(self) -> None:
        self._restart()
        if self.tripped:
            self.tripped = False
            self.plant.setpoint[:] = 0.0
            self._zero_setpoint_registers()
            self.plant.vent(self.vent_coil)
        self._fed()

    def pulse_trigger(self, width_ms: float | None = None) -> None:
        self.trigger_pulses += 1
        self.trigger_width_ms = width_ms
        self._fed()

    def status_word(self) -> int:
        s = self.config.status
        word = 0
        if self.tripped:
            word |= 1 << s.watchdog_tripped
        if bool(self.plant.relief_open.any()) or self.faults.peek("relief_open"):
            word |= 1 << s.relief_open
        if self.plant.pump_on and not self.plant.pump_failed:
            word |= 1 << s.pump_on
        return word

    # -- register-level operations (the Modbus servers use these) -----------------------------------
    def input_words(self) -> dict[int, int]:
        """Every declared input register's current word."""
        out: dict[int, int] = {}
        index, lo, hi, channels = self._inputs
        # one clip for all channels (a reading beyond the register's range saturates, as an ADC does)
        values = np.minimum(np.maximum(self.plant.measured[index], lo), hi).tolist()
        for value, c in zip(values, channels, strict=True):
            for k, w in enumerate(encode(value, c.data_type, c.scale, c.offset, c.word_order)):
                out[c.pressure_register + k] = w
        if self.config.status.register is not None:
            out[self.config.status.register] = self.status_word()
        return out

    def holding_words(self) -> dict[int, int]:
        """Every declared holding register's current word (the setpoints as last written, 0 kPa after a
        trip, and the watchdog timeout)."""
        out = dict(self._holding)
        if self.config.watchdog.register is not None:
            out[self.config.watchdog.register] = self.watchdog_ms
        return out

    def write_holding(self, address: int, values: list[int]) -> bool:
        """A write of holding registers from ``address``; False if it touches no declared register."""
        touched = set()
        known = False
        for k, word in enumerate(values):
            addr = address + k
            if addr == self.config.watchdog.register:
                self._restart()
                self.watchdog_ms = int(word)
                known = True
            if addr in self._sp_addr:
                self._holding[addr] = int(word)
                touched.add(self._sp_addr[addr])
                known = True
        if not known:
            return False
        if touched:
            kpa = (
                self.plant.setpoint.copy()
                if not (self.tripped or self.vent_coil)
                else np.zeros(len(CHANNELS))
            )
            for i in touched:
                c = self.config.channels[i]
                words = [self._holding[c.setpoint_register + k] for k in range(c.width)]
                kpa[i] = decode(words, c.data_type, c.scale, c.offset, c.word_order)
            self.set_setpoints(kpa)
        else:
            self._fed()
        return True

    def write_coils(self, address: int, values: list[bool]) -> None:
        cfg = self.config
        for k, value in enumerate(values):
            addr = address + k
            self._coils[addr] = bool(value)
            if addr == cfg.pump_coil:
                self.set_pump(bool(value))
            elif addr == cfg.vent_coil:
                self.set_vent(bool(value))
            elif addr == cfg.watchdog.clear_coil and value:
                self.clear_trip()
            elif cfg.trigger is not None and addr == cfg.trigger.coil and value:
                self.pulse_trigger()
        self._fed()

    def counters(self) -> dict[str, Any]:
        return {
            "watchdog_ms": self.watchdog_ms,
            "tripped": self.tripped,
            "trips": self.trips,
            "trip_ns": self.trip_ns,
            "last_write_ns": self.last_write_ns,
            "writes": self.writes,
            "vent_coil": self.vent_coil,
            "trigger_pulses": self.trigger_pulses,
            "trigger_width_ms": self.trigger_width_ms,
            "status_word": self.status_word(),
        }


def _clip_range(c) -> tuple[float, float]:
    lo, hi = raw_range(c.data_type)
    a, b = lo * c.scale + c.offset, hi * c.scale + c.offset
    return (min(a, b), max(a, b))

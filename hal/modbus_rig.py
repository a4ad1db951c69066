"""A rig on a Modbus link: the device roles mapped onto the registers rig.toml declares."""

from __future__ import annotations

import contextlib
import threading
import time
from typing import Any

import numpy as np

from hal.codec import MAX_READ_REGISTERS, MAX_WRITE_REGISTERS, ChannelCodec, Span, plan_batches
from hal.config import RigConfig
from hal.errors import HalError
from hal.limits import check_setpoints
from hal.modbus import ModbusLink
from hal.roles import PressureSample, RigStatus
from kinematics.names import CHANNELS


class ModbusTrigger:
    """A coil pulsed high for ``pulse_ms`` (the camera trigger); the drop is queued on the link."""

    def __init__(self, link: ModbusLink, coil: int, pulse_ms: float) -> None:
        self.link = link
        self.coil = coil
        self.pulse_ms = pulse_ms
        self.pulses = 0

    def pulse(self, duration_ms: float | None = None) -> None:
        self.link.write_coil(self.coil, True)
        self.pulses += 1
        width = (self.pulse_ms if duration_ms is None else duration_ms) / 1e3
        timer = threading.Timer(width, self._drop)
        timer.daemon = True
        timer.start()

    def _drop(self) -> None:
        # If the link closed meanwhile, the next pulse starts from a write of 1 anyway.
        with contextlib.suppress(HalError):
            self.link.submit(lambda: self.link.write_coil_now(self.coil, False))


class ModbusRig:
    """Satisfies :class:`hal.roles.Rig` over a :class:`ModbusLink`.

    On every (re)connection the device watchdog is armed with rig.toml's ``watchdog.timeout_ms``.
    ``write_setpoints`` feeds it: every valid write does on devices with ``feed = "any-write"``; with
    ``feed = "register"`` the watchdog register is rewritten after the setpoints.
    """

    def __init__(self, config: RigConfig, link: ModbusLink | None = None) -> None:
        if not config.transport.is_modbus:
            raise HalError(
                f"{config.path}: transport {config.transport.kind!r} is not Modbus; use hal.open_rig"
            )
        self.config = config
        self.link = link or ModbusLink(config.transport)
        self._watchdog_ms = config.watchdog.timeout_ms
        self._reads = plan_batches(
            [Span(c.pressure_register, c.width, i) for i, c in enumerate(config.channels)], MAX_READ_REGISTERS
        )
        self._writes = plan_batches(
            [Span(c.setpoint_register, c.width, i) for i, c in enumerate(config.channels)],
            MAX_WRITE_REGISTERS,
        )
        self._codec = ChannelCodec(config.channels)
        self.link.on_connect.append(self._arm_now)
        self.trigger = (
            ModbusTrigger(self.link, config.trigger.coil, config.trigger.pulse_ms) if config.trigger else None
        )

    # -- lifecycle ------------------------------------------------------------------------------------
    def connect(self) -> ModbusRig:
        self.link.open()
        return self

    def close(self) -> None:
        """Vent (best effort: the device watchdog vents anyway if the link is gone), then close."""
        with contextlib.suppress(HalError):
            self.vent(True)
        self.link.close()

    def __enter__(self) -> ModbusRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- roles ----------------------------------------------------------------------------------------
    @property
    def batches(self) -> dict[str, int]:
        """How many requests one read and one write of all channels take."""
        return {"read": len(self._reads), "write": len(self._writes)}

    def read_pressures(self) -> PressureSample:
        return self.link.call(self._read_now)

    def _read_now(self) -> PressureSample:
        words: list[list[int]] = [[] for _ in CHANNELS]
        t0 = time.monotonic_ns()
        for batch in self._reads:
            regs = self.link.read_input_now(batch.start, batch.count)
            for span in batch.spans:
                words[span.key] = regs[span.start - batch.start : span.start - batch.start + span.count]
        t1 = time.monotonic_ns()
        return PressureSample((t0 + t1) // 2, self._codec.decode(words))

    def write_setpoints(self, kpa: np.ndarray) -> None:
        words = self._codec.encode(check_setpoints(self.config, kpa))
        self.link.call(lambda: self._write_now(words))

    def exchange(self, kpa: np.ndarray) -> PressureSample:
        """One control cycle in one call on the link's thread: write the setpoints, then read pressures."""
        words = self._codec.encode(check_setpoints(self.config, kpa))
        return self.link.call(lambda: (self._write_now(words), self._read_now())[1])

    def _write_now(self, words: list[list[int]]) -> None:
        for batch in self._writes:
            regs: list[int] = []
            for span in batch.spans:
                regs.extend(words[span.key])
            self.link.write_registers_now(batch.start, regs)
        if self.config.watchdog.feed == "register":
            self._feed_now()

    def set_pump(self, on: bool) -> None:
        self._coil(self.config.pump_coil, on, "pump.coil")

    def vent(self, on: bool = True) -> None:
        self._coil(self.config.vent_coil, on, "vent.coil")

    def arm_watchdog(self, timeout_ms: int | None = None) -> None:
        if timeout_ms is not None:
            if not 0 <= timeout_ms <= 65535:
                raise HalError(f"watchdog timeout {timeout_ms} ms is outside 0..65535")
            self._watchdog_ms = int(timeout_ms)
        self.link.call(self._arm_now)

    def _arm_now(self) -> None:
        if self.config.watchdog.register is not None:
            self.link.write_registers_now(self.config.watchdog.register, [self._watchdog_ms])

    def feed_watchdog(self) -> None:
        self.link.call(self._feed_now)

    def _feed_now(self) -> None:
        self._arm_now()

    def read_status(self) -> RigStatus:
        reg = self.config.status.register
        if reg is None:
            raise HalError(f"{self.config.path}: no [status] register declared; cannot read the status bits")
        (raw,) = self.link.read_input_registers(reg, 1)
        s = self.config.status
        return RigStatus(
            watchdog_tripped=bool(raw >> s.watchdog_tripped & 1),
            relief_open=bool(raw >> s.relief_open & 1),
            pump_on=bool(raw >> s.pump_on & 1),
            raw=raw,
        )

    def clear_trip(self) -> None:
        self._coil(self.config.watchdog.clear_coil, True, "watchdog.clear_coil")

    def link_stats(self) -> dict[str, Any]:
        return self.link.stats.snapshot()

    # -- helpers --------------------------------------------------------------------------------------
    def _coil(self, coil: int | None, value: bool, key: str) -> None:
        if coil is None:
            raise HalError(f"{self.config.path}: {key} is not declared; this rig has no such output")
        self.link.call(lambda: self.link.write_coil_now(coil, value))

"""A rig on a Modbus link: the registers and coils rig.toml declares, as a :class:`hal.rig.RigBackend`."""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable

from hal.codec import MAX_READ_REGISTERS, MAX_WRITE_REGISTERS, ChannelCodec, Span, plan_batches
from hal.config import RigConfig
from hal.errors import HalError
from hal.modbus import ModbusLink
from hal.rig import DeviceRig
from kinematics.names import CHANNELS

_STATUS = -1  # the span key of the status register among the channels' (0..8)


class ModbusBackend:
    """Moves register words over a :class:`ModbusLink`: the nine channels in as few requests as the
    map allows (:func:`hal.codec.plan_batches`), the outputs as coils, the watchdog as a register."""

    def __init__(self, config: RigConfig, link: ModbusLink | None = None) -> None:
        self.config = config
        self.link = link or ModbusLink(config.transport)
        self.stats = self.link.stats
        self.on_connect = self.link.on_connect
        self.codec = ChannelCodec(config.channels)
        self.status_bits = config.status
        self.clock: Callable[[], int] = time.monotonic_ns
        spans = [Span(c.pressure_register, c.width, i) for i, c in enumerate(config.channels)]
        if config.status.register is not None:
            spans.append(Span(config.status.register, 1, _STATUS))
        # the status word rides along with the pressures when its register touches theirs
        self.reads = [
            b for b in plan_batches(spans, MAX_READ_REGISTERS) if any(s.key != _STATUS for s in b.spans)
        ]
        self.pressure_status: int | None = None
        self.writes = plan_batches(
            [Span(c.setpoint_register, c.width, i) for i, c in enumerate(config.channels)],
            MAX_WRITE_REGISTERS,
        )
        self.call = self.link.call
        self.urgently = self.link.urgently
        if self.reads:
            self.link.warm_read = (self.reads[0].start, self.reads[0].count)

    def open(self) -> None:
        self.link.open()

    def close(self) -> None:
        self.link.close()

    def read_pressures(self) -> list[list[int]]:
        words: list[list[int]] = [[] for _ in CHANNELS]
        status = None
        for batch in self.reads:
            regs = self.link.read_input_now(batch.start, batch.count)
            for span in batch.spans:
                got = regs[span.start - batch.start : span.start - batch.start + span.count]
                if span.key == _STATUS:
                    status = got[0]
                else:
                    words[span.key] = got
        self.pressure_status = status
        return words

    def write_setpoints(self, raw: list[list[int]]) -> None:
        for batch in self.writes:
            regs: list[int] = []
            for span in batch.spans:
                regs.extend(raw[span.key])
            self.link.write_registers_now(batch.start, regs)

    def write_watchdog(self, timeout_ms: int) -> None:
        if self.config.watchdog.register is not None:
            self.link.write_registers_now(self.config.watchdog.register, [timeout_ms])

    def set_pump(self, on: bool) -> None:
        self._coil(self.config.pump_coil, on, "pump.coil")

    def set_vent(self, on: bool) -> None:
        self._coil(self.config.vent_coil, on, "vent.coil")

    def clear_trip(self) -> None:
        self._coil(self.config.watchdog.clear_coil, True, "watchdog.clear_coil")

    def read_status_word(self) -> int:
        reg = self.config.status.register
        if reg is None:
            raise HalError(f"{self.config.path}: no [status] register declared; cannot read the status bits")
        (word,) = self.link.read_input_now(reg, 1)
        return word

    def pulse(self, width_ms: float) -> None:
        """The trigger coil high now; its drop queued on the link after ``width_ms``."""
        assert self.config.trigger is not None
        coil = self.config.trigger.coil
        self.link.write_coil_now(coil, True)
        timer = threading.Timer(width_ms / 1e3, self._drop, (coil,))
        timer.daemon = True
        timer.start()

    def _drop(self, coil: int) -> None:
        # If the link closed meanwhile, the next pulse starts from a write of 1 anyway.
        with contextlib.suppress(HalError):
            self.link.submit(lambda: self.link.write_coil_now(coil, False))

    def _coil(self, coil: int | None, value: bool, key: str) -> None:
        if coil is None:
            raise HalError(f"{self.config.path}: {key} is not declared; this rig has no such output")
        self.link.write_coil_now(coil, value)


class ModbusRig(DeviceRig):
    """:class:`hal.rig.DeviceRig` on a :class:`ModbusBackend` (Modbus TCP, RTU, RTU over TCP)."""

    def __init__(self, config: RigConfig, link: ModbusLink | None = None) -> None:
        if not config.transport.is_modbus:
            raise HalError(
                f"{config.path}: transport {config.transport.kind!r} is not Modbus; use hal.open_rig"
            )
        self._modbus = ModbusBackend(config, link)
        super().__init__(config, self._modbus)

    @property
    def link(self) -> ModbusLink:
        return self._modbus.link

    @property
    def batches(self) -> dict[str, int]:
        """How many requests one read and one write of all channels take."""
        return {"read": len(self._modbus.reads), "write": len(self._modbus.writes)}

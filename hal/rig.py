"""The rig, written once over a narrow backend that only moves values.

:class:`DeviceRig` satisfies :class:`hal.roles.Rig`: it checks setpoints against the rig's limits,
converts them with the backend's codec, arms, feeds and disarms the device watchdog, vents, switches
the pump, decodes the status word, pulses the trigger, reports the link's statistics and closes. A
:class:`RigBackend` moves the values: Modbus registers (:mod:`hal.modbus_rig`), the valve board's lines
(:mod:`hal.serial_board`) or the in-process twin's device (``sim.twin``), so a simulator is a backend
swapped in, as in ophyd-async.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Sequence
from typing import Any, Protocol, TypeVar

import numpy as np

from hal.config import RigConfig, StatusBits
from hal.errors import HalError
from hal.limits import check_setpoints
from hal.roles import PressureSample, RigStatus
from hal.stats import LinkStats

T = TypeVar("T")


class ValueCodec(Protocol):
    """Physical values (9,) kPa ⇄ what a backend moves (:class:`hal.codec.ChannelCodec` for registers)."""

    def encode(self, values: np.ndarray) -> Any: ...

    def decode(self, raw: Any) -> np.ndarray: ...


class PlainValues:
    """The codec of a backend that moves kPa as they are (the valve board's text, the twin)."""

    def encode(self, values: np.ndarray) -> np.ndarray:
        return values

    def decode(self, raw: Sequence[float]) -> np.ndarray:
        return np.array(raw, dtype=float)


class RigBackend(Protocol):
    """What a transport must do for :class:`DeviceRig`; every method but :meth:`call`, :meth:`open`
    and :meth:`close` runs inside :meth:`call` (on the link's owner thread, or under the twin's lock).

    ``codec`` converts setpoints and readings; ``status_bits`` says which bit of the status word means
    what; ``clock`` stamps readings (monotonic ns); ``on_connect`` runs after every (re)connection.
    """

    stats: LinkStats
    codec: ValueCodec
    status_bits: StatusBits
    clock: Callable[[], int]
    on_connect: list[Callable[[], None]]

    def open(self) -> None: ...

    def close(self) -> None: ...

    def call(self, fn: Callable[[], T]) -> T: ...

    def read_pressures(self) -> Any:
        """The nine readings as the codec decodes them."""
        ...

    def write_setpoints(self, raw: Any) -> None: ...

    def write_watchdog(self, timeout_ms: int) -> None:
        """Set the device watchdog's timeout (0 disarms); also feeds it."""
        ...

    def set_pump(self, on: bool) -> None: ...

    def set_vent(self, on: bool) -> None: ...

    def clear_trip(self) -> None: ...

    def read_status_word(self) -> int: ...

    def pulse(self, width_ms: float) -> None:
        """Start a trigger pulse of ``width_ms``; returns at once."""
        ...


def decode_status(word: int, bits: StatusBits) -> RigStatus:
    """The status word's bits by meaning (the one decoder of every rig's status)."""
    return RigStatus(
        watchdog_tripped=bool(word >> bits.watchdog_tripped & 1),
        relief_open=bool(word >> bits.relief_open & 1),
        pump_on=bool(word >> bits.pump_on & 1),
        raw=word,
    )


class RigTrigger:
    """The camera trigger (a :class:`hal.roles.DigitalOutput`): a pulse of rig.toml's ``pulse_ms``."""

    def __init__(self, rig: DeviceRig, pulse_ms: float) -> None:
        self._rig = rig
        self.pulse_ms = pulse_ms

    def pulse(self, duration_ms: float | None = None) -> None:
        width = self.pulse_ms if duration_ms is None else duration_ms
        backend = self._rig.backend
        backend.call(lambda: backend.pulse(width))


class DeviceRig:
    """Satisfies :class:`hal.roles.Rig` over a :class:`RigBackend`.

    On every (re)connection the device watchdog is armed with rig.toml's ``watchdog.timeout_ms``.
    ``write_setpoints`` feeds it: every valid write does on devices with ``feed = "any-write"``; with
    ``feed = "register"`` the watchdog is rewritten after the setpoints.
    """

    def __init__(self, config: RigConfig, backend: RigBackend) -> None:
        self.config = config
        self.backend = backend
        self._codec = backend.codec
        self._clock = backend.clock
        self._watchdog_ms = config.watchdog.timeout_ms
        self._feed_register = config.watchdog.feed == "register"
        self._withheld = False  # a FAULT latched: the device watchdog is neither fed nor armed
        self._zero = self._codec.encode(np.zeros(len(config.channels)))
        backend.on_connect.append(self._arm_hook)
        self.trigger = RigTrigger(self, config.trigger.pulse_ms) if config.trigger is not None else None

    # -- lifecycle ------------------------------------------------------------------------------------
    def connect(self) -> DeviceRig:
        self.backend.open()
        return self

    def close(self) -> None:
        """Vent, then disarm the device watchdog and switch the pump off, then close the link.

        Each step is best effort. The watchdog is disarmed only once the vent got through: if the link
        is gone, the armed watchdog is what vents the rig, so it stays armed. Left armed after a clean
        close, it would trip the device 500 ms after every run.
        """
        backend = self.backend
        try:
            self.vent(True)
        except HalError:
            pass  # the device watchdog vents it: keep it armed
        else:
            with contextlib.suppress(HalError):
                backend.call(lambda: backend.write_watchdog(0))
        with contextlib.suppress(HalError):
            self.set_pump(False)
        backend.close()

    def __enter__(self) -> DeviceRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- roles ----------------------------------------------------------------------------------------
    def read_pressures(self) -> PressureSample:
        return self.backend.call(self._read_now)

    def _read_now(self) -> PressureSample:
        t0 = self._clock()
        raw = self.backend.read_pressures()
        t1 = self._clock()
        word = getattr(self.backend, "pressure_status", None)
        status = decode_status(word, self.backend.status_bits) if word is not None else None
        return PressureSample((t0 + t1) // 2, self._codec.decode(raw), status)

    def write_setpoints(self, kpa: np.ndarray) -> None:
        raw = self._codec.encode(check_setpoints(self.config, kpa))
        self.backend.call(lambda: self._write_now(raw))

    def _write_now(self, raw: Any) -> None:
        self.backend.write_setpoints(raw)
        if self._feed_register:
            self._arm_hook()

    def set_pump(self, on: bool) -> None:
        self.backend.call(lambda: self.backend.set_pump(bool(on)))

    def vent(self, on: bool = True) -> None:
        """``on``: the vent output, then setpoints 0 kPa, each tried whatever the other did, on a lost
        link through a connection reopened at once (``urgently``); raises only when neither got
        through. ``False``: release the vent output."""
        backend = self.backend
        if not on:
            backend.call(lambda: backend.set_vent(False))
            return
        urgently = getattr(backend, "urgently", backend.call)
        urgently(self._vent_now)

    def _vent_now(self) -> None:
        errors: list[HalError] = []
        for step in (lambda: self.backend.set_vent(True), lambda: self.backend.write_setpoints(self._zero)):
            try:
                step()
            except HalError as exc:
                errors.append(exc)
        if len(errors) == 2:
            raise errors[0]

    def arm_watchdog(self, timeout_ms: int | None = None) -> None:
        if timeout_ms is not None:
            if not 0 <= timeout_ms <= 65535:
                raise HalError(f"watchdog timeout {timeout_ms} ms is outside 0..65535")
            self._watchdog_ms = int(timeout_ms)
        self.backend.call(self._arm_now)

    def _arm_now(self) -> None:
        self.backend.write_watchdog(self._watchdog_ms)

    def _arm_hook(self) -> None:
        # a reconnection after a FAULT must not feed the watchdog the controller has stopped feeding
        if not self._withheld:
            self._arm_now()

    def feed_watchdog(self) -> None:
        if not self._withheld:
            self.backend.call(self._arm_now)

    def withhold_watchdog(self) -> None:
        self._withheld = True

    def resume_watchdog(self) -> None:
        self._withheld = False

    def read_status(self) -> RigStatus:
        word = self.backend.call(self.backend.read_status_word)
        return decode_status(word, self.backend.status_bits)

    def clear_trip(self) -> None:
        self.backend.call(self.backend.clear_trip)

    def link_stats(self) -> dict[str, Any]:
        return self.backend.stats.snapshot()

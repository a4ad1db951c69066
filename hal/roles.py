"""Device roles: one small :class:`typing.Protocol` per thing a rig can do.

The controller is written against these roles only. One implementation, :class:`hal.rig.DeviceRig`,
satisfies them over each backend (a Modbus rig, the line-based valve board, the in-process simulated
twin), so code that runs against one runs against the others.
Pressures are gauge kPa; arrays are ``(9,)`` in :data:`kinematics.names.CHANNELS` order
(F1..F6, P1..P3); timestamps are ``time.monotonic_ns()``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class RigStatus:
    """The device's status bits (docs/files/rig.md: input register 100 on the simulated rig)."""

    watchdog_tripped: bool
    relief_open: bool
    pump_on: bool
    raw: int = 0


@dataclass(frozen=True)
class PressureSample:
    """One reading of all channels: ``t_ns`` (monotonic ns, middle of the transaction) and
    ``kpa`` (9,) gauge kPa in CHANNELS order; ``status``, the device's status bits when they came with
    the reading (the valve board's READ, a Modbus status register next to the pressures), else None."""

    t_ns: int
    kpa: np.ndarray
    status: RigStatus | None = None


@runtime_checkable
class PressureInputs(Protocol):
    def read_pressures(self) -> PressureSample:
        """All nine measured pressures, one timestamp."""
        ...


@runtime_checkable
class PressureSetpoints(Protocol):
    def write_setpoints(self, kpa: np.ndarray) -> None:
        """Command all nine channels, (9,) kPa in CHANNELS order; refused if outside the rig's limits."""
        ...


@runtime_checkable
class Pump(Protocol):
    def set_pump(self, on: bool) -> None: ...


@runtime_checkable
class Vent(Protocol):
    def vent(self, on: bool = True) -> None:
        """Open every channel to atmosphere (``on``: the vent output and setpoints 0, on a lost link
        through a reopened port at once), or release the vent (``False``)."""
        ...


@runtime_checkable
class DeviceWatchdog(Protocol):
    def arm_watchdog(self, timeout_ms: int | None = None) -> None:
        """Arm the device's own watchdog (rig.toml's timeout unless given; 0 disarms)."""
        ...

    def feed_watchdog(self) -> None:
        """Count as a valid write without changing a setpoint (nothing while withheld)."""
        ...

    def withhold_watchdog(self) -> None:
        """Stop feeding the device watchdog (a FAULT latched): neither :meth:`feed_watchdog` nor a
        reconnection arms or feeds it, so a device the controller cannot vent vents itself."""
        ...

    def resume_watchdog(self) -> None:
        """Feed the device watchdog again (the fault was cleared)."""
        ...

    def read_status(self) -> RigStatus: ...

    def clear_trip(self) -> None:
        """Clear a latched watchdog trip (the device stays vented until setpoints are written again)."""
        ...


@runtime_checkable
class DigitalOutput(Protocol):
    def pulse(self, duration_ms: float | None = None) -> None:
        """A pulse on the output (the camera trigger); returns at once, the output drops by itself."""
        ...


@runtime_checkable
class LinkStatistics(Protocol):
    def link_stats(self) -> dict[str, Any]:
        """A snapshot of :class:`hal.stats.LinkStats` (transactions, latency, errors by kind)."""
        ...


@runtime_checkable
class Rig(PressureInputs, PressureSetpoints, Pump, Vent, DeviceWatchdog, LinkStatistics, Protocol):
    """Everything a connected rig offers; ``trigger`` is a :class:`DigitalOutput` or ``None``."""

    @property
    def trigger(self) -> DigitalOutput | None: ...

    def close(self) -> None:
        """Vent, then disarm the device watchdog (only if the vent got through) and switch the pump off,
        then close the link."""
        ...

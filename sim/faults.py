"""Faults a test can switch on while the simulated rig runs.

Link faults act on replies (every endpoint: Modbus TCP, RTU over TCP, RTU on the pty, the valve board):

- ``no_reply``: the request is read and answered with silence;
- ``late_reply``: the reply leaves ``delay_s`` late (default 0.2 s);
- ``exception_reply``: a Modbus exception with ``code`` (default 4, device failure); ``ERR`` on the board;
- ``corrupt_frame``: bytes of the reply are damaged (RTU: the CRC; TCP: the MBAP protocol id;
  board: the checksum);
- ``truncated_frame``: only the first half of the reply is sent.

Plant faults: ``stuck_sensor`` (``channel``), ``leak`` (``channel``), ``pump_failure``.
Device faults: ``device_trip`` (the device trips at once as if its watchdog had expired: every channel
vents and status bit ``watchdog_tripped`` latches until a clear; acts once per count),
``relief_open`` (status bit ``relief_open`` reported while the fault is on).
Camera faults (forwarded to the simulated camera): ``camera_frozen``, ``camera_corrupt``.

A fault with ``count = n`` acts on the next n replies and then clears itself; without a count it stays
until cleared. Every time a fault acts is counted in :attr:`FaultBoard.applied`.
"""

from __future__ import annotations

import threading
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from hal.errors import HalError
from kinematics.names import CHANNELS

LINK_FAULTS = ("no_reply", "late_reply", "exception_reply", "corrupt_frame", "truncated_frame")
PLANT_FAULTS = ("stuck_sensor", "leak", "pump_failure")
DEVICE_FAULTS = ("device_trip", "relief_open")
CAMERA_FAULTS = ("camera_frozen", "camera_corrupt")
FAULTS = LINK_FAULTS + PLANT_FAULTS + DEVICE_FAULTS + CAMERA_FAULTS
_PARAMS = {"late_reply": {"delay_s"}, "exception_reply": {"code"}, "stuck_sensor": {"channel"}}
_PARAMS["leak"] = {"channel"}


@dataclass
class Fault:
    name: str
    count: int | None = None
    params: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "count": self.count, **self.params}


class FaultBoard:
    """The active faults; thread-safe (the control channel and the servers share it)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.active: dict[str, Fault] = {}
        self.applied: Counter[str] = Counter()

    def set(self, name: str, count: int | None = None, **params: Any) -> Fault:
        """Switch ``name`` on (replacing any earlier setting of it). Raises :class:`HalError` on bad input."""
        if name not in FAULTS:
            raise HalError(f"unknown fault {name!r}; faults are {', '.join(FAULTS)}")
        allowed = _PARAMS.get(name, set())
        for key in params:
            if key not in allowed:
                raise HalError(
                    f"fault {name}: unknown parameter {key!r} "
                    f"(allowed: {', '.join(sorted(allowed)) or 'none'})"
                )
        if count is not None and (isinstance(count, bool) or not isinstance(count, int) or count < 1):
            raise HalError(f"fault {name}: count must be a positive integer, got {count!r}")
        if name in ("stuck_sensor", "leak"):
            channel = params.get("channel")
            if channel not in CHANNELS:
                raise HalError(f"fault {name}: channel must be one of {', '.join(CHANNELS)}, got {channel!r}")
        if name == "late_reply":
            delay = params.setdefault("delay_s", 0.2)
            if isinstance(delay, bool) or not isinstance(delay, int | float) or not 0 < delay <= 30:
                raise HalError(f"fault late_reply: delay_s must lie in (0, 30] s, got {delay!r}")
        if name == "exception_reply":
            code = params.setdefault("code", 4)
            if isinstance(code, bool) or not isinstance(code, int) or not 1 <= code <= 255:
                raise HalError(f"fault exception_reply: code must be 1..255, got {code!r}")
        fault = Fault(name, count, dict(params))
        with self._lock:
            key = name if name not in ("stuck_sensor", "leak") else f"{name}:{params['channel']}"
            self.active[key] = fault
        return fault

    def clear(self, name: str | None = None) -> None:
        with self._lock:
            if name is None:
                self.active.clear()
            else:
                for key in [k for k in self.active if k == name or k.startswith(name + ":")]:
                    del self.active[key]

    def take(self, name: str) -> Fault | None:
        """The link fault ``name`` if active, consuming one of its count; counts it as applied."""
        with self._lock:
            fault = self.active.get(name)
            if fault is None:
                return None
            if fault.count is not None:
                fault.count -= 1
                if fault.count <= 0:
                    del self.active[name]
            self.applied[name] += 1
            return fault

    def peek(self, name: str) -> list[Fault]:
        with self._lock:
            return [f for k, f in self.active.items() if k == name or k.startswith(name + ":")]

    def snapshot(self) -> dict[str, Any]:
        with self._lock:
            return {
                "active": [f.to_dict() for f in self.active.values()],
                "applied": dict(self.applied),
            }

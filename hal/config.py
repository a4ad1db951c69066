"""rig.toml: what a rig is made of and where each signal lives.

:func:`load_rig` reads and checks a rig file (the types and ranges in :mod:`hal.rig_schema`, what spans
keys here); every error names the file, the key, the line and the reason, all of them at once, so a bad
file fails before any valve moves. The file format is described in ``docs/hal.md``; the simulated
rig's file is ``examples/rigs/sim.toml``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from checked import FileProblems, Problem, key_lines, line_of, parse_toml, read_text, validate
from checked.lines import Path as KeyPath
from checked.lines import dotted
from hal.codec import raw_range
from hal.errors import RigConfigError
from hal.rig_schema import RigFile, TransportTable
from kinematics.names import CHANNELS

#: Data types a channel's registers can hold, and how many 16-bit registers each takes.
DATA_TYPES: dict[str, int] = {"int16": 1, "uint16": 1, "int32": 2, "uint32": 2, "float32": 2}


@dataclass(frozen=True)
class Transport:
    """How to reach the rig. ``kind`` is one of the transports of :class:`hal.rig_schema.TransportTable`.

    ``host``/``port`` for the TCP kinds; ``device`` (a path or a pyserial URL) with ``baud``, ``parity``,
    ``stopbits`` and ``bytesize`` for the serial kinds. ``timeout_s`` bounds one attempt, ``retries`` is
    the number of extra attempts, so a dead link is reported after at most
    ``timeout_s * (retries + 1)``. Reconnection waits ``backoff_initial_s``, doubling up to
    ``backoff_max_s``.
    """

    kind: str
    host: str = "127.0.0.1"
    port: int = 502
    device: str = ""
    baud: int = 115200
    parity: str = "N"
    stopbits: int = 1
    bytesize: int = 8
    unit: int = 1
    timeout_s: float = 0.05
    retries: int = 2
    backoff_initial_s: float = 0.05
    backoff_max_s: float = 2.0

    @property
    def is_modbus(self) -> bool:
        return self.kind.startswith("modbus")

    def describe(self) -> str:
        if self.kind in ("modbus-tcp", "modbus-rtu-tcp"):
            return f"{self.kind} {self.host}:{self.port} unit {self.unit}"
        if self.kind == "modbus-rtu":
            return f"{self.kind} {self.device} {self.baud} {self.parity}{self.stopbits} unit {self.unit}"
        return f"{self.kind} {self.device} {self.baud}"


@dataclass(frozen=True)
class Channel:
    """One actuator channel: registers (Modbus kinds), encoding and limits.

    Physical value = raw · ``scale`` + ``offset`` in ``units`` (kPa). ``p_min_kpa``/``p_max_kpa`` and
    ``max_slew_kpa_s`` are the limits the controller enforces; the HAL refuses setpoints outside them.
    """

    name: str
    setpoint_register: int | None
    pressure_register: int | None
    data_type: str = "int16"
    word_order: str = "big"
    scale: float = 0.1
    offset: float = 0.0
    units: str = "kPa"
    p_min_kpa: float = -60.0
    p_max_kpa: float = 150.0
    max_slew_kpa_s: float = 500.0

    @property
    def width(self) -> int:
        """Registers per value."""
        return DATA_TYPES[self.data_type]


@dataclass(frozen=True)
class Watchdog:
    """The device watchdog: ``register`` (holding) takes ``timeout_ms`` (0 = off); writing 1 to
    ``clear_coil`` clears a latched trip. ``feed`` is ``any-write`` (every valid write feeds it, as on the
    simulated rig) or ``register`` (the HAL rewrites the register after every setpoint write)."""

    register: int | None = None
    timeout_ms: int = 500
    clear_coil: int | None = None
    feed: str = "any-write"


@dataclass(frozen=True)
class StatusBits:
    """The status input register and which bit means what."""

    register: int | None = None
    watchdog_tripped: int = 0
    relief_open: int = 1
    pump_on: int = 2


@dataclass(frozen=True)
class Trigger:
    """A digital output pulsed per camera frame (a coil), ``pulse_ms`` wide."""

    coil: int
    pulse_ms: float = 5.0


@dataclass(frozen=True)
class Camera:
    """Where frames come from (a device index, a file or a URL) and the calib.toml to use."""

    source: str
    calib: Path | None = None


@dataclass(frozen=True)
class RigConfig:
    """A whole rig.toml, checked. ``channels`` holds all nine in CHANNELS order."""

    path: Path
    name: str
    transport: Transport
    channels: tuple[Channel, ...]
    pump_coil: int | None = None
    vent_coil: int | None = None
    watchdog: Watchdog = field(default_factory=Watchdog)
    status: StatusBits = field(default_factory=StatusBits)
    trigger: Trigger | None = None
    camera: Camera | None = None
    sensor_timeout_s: float = 0.2
    loop_watchdog_s: float = 0.25
    loop_realtime_priority: int = 40
    control_rate_hz: float | None = None
    pose_hold_s: float = 0.3
    pose_fault_s: float = 1.5
    sim: dict[str, Any] = field(default_factory=dict)
    raw: dict[str, Any] = field(default_factory=dict)

    def channel(self, name: str) -> Channel:
        return self.channels[CHANNELS.index(name)]

    @property
    def p_min_kpa(self) -> list[float]:
        return [c.p_min_kpa for c in self.channels]

    @property
    def p_max_kpa(self) -> list[float]:
        return [c.p_max_kpa for c in self.channels]

    @property
    def max_slew_kpa_s(self) -> list[float]:
        return [c.max_slew_kpa_s for c in self.channels]

    @cached_property
    def limit_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """``(p_min, p_max)``, each (9,) kPa, for checks at control rate."""
        return np.array(self.p_min_kpa), np.array(self.p_max_kpa)


# --------------------------------------------------------------------------------------------------
# Loading


def load_rig(path: str | Path) -> RigConfig:
    """Read and check a rig.toml through the guarded path (size, binary, encoding, nesting). Raises
    :class:`RigConfigError` naming the file, key, line and reason of every problem."""
    path = Path(path)
    try:
        text = read_text(path, "rig file (rig.toml)")
    except OSError as exc:
        raise RigConfigError(f"{path}: cannot read rig file ({exc.strerror}); check the path") from exc
    except FileProblems as exc:
        raise _error(exc) from None
    return parse_rig(text, path)


def parse_rig(text: str, path: str | Path = "<rig.toml>") -> RigConfig:
    """Check the text of a rig.toml (``path`` names it in errors and anchors relative paths)."""
    path = Path(path)
    try:
        data = parse_toml(text, str(path))
        # an empty [trigger] or [camera] means none
        data = {k: v for k, v in data.items() if not (k in ("trigger", "camera") and v == {})}
        model = validate(RigFile, data, str(path), text)
        return _Builder(path, data, text).rig(model)
    except FileProblems as exc:
        raise _error(exc) from None


def _error(exc: FileProblems) -> RigConfigError:
    """Every problem on one line, each ``FILE: key: problem (line N)``: a rig error starts with the file
    and the key (what the operator looks for first); the line follows."""

    def one(p: Problem) -> str:
        text = f"{p.file}: {p.key}: {p.message}" if p.key else f"{p.file}: {p.message}"
        return text + (f" (line {p.line})" if p.line is not None and p.key else "")

    return RigConfigError("; ".join(one(p) for p in exc.problems))


_ENCODING = (
    "data_type",
    "word_order",
    "scale",
    "offset",
    "units",
    "p_min_kpa",
    "p_max_kpa",
    "max_slew_kpa_s",
)
_ENCODING_DEFAULTS: dict[str, Any] = {"data_type": "int16", "word_order": "big", "scale": 0.1, "offset": 0.0}
_ENCODING_DEFAULTS["units"] = "kPa"


class _Builder:
    """The :class:`RigConfig` of a valid :class:`RigFile`, with the checks that span keys; every problem
    found is gathered and raised together."""

    def __init__(self, path: Path, data: dict[str, Any], text: str) -> None:
        self.path = path
        self.data = data
        self.lines = key_lines(text)
        self.problems: list[Problem] = []

    def fail(self, at: KeyPath, message: str) -> None:
        self.problems.append(Problem(str(self.path), line_of(self.lines, at), dotted(at), message, at))

    def rig(self, m: RigFile) -> RigConfig:
        transport = self.transport(m.transport)
        channels = tuple(c for c in (self.channel(m, name, transport) for name in CHANNELS) if c is not None)
        s = m.status
        status = StatusBits(s.register_, s.watchdog_tripped_bit, s.relief_open_bit, s.pump_on_bit)
        if len({status.watchdog_tripped, status.relief_open, status.pump_on}) != 3:
            self.fail(("status",), "watchdog_tripped_bit, relief_open_bit and pump_on_bit must differ")
        if not m.rig.pose_hold_s < m.rig.pose_fault_s:
            self.fail(
                ("rig", "pose_fault_s"),
                f"pose_fault_s = {m.rig.pose_fault_s:g} s must be longer than pose_hold_s = "
                f"{m.rig.pose_hold_s:g} s (the hold comes first, then the fault)",
            )
        w = m.watchdog
        config = RigConfig(
            path=self.path,
            name=m.rig.name or self.path.stem,
            transport=transport,
            channels=channels,
            pump_coil=m.pump.coil,
            vent_coil=m.vent.coil,
            watchdog=Watchdog(w.register_, w.timeout_ms, w.clear_coil, w.feed),
            status=status,
            trigger=None if m.trigger is None else Trigger(m.trigger.coil, m.trigger.pulse_ms),
            camera=self.camera(m),
            sensor_timeout_s=m.rig.sensor_timeout_s,
            loop_watchdog_s=m.rig.loop_watchdog_s,
            loop_realtime_priority=m.rig.loop_realtime_priority,
            control_rate_hz=m.rig.control_rate_hz,
            pose_hold_s=m.rig.pose_hold_s,
            pose_fault_s=m.rig.pose_fault_s,
            sim=dict(m.sim),
            raw=self.data,
        )
        if transport.is_modbus and not self.problems:
            self.check_modbus(config)
        if self.problems:
            raise FileProblems(self.problems)
        return config

    def transport(self, t: TransportTable) -> Transport:
        tcp = t.kind in ("modbus-tcp", "modbus-rtu-tcp")
        needed = ("host", "port") if tcp else ("device",)
        for key in needed:
            if getattr(t, key) is None:
                self.fail(("transport", key), f"missing; it is required for kind {t.kind!r}")
        if not t.backoff_initial_s <= t.backoff_max_s:
            self.fail(
                ("transport", "backoff_initial_s"),
                f"need 0 < backoff_initial_s ({t.backoff_initial_s}) <= backoff_max_s ({t.backoff_max_s})",
            )
        return Transport(
            kind=t.kind,
            host=(t.host or "") if tcp else "",
            port=(t.port or 0) if tcp else 0,
            device="" if tcp else (t.device or ""),
            baud=t.baud,
            parity=t.parity,
            stopbits=t.stopbits,
            bytesize=t.bytesize,
            unit=t.unit,
            timeout_s=t.timeout_s,
            retries=t.retries,
            backoff_initial_s=t.backoff_initial_s,
            backoff_max_s=t.backoff_max_s,
        )

    def encoding(self, m: RigFile, name: str) -> tuple[dict[str, Any], dict[str, KeyPath]]:
        """The channel's encoding and limits, its own over [defaults], and where each value came from."""
        own = getattr(m.channels, name)
        values: dict[str, Any] = {}
        where: dict[str, KeyPath] = {}
        for key in _ENCODING:
            for table, at in ((own, ("channels", name)), (m.defaults, ("defaults",))):
                if getattr(table, key) is not None:
                    values[key], where[key] = getattr(table, key), (*at, key)
                    break
            else:
                values[key], where[key] = _ENCODING_DEFAULTS.get(key), ("channels", name, key)
        return values, where

    def channel(self, m: RigFile, name: str, transport: Transport) -> Channel | None:
        v, where = self.encoding(m, name)
        before = len(self.problems)
        for key in ("p_min_kpa", "p_max_kpa", "max_slew_kpa_s"):
            if v[key] is None:
                self.fail(where[key], "missing; it is required (in the channel's table or [defaults])")
        if v["scale"] == 0:
            self.fail(where["scale"], "must not be zero")
        own = getattr(m.channels, name)
        registers = (own.setpoint_register, own.pressure_register)
        if transport.is_modbus:
            for key, reg in zip(("setpoint_register", "pressure_register"), registers, strict=True):
                if reg is None:
                    self.fail(("channels", name, key), "missing; it is required")
        if len(self.problems) > before:
            return None
        if not v["p_min_kpa"] < v["p_max_kpa"]:
            self.fail(
                ("channels", name),
                f"limits out of order: p_min_kpa {v['p_min_kpa']} must be below p_max_kpa {v['p_max_kpa']}",
            )
            return None
        channel = Channel(name, *registers, *(v[k] for k in _ENCODING))
        self.check_representable(channel)
        return channel

    def check_representable(self, c: Channel) -> None:
        lo_raw, hi_raw = raw_range(c.data_type)
        ends = sorted((lo_raw * c.scale + c.offset, hi_raw * c.scale + c.offset))
        if c.p_min_kpa < ends[0] or c.p_max_kpa > ends[1]:
            self.fail(
                ("channels", c.name),
                f"limits [{c.p_min_kpa}, {c.p_max_kpa}] kPa do not fit {c.data_type} with scale {c.scale} "
                f"and offset {c.offset} (representable {ends[0]:g}..{ends[1]:g} kPa)",
            )

    def camera(self, m: RigFile) -> Camera | None:
        if m.camera is None:
            return None
        calib = None
        if m.camera.calib is not None:
            calib = Path(m.camera.calib)
            if not calib.is_absolute():
                # Relative to the working directory when it exists there (repository-relative examples),
                # otherwise relative to the rig file.
                calib = calib if calib.exists() else self.path.parent / calib
        return Camera(m.camera.source, calib)

    # -- cross checks --------------------------------------------------------------------------------
    def check_modbus(self, config: RigConfig) -> None:
        """No two signals may share a register (or coil) within one table."""
        tables: dict[str, dict[int, str]] = {"holding": {}, "input": {}, "coil": {}}

        def claim(table: str, start: int | None, width: int, *at: str) -> None:
            if start is None:
                return
            if start + width - 1 > 65535:
                self.fail(at, f"register {start} + {width} runs past 65535")
                return
            for addr in range(start, start + width):
                other = tables[table].get(addr)
                if other is not None:
                    self.fail(at, f"overlapping registers: {table} {addr} is also used by {other}")
                    return
                tables[table][addr] = ".".join(at)

        for c in config.channels:
            claim("holding", c.setpoint_register, c.width, "channels", c.name, "setpoint_register")
            claim("input", c.pressure_register, c.width, "channels", c.name, "pressure_register")
        claim("holding", config.watchdog.register, 1, "watchdog", "register")
        claim("input", config.status.register, 1, "status", "register")
        claim("coil", config.pump_coil, 1, "pump", "coil")
        claim("coil", config.vent_coil, 1, "vent", "coil")
        claim("coil", config.watchdog.clear_coil, 1, "watchdog", "clear_coil")
        if config.trigger is not None:
            claim("coil", config.trigger.coil, 1, "trigger", "coil")

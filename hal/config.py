"""rig.toml: what a rig is made of and where each signal lives.

:func:`load_rig` reads and checks a rig file; every error names the file, the key and the reason, so a
bad file fails before any valve moves. The file format is described in ``docs/hal.md``; the simulated
rig's file is ``examples/rigs/sim.toml``.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from hal.codec import raw_range
from hal.errors import RigConfigError
from kinematics.names import CHANNELS

#: Data types a channel's registers can hold, and how many 16-bit registers each takes.
DATA_TYPES: dict[str, int] = {"int16": 1, "uint16": 1, "int32": 2, "uint32": 2, "float32": 2}
WORD_ORDERS: tuple[str, ...] = ("big", "little")
TRANSPORTS: tuple[str, ...] = ("modbus-tcp", "modbus-rtu", "modbus-rtu-tcp", "ascii-serial")
PARITIES: tuple[str, ...] = ("N", "E", "O")


@dataclass(frozen=True)
class Transport:
    """How to reach the rig. ``kind`` is one of :data:`TRANSPORTS`.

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
    control_rate_hz: float | None = None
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
    """Read and check a rig.toml. Raises :class:`RigConfigError` naming the file, key and reason."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise RigConfigError(f"{path}: cannot read rig file ({exc.strerror}); check the path") from exc
    return parse_rig(text, path)


def parse_rig(text: str, path: str | Path = "<rig.toml>") -> RigConfig:
    """Check the text of a rig.toml (``path`` names it in errors and anchors relative paths)."""
    path = Path(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RigConfigError(f"{path}: not valid TOML: {exc}") from exc
    return _Parser(path, data).rig()


_TOP_KEYS = {"rig", "transport", "defaults", "channels", "pump", "vent", "watchdog", "status", "trigger"}
_TOP_KEYS |= {"camera", "sim"}
_CHANNEL_KEYS = {
    "setpoint_register",
    "pressure_register",
    "data_type",
    "word_order",
    "scale",
    "offset",
    "units",
    "p_min_kpa",
    "p_max_kpa",
    "max_slew_kpa_s",
}


class _Parser:
    def __init__(self, path: Path, data: dict[str, Any]) -> None:
        self.path = path
        self.data = data

    def fail(self, key: str, reason: str) -> RigConfigError:
        return RigConfigError(f"{self.path}: {key}: {reason}")

    # -- typed getters ------------------------------------------------------------------------------
    def table(self, data: dict[str, Any], key: str, where: str, required: bool = False) -> dict[str, Any]:
        if key not in data:
            if required:
                raise self.fail(f"[{where}]", "missing table; add it (see docs/hal.md)")
            return {}
        value = data[key]
        if not isinstance(value, dict):
            raise self.fail(where, f"must be a table, got {type(value).__name__}")
        return value

    def known(self, table: dict[str, Any], keys: set[str], where: str) -> None:
        for key in table:
            if key not in keys:
                raise self.fail(f"{where}.{key}", f"unknown key (expected one of {', '.join(sorted(keys))})")

    def number(self, table: dict[str, Any], key: str, where: str, default: float | None) -> float:
        if key not in table:
            if default is None:
                raise self.fail(f"{where}.{key}", "missing; it is required")
            return default
        value = table[key]
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise self.fail(f"{where}.{key}", f"must be a finite number, got {value!r}")
        return float(value)

    def integer(
        self, table: dict[str, Any], key: str, where: str, default: int | None, lo: int, hi: int
    ) -> int:
        if key not in table:
            if default is None:
                raise self.fail(f"{where}.{key}", "missing; it is required")
            return default
        value = table[key]
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(f"{where}.{key}", f"must be an integer, got {value!r}")
        if not lo <= value <= hi:
            raise self.fail(f"{where}.{key}", f"{value} is outside {lo}..{hi}")
        return value

    def opt_integer(self, table: dict[str, Any], key: str, where: str, lo: int, hi: int) -> int | None:
        return self.integer(table, key, where, None, lo, hi) if key in table else None

    def string(self, table: dict[str, Any], key: str, where: str, default: str | None, choices=None) -> str:
        if key not in table:
            if default is None:
                raise self.fail(f"{where}.{key}", "missing; it is required")
            return default
        value = table[key]
        if not isinstance(value, str) or not value:
            raise self.fail(f"{where}.{key}", f"must be a non-empty string, got {value!r}")
        if choices is not None and value not in choices:
            raise self.fail(f"{where}.{key}", f"{value!r} is not one of {', '.join(choices)}")
        return value

    # -- sections -----------------------------------------------------------------------------------
    def rig(self) -> RigConfig:
        self.known(self.data, _TOP_KEYS, "rig file")
        rig = self.table(self.data, "rig", "rig")
        self.known(rig, {"name", "sensor_timeout_s", "control_rate_hz"}, "rig")
        name = self.string(rig, "name", "rig", self.path.stem)
        sensor_timeout = self.number(rig, "sensor_timeout_s", "rig", 0.2)
        if sensor_timeout <= 0:
            raise self.fail("rig.sensor_timeout_s", f"must be positive, got {sensor_timeout}")
        rate = self.number(rig, "control_rate_hz", "rig", math.nan)
        if not math.isnan(rate) and rate <= 0:
            raise self.fail("rig.control_rate_hz", f"must be positive, got {rate}")
        transport = self.transport()
        channels = self.channels(transport)
        pump = self.table(self.data, "pump", "pump")
        self.known(pump, {"coil"}, "pump")
        vent = self.table(self.data, "vent", "vent")
        self.known(vent, {"coil"}, "vent")
        watchdog = self.watchdog()
        status = self.status()
        trigger = self.trigger()
        camera = self.camera()
        sim = self.table(self.data, "sim", "sim")
        config = RigConfig(
            path=self.path,
            name=name,
            transport=transport,
            channels=channels,
            pump_coil=self.opt_integer(pump, "coil", "pump", 0, 65535),
            vent_coil=self.opt_integer(vent, "coil", "vent", 0, 65535),
            watchdog=watchdog,
            status=status,
            trigger=trigger,
            camera=camera,
            sensor_timeout_s=sensor_timeout,
            control_rate_hz=None if math.isnan(rate) else rate,
            sim=dict(sim),
            raw=self.data,
        )
        if transport.is_modbus:
            self.check_modbus(config)
        return config

    def transport(self) -> Transport:
        t = self.table(self.data, "transport", "transport", required=True)
        keys = {"kind", "host", "port", "device", "baud", "parity", "stopbits", "bytesize", "unit"}
        keys |= {"timeout_s", "retries", "backoff_initial_s", "backoff_max_s"}
        self.known(t, keys, "transport")
        if "kind" not in t:
            raise self.fail("transport.kind", f"missing; it is required ({', '.join(TRANSPORTS)})")
        kind = self.string(t, "kind", "transport", None, TRANSPORTS)
        tcp = kind in ("modbus-tcp", "modbus-rtu-tcp")
        if tcp:
            host = self.string(t, "host", "transport", None)
            port = self.integer(t, "port", "transport", None, 0, 65535)
            device = ""
        else:
            host, port = "", 0
            device = self.string(t, "device", "transport", None)
        timeout = self.number(t, "timeout_s", "transport", 0.05)
        if not 0 < timeout <= 10:
            raise self.fail("transport.timeout_s", f"must lie in (0, 10] s, got {timeout}")
        b0 = self.number(t, "backoff_initial_s", "transport", 0.05)
        b1 = self.number(t, "backoff_max_s", "transport", 2.0)
        if not 0 < b0 <= b1:
            raise self.fail(
                "transport.backoff_initial_s", f"need 0 < backoff_initial_s ({b0}) <= backoff_max_s ({b1})"
            )
        return Transport(
            kind=kind,
            host=host,
            port=port,
            device=device,
            baud=self.integer(t, "baud", "transport", 115200, 300, 4_000_000),
            parity=self.string(t, "parity", "transport", "N", PARITIES),
            stopbits=self.integer(t, "stopbits", "transport", 1, 1, 2),
            bytesize=self.integer(t, "bytesize", "transport", 8, 7, 8),
            unit=self.integer(t, "unit", "transport", 1, 0, 247),
            timeout_s=timeout,
            retries=self.integer(t, "retries", "transport", 2, 0, 10),
            backoff_initial_s=b0,
            backoff_max_s=b1,
        )

    def channels(self, transport: Transport) -> tuple[Channel, ...]:
        defaults = self.table(self.data, "defaults", "defaults")
        self.known(defaults, _CHANNEL_KEYS - {"setpoint_register", "pressure_register"}, "defaults")
        table = self.table(self.data, "channels", "channels", required=True)
        for name in table:
            if name not in CHANNELS:
                raise self.fail(f"channels.{name}", f"unknown channel (channels are {', '.join(CHANNELS)})")
        missing = [c for c in CHANNELS if c not in table]
        if missing:
            raise self.fail("channels", f"missing channel(s) {', '.join(missing)}; declare all nine")
        out = []
        for name in CHANNELS:
            where = f"channels.{name}"
            own = self.table(table, name, where)
            self.known(own, _CHANNEL_KEYS, where)
            merged = {**defaults, **own}

            def src(key: str, _own=own, _where=where) -> str:
                return _where if key in _own else "defaults"

            data_type = self.string(merged, "data_type", src("data_type"), "int16", tuple(DATA_TYPES))
            word_order = self.string(merged, "word_order", src("word_order"), "big", WORD_ORDERS)
            scale = self.number(merged, "scale", src("scale"), 0.1)
            if scale == 0:
                raise self.fail(f"{src('scale')}.scale", "must not be zero")
            offset = self.number(merged, "offset", src("offset"), 0.0)
            units = self.string(merged, "units", src("units"), "kPa")
            if units != "kPa":
                raise self.fail(f"{src('units')}.units", f"only 'kPa' is supported, got {units!r}")
            p_min = self.number(merged, "p_min_kpa", src("p_min_kpa"), None)
            p_max = self.number(merged, "p_max_kpa", src("p_max_kpa"), None)
            if not p_min < p_max:
                raise self.fail(
                    f"{where}", f"limits out of order: p_min_kpa {p_min} must be below p_max_kpa {p_max}"
                )
            slew = self.number(merged, "max_slew_kpa_s", src("max_slew_kpa_s"), None)
            if slew <= 0:
                raise self.fail(f"{src('max_slew_kpa_s')}.max_slew_kpa_s", f"must be positive, got {slew}")
            if transport.is_modbus:
                sp = self.integer(own, "setpoint_register", where, None, 0, 65535)
                pr = self.integer(own, "pressure_register", where, None, 0, 65535)
            else:
                sp = self.opt_integer(own, "setpoint_register", where, 0, 65535)
                pr = self.opt_integer(own, "pressure_register", where, 0, 65535)
            channel = Channel(name, sp, pr, data_type, word_order, scale, offset, units, p_min, p_max, slew)
            self.check_representable(channel, where)
            out.append(channel)
        return tuple(out)

    def check_representable(self, c: Channel, where: str) -> None:
        lo_raw, hi_raw = raw_range(c.data_type)
        ends = sorted((lo_raw * c.scale + c.offset, hi_raw * c.scale + c.offset))
        if c.p_min_kpa < ends[0] or c.p_max_kpa > ends[1]:
            raise self.fail(
                where,
                f"limits [{c.p_min_kpa}, {c.p_max_kpa}] kPa do not fit {c.data_type} with scale {c.scale} "
                f"and offset {c.offset} (representable {ends[0]:g}..{ends[1]:g} kPa)",
            )

    def watchdog(self) -> Watchdog:
        w = self.table(self.data, "watchdog", "watchdog")
        self.known(w, {"register", "timeout_ms", "clear_coil", "feed"}, "watchdog")
        return Watchdog(
            register=self.opt_integer(w, "register", "watchdog", 0, 65535),
            timeout_ms=self.integer(w, "timeout_ms", "watchdog", 500, 0, 65535),
            clear_coil=self.opt_integer(w, "clear_coil", "watchdog", 0, 65535),
            feed=self.string(w, "feed", "watchdog", "any-write", ("any-write", "register")),
        )

    def status(self) -> StatusBits:
        s = self.table(self.data, "status", "status")
        self.known(s, {"register", "watchdog_tripped_bit", "relief_open_bit", "pump_on_bit"}, "status")
        bits = StatusBits(
            register=self.opt_integer(s, "register", "status", 0, 65535),
            watchdog_tripped=self.integer(s, "watchdog_tripped_bit", "status", 0, 0, 15),
            relief_open=self.integer(s, "relief_open_bit", "status", 1, 0, 15),
            pump_on=self.integer(s, "pump_on_bit", "status", 2, 0, 15),
        )
        if len({bits.watchdog_tripped, bits.relief_open, bits.pump_on}) != 3:
            raise self.fail("status", "watchdog_tripped_bit, relief_open_bit and pump_on_bit must differ")
        return bits

    def trigger(self) -> Trigger | None:
        t = self.table(self.data, "trigger", "trigger")
        if not t:
            return None
        self.known(t, {"coil", "pulse_ms"}, "trigger")
        pulse = self.number(t, "pulse_ms", "trigger", 5.0)
        if not 0 < pulse <= 1000:
            raise self.fail("trigger.pulse_ms", f"must lie in (0, 1000] ms, got {pulse}")
        return Trigger(self.integer(t, "coil", "trigger", None, 0, 65535), pulse)

    def camera(self) -> Camera | None:
        c = self.table(self.data, "camera", "camera")
        if not c:
            return None
        self.known(c, {"source", "calib"}, "camera")
        source = self.string(c, "source", "camera", None)
        calib = None
        if "calib" in c:
            calib = Path(self.string(c, "calib", "camera", None))
            if not calib.is_absolute():
                # Relative to the working directory when it exists there (repository-relative examples),
                # otherwise relative to the rig file.
                calib = calib if calib.exists() else self.path.parent / calib
        return Camera(source, calib)

    # -- cross checks --------------------------------------------------------------------------------
    def check_modbus(self, config: RigConfig) -> None:
        """No two signals may share a register (or coil) within one table."""
        tables: dict[str, dict[int, str]] = {"holding": {}, "input": {}, "coil": {}}

        def claim(table: str, start: int | None, width: int, key: str) -> None:
            if start is None:
                return
            if start + width - 1 > 65535:
                raise self.fail(key, f"register {start} + {width} runs past 65535")
            for addr in range(start, start + width):
                other = tables[table].get(addr)
                if other is not None:
                    raise self.fail(key, f"overlapping registers: {table} {addr} is also used by {other}")
                tables[table][addr] = key

        for c in config.channels:
            claim("holding", c.setpoint_register, c.width, f"channels.{c.name}.setpoint_register")
            claim("input", c.pressure_register, c.width, f"channels.{c.name}.pressure_register")
        claim("holding", config.watchdog.register, 1, "watchdog.register")
        claim("input", config.status.register, 1, "status.register")
        claim("coil", config.pump_coil, 1, "pump.coil")
        claim("coil", config.vent_coil, 1, "vent.coil")
        claim("coil", config.watchdog.clear_coil, 1, "watchdog.clear_coil")
        if config.trigger is not None:
            claim("coil", config.trigger.coil, 1, "trigger.coil")

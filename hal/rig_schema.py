"""The checks of a rig.toml as pydantic models (its JSON Schema is ``softhand schema rig``).

Types, ranges and unknown keys are checked here; :mod:`hal.config` checks what spans keys (a channel's
limits against its encoding, registers that overlap) while it builds the :class:`~hal.config.RigConfig`.
"""

from __future__ import annotations

from typing import Annotated, Any, ClassVar, Literal

from pydantic import Field, create_model

from checked import Strict
from kinematics.names import CHANNELS

Register = Annotated[int, Field(ge=0, le=65535)]
Text = Annotated[str, Field(min_length=1)]
Positive = Annotated[float, Field(gt=0)]
DataType = Literal["int16", "uint16", "int32", "uint32", "float32"]


class RigTable(Strict):
    name: Text | None = None
    sensor_timeout_s: Positive = 0.2
    #: the control loop's own watchdog: no cycle for this long vents and latches FAULT (s)
    loop_watchdog_s: Annotated[float, Field(ge=0.02, le=10.0)] = 0.25
    #: the loop's process asks for SCHED_FIFO at this priority (1..98); 0 keeps normal scheduling
    loop_realtime_priority: Annotated[int, Field(ge=0, le=98)] = 40
    control_rate_hz: Positive | None = None
    #: a finger under angle control with no pose for this long holds its pressure (s)
    pose_hold_s: Annotated[float, Field(gt=0, le=60.0)] = 0.3
    #: ... and for this long: FAULT, vented (s); more than pose_hold_s
    pose_fault_s: Annotated[float, Field(gt=0, le=60.0)] = 1.5


class TransportTable(Strict):
    """``host``/``port`` for the TCP kinds, ``device`` for the serial ones (checked in hal.config)."""

    kind: Literal["modbus-tcp", "modbus-rtu", "modbus-rtu-tcp", "ascii-serial"]
    host: Text | None = None
    port: Register | None = None
    device: Text | None = None
    baud: Annotated[int, Field(ge=300, le=4_000_000)] = 115200
    parity: Literal["N", "E", "O"] = "N"
    stopbits: Annotated[int, Field(ge=1, le=2)] = 1
    bytesize: Annotated[int, Field(ge=7, le=8)] = 8
    unit: Annotated[int, Field(ge=0, le=247)] = 1
    timeout_s: Annotated[float, Field(gt=0, le=10)] = 0.05
    retries: Annotated[int, Field(ge=0, le=10)] = 2
    backoff_initial_s: Positive = 0.05
    backoff_max_s: Positive = 2.0


class DefaultsTable(Strict):
    """Every channel's encoding and limits unless its own table says otherwise."""

    data_type: DataType | None = None
    word_order: Literal["big", "little"] | None = None
    scale: float | None = None
    offset: float | None = None
    units: Literal["kPa"] | None = None
    p_min_kpa: float | None = None
    p_max_kpa: float | None = None
    max_slew_kpa_s: Positive | None = None


class ChannelTable(DefaultsTable):
    setpoint_register: Register | None = None
    pressure_register: Register | None = None


class _Channels(Strict):
    unknown: ClassVar[str] = "unknown channel"


#: ``[channels.F1]`` … ``[channels.P3]``: all nine are required.
ChannelsTable = create_model(
    "ChannelsTable", __base__=_Channels, **{c: (ChannelTable, ...) for c in CHANNELS}
)


class CoilTable(Strict):
    coil: Register | None = None


class WatchdogTable(Strict):
    register_: Register | None = Field(None, alias="register")  # `register` would shadow ABCMeta's
    timeout_ms: Register = 500
    clear_coil: Register | None = None
    feed: Literal["any-write", "register"] = "any-write"


class StatusTable(Strict):
    register_: Register | None = Field(None, alias="register")  # `register` would shadow ABCMeta's
    watchdog_tripped_bit: Annotated[int, Field(ge=0, le=15)] = 0
    relief_open_bit: Annotated[int, Field(ge=0, le=15)] = 1
    pump_on_bit: Annotated[int, Field(ge=0, le=15)] = 2


class TriggerTable(Strict):
    coil: Register
    pulse_ms: Annotated[float, Field(gt=0, le=1000)] = 5.0


class CameraTable(Strict):
    source: Text
    calib: Text | None = None


class RigFile(Strict):
    """A whole rig.toml."""

    rig: RigTable = RigTable()
    transport: TransportTable
    defaults: DefaultsTable = DefaultsTable()
    channels: ChannelsTable  # type: ignore[valid-type]
    pump: CoilTable = CoilTable()
    vent: CoilTable = CoilTable()
    watchdog: WatchdogTable = WatchdogTable()
    status: StatusTable = StatusTable()
    trigger: TriggerTable | None = None
    camera: CameraTable | None = None
    sim: dict[str, Any] = {}  # noqa: RUF012  # the simulator's plant parameters, checked by sim.plant

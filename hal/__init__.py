"""softhand's hardware abstraction layer.

The controller sees device roles (:mod:`hal.roles`); a rig file (:func:`load_rig`) says which transport
and registers provide them; :func:`open_rig` connects. ``docs/hal.md`` documents the API.

    rig = hal.open_rig(hal.load_rig("examples/rigs/sim.toml"))
    sample = rig.read_pressures()           # PressureSample(t_ns, kpa (9,))
    rig.write_setpoints(np.full(9, 20.0))   # kPa, CHANNELS order; feeds the device watchdog
    rig.close()                             # vents, disarms the watchdog, pump off, closes
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from hal.config import Channel, RigConfig, Transport, load_rig, parse_rig
from hal.errors import BadReply, DeviceException, HalError, LinkError, LinkLost, RigConfigError
from hal.roles import PressureSample, Rig, RigStatus

__all__ = [
    "BadReply",
    "Channel",
    "DeviceException",
    "HalError",
    "LinkError",
    "LinkLost",
    "PressureSample",
    "Rig",
    "RigConfig",
    "RigConfigError",
    "RigStatus",
    "Transport",
    "load_rig",
    "open_rig",
    "parse_rig",
    "with_transport",
]


def open_rig(config: RigConfig | str | Path, connect: bool = True) -> Rig:
    """A rig for ``config``'s transport, connected and its watchdog armed (unless ``connect=False``)."""
    if not isinstance(config, RigConfig):
        config = load_rig(config)
    if config.transport.is_modbus:
        from hal.modbus_rig import ModbusRig  # lazy: a rig loads only its own transport's library

        rig = ModbusRig(config)
    else:
        from hal.serial_board import BoardRig  # lazy: as above (pyserial only)

        rig = BoardRig(config)
    if connect:
        rig.connect()
    return rig


def with_transport(config: RigConfig, **changes: object) -> RigConfig:
    """``config`` with transport fields replaced (point a rig file at the port ``softhand sim`` printed)."""
    return replace(config, transport=replace(config.transport, **changes))

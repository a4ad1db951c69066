"""The HAL's last guard on setpoints: shape, finiteness and the rig's limits (the controller enforces
limits and slew first; this only refuses what must never reach a valve)."""

from __future__ import annotations

import numpy as np

from hal.config import RigConfig
from hal.errors import HalError
from kinematics.names import CHANNELS


def check_setpoints(config: RigConfig, kpa: np.ndarray) -> np.ndarray:
    """``kpa`` as a float array (9,) in CHANNELS order, or :class:`HalError` naming the channel."""
    values = np.asarray(kpa, dtype=float)
    lo, hi = config.limit_arrays
    if values.shape == lo.shape and bool(np.all((values >= lo) & (values <= hi))):
        return values  # the common case, checked at once (NaN fails both comparisons)
    if values.shape != (len(CHANNELS),):
        raise HalError(
            f"setpoints must have shape ({len(CHANNELS)},) in order {', '.join(CHANNELS)}, got {values.shape}"
        )
    for name, v, c in zip(CHANNELS, values, config.channels, strict=True):
        if not np.isfinite(v):
            raise HalError(f"setpoint {name} = {v} is not a finite number; nothing was written")
        if not c.p_min_kpa <= v <= c.p_max_kpa:
            raise HalError(
                f"setpoint {name} = {v:g} kPa is outside [{c.p_min_kpa:g}, {c.p_max_kpa:g}] kPa "
                f"({config.path} channels.{name}); nothing was written"
            )
    return values

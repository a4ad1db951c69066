"""Actuators' pressure → bending laws: the model (law), their identification and the actuators.toml file.

A channel's law maps the chamber's gauge pressure (kPa) to the static bending angle (degrees: θ for a
finger, the palm angle for P1–P3) on each of the two branches of its hysteresis loop, and back. The
angle controller uses the inverse as its feed-forward; ``softhand identify`` fits it from a sweep.
"""

from actuation.errors import ActuationError
from actuation.file import ChannelRecord, FitStats, load_actuators, read_actuators, write_actuators
from actuation.law import Branch, PressureAngleLaw, SaturatingBacklashLaw, nominal_laws

__all__ = [
    "ActuationError",
    "Branch",
    "ChannelRecord",
    "FitStats",
    "PressureAngleLaw",
    "SaturatingBacklashLaw",
    "load_actuators",
    "nominal_laws",
    "read_actuators",
    "write_actuators",
]

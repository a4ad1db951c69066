"""The checks of a trial.toml as pydantic models (its JSON Schema is ``softhand schema trial``).

The format is described in :mod:`controller.trial`; :mod:`controller.trial_file` validates a file with
:class:`TrialFile` and builds the :class:`~controller.trial.Trial` from it.
"""

from __future__ import annotations

import math
import re
from typing import Annotated, Any, ClassVar, Literal

from pydantic import AfterValidator, BeforeValidator, Field, ValidationInfo, create_model, model_validator

from checked import Strict
from controller.trial import condition_signals
from kinematics.names import CHANNELS, FINGERS

STEP_KINDS: tuple[str, ...] = ("set", "ramp", "angle", "hold", "wait", "mark", "repeat")
CONTROL_MODES: tuple[str, ...] = ("pass-through", "pid")
MAX_REPEAT = 10_000
MAX_DURATION_S = 24 * 3600.0
CONDITION = re.compile(r"^\s*([A-Za-z0-9_]+)\s*(>=|<=|>|<)\s*([-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)\s*$")


def _duration(v: float, info: ValidationInfo) -> float:
    if v < 0:
        raise ValueError(f"{info.field_name} = {v:g} s is negative; durations are >= 0")
    if v > MAX_DURATION_S:
        raise ValueError(f"{info.field_name} = {v:g} s is longer than a day; is the unit right?")
    return v


def _condition(text: str) -> str:
    m = CONDITION.match(text)
    if not m:
        raise ValueError(f'until = {text!r} is not "SIGNAL OP VALUE" with OP one of >=, <=, >, <')
    if m.group(1) not in condition_signals() or not math.isfinite(float(m.group(3))):
        raise ValueError(
            f"until: unknown signal {m.group(1)!r} (use {{C}}_pressure_kpa, {{F}}_theta_deg, "
            "{F}_phi_deg or {P}_phi_deg)"
        )
    return text


def _stage_name(v: Any) -> Any:
    if not isinstance(v, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", v):
        raise ValueError(f"name must be a stage name of letters, digits, _ . - (got {v!r})")
    return v


def _trial_name(v: str) -> str:
    if not v.strip():
        raise ValueError("[trial] name must be a non-empty string")
    return v.strip()


Duration = Annotated[float, AfterValidator(_duration)]
Mode = Literal["pass-through", "pid"]
Gain = Annotated[float, Field(ge=0)]


class _Pressures(Strict):
    unknown: ClassVar[str] = "unknown channel"

    @model_validator(mode="after")
    def _not_empty(self) -> _Pressures:
        if not self.model_fields_set:
            raise ValueError("pressures_kpa must be a non-empty table of channel = kPa")
        return self


#: ``pressures_kpa = { F1 = 110, ... }``: kPa per channel, any subset of CHANNELS.
Pressures = create_model("Pressures", __base__=_Pressures, **{c: (float | None, None) for c in CHANNELS})


class _Angles(Strict):
    unknown: ClassVar[str] = "unknown finger (angle steps command F1..F6)"

    @model_validator(mode="after")
    def _not_empty(self) -> _Angles:
        if not self.model_fields_set:
            raise ValueError("angles_deg must be a non-empty table of finger = degrees")
        for name in self.model_fields_set:
            v = getattr(self, name)
            if v is not None and not math.isfinite(v):
                raise ValueError(f"angles_deg.{name} = {v} is not a finite angle in degrees")
        return self


#: ``angles_deg = { F2 = 40, ... }``: the bending angle θ (degrees) per finger, any subset of FINGERS.
Angles = create_model("Angles", __base__=_Angles, **{f: (float | None, None) for f in FINGERS})


class _Step(Strict):
    description: str = ""


class SetStep(_Step):
    kind: Literal["set"]
    pressures_kpa: Pressures  # type: ignore[valid-type]
    ramp_s: Duration = 0.0


class RampStep(_Step):
    kind: Literal["ramp"]
    pressures_kpa: Pressures  # type: ignore[valid-type]
    duration_s: Duration


class AngleStep(_Step):
    """Fingers to angles, at once or over ``ramp_s`` (``duration_s`` is the same, as in a ramp step)."""

    kind: Literal["angle"]
    angles_deg: Angles  # type: ignore[valid-type]
    ramp_s: Duration | None = None
    duration_s: Duration | None = None

    @model_validator(mode="after")
    def _one_time(self) -> AngleStep:
        if self.ramp_s is not None and self.duration_s is not None:
            raise ValueError("give ramp_s or duration_s (the same thing for an angle step), not both")
        return self

    @property
    def seconds(self) -> float:
        return self.ramp_s if self.ramp_s is not None else (self.duration_s or 0.0)


class HoldStep(_Step):
    kind: Literal["hold"]
    duration_s: Duration


class WaitStep(_Step):
    kind: Literal["wait"]
    until: Annotated[str, AfterValidator(_condition)]
    timeout_s: Annotated[Duration, Field(gt=0)]
    on_timeout: Literal["fault", "continue"] = "fault"


class MarkStep(_Step):
    kind: Literal["mark"]
    name: Annotated[str, BeforeValidator(_stage_name)]


class RepeatStep(_Step):
    kind: Literal["repeat"]
    count: Annotated[int, Field(ge=1, le=MAX_REPEAT)]
    steps: Annotated[list[AnyStep], Field(min_length=1)]


AnyStep = Annotated[
    SetStep | RampStep | AngleStep | HoldStep | WaitStep | MarkStep | RepeatStep, Field(discriminator="kind")
]
RepeatStep.model_rebuild()


class TrialMeta(Strict):
    name: Annotated[str, AfterValidator(_trial_name)]
    operator: str = ""
    object: str = ""
    notes: str = ""
    rate_hz: Annotated[float, Field(ge=1, le=2000)] | None = None


class Gains(Strict):
    kp: Gain | None = None
    ki: Gain | None = None
    kd: Gain | None = None
    output_min_kpa: float | None = None
    output_max_kpa: float | None = None


class ChannelGains(Gains):
    mode: Mode | None = None


class _Channels(Strict):
    unknown: ClassVar[str] = "unknown channel"


Channels = create_model("Channels", __base__=_Channels, **{c: (ChannelGains | None, None) for c in CHANNELS})


class Control(Strict):
    mode: Mode = "pass-through"
    pid: Gains = Gains()
    channels: Channels = Channels()  # type: ignore[valid-type]


class TrialFile(Strict):
    """A whole trial.toml."""

    trial: TrialMeta
    control: Control = Control()
    steps: Annotated[list[AnyStep], Field(min_length=1)]

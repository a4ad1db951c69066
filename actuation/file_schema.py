"""The checks of an ``actuators.toml`` as pydantic models (its JSON Schema is ``softhand schema actuators``).

One table per identified channel, ``[channels.F2]``: the law's parameters (the model is named, so a later
model can sit beside this one), the pressure and angle ranges it was identified over, the quality of the
fit and where it came from. :mod:`actuation.file` builds the laws from :class:`ActuatorsFile`.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Iterator
from typing import Annotated, ClassVar, Literal

from pydantic import AfterValidator, Field

from checked import Strict
from checked.lines import Path

FORMAT = 1
Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
Pair = Annotated[list[Annotated[float, Field(ge=-1e4, le=1e4)]], Field(min_length=2, max_length=2)]


def _iso_date(v: str) -> str:
    try:
        dt.datetime.fromisoformat(v)
    except ValueError:
        raise ValueError(
            f"date must be an ISO 8601 date and time (2026-12-17T11:30:00+00:00), got {v!r}"
        ) from None
    return v


class ChannelLaw(Strict):
    """One channel's identified law: θ = f(p) ∓ h (loading −, unloading +), f(p) = A·tanh(k·p/p_ref)/tanh(k)
    with A, p_ref of the inward side for p ≥ 0 and of the outward side below; degrees, kPa, seconds."""

    model: Literal["saturating-backlash"] = "saturating-backlash"
    gain_pos_deg: Positive
    ref_pos_kpa: Positive
    gain_neg_deg: NonNegative
    ref_neg_kpa: Positive
    curvature: Positive = 1.5
    hysteresis_deg: Annotated[float, Field(ge=0, le=90)]
    lag_s: Annotated[float, Field(ge=0, le=10)]
    range_kpa: Pair
    range_deg: Pair
    residual_rms_deg: NonNegative
    samples: Annotated[int, Field(ge=0)] = 0
    camera_delay_s: Annotated[float, Field(ge=0, le=10)] = 0.0
    outliers: Annotated[int, Field(ge=0)] = 0
    date: Annotated[str, AfterValidator(_iso_date)]
    run: str


class ChannelsTable(Strict):
    unknown: ClassVar[str] = "unknown channel"
    F1: ChannelLaw | None = None
    F2: ChannelLaw | None = None
    F3: ChannelLaw | None = None
    F4: ChannelLaw | None = None
    F5: ChannelLaw | None = None
    F6: ChannelLaw | None = None
    P1: ChannelLaw | None = None
    P2: ChannelLaw | None = None
    P3: ChannelLaw | None = None


class ActuatorsFile(Strict):
    """``format`` (1) and the ``[channels.NAME]`` tables, NAME one of F1..F6, P1..P3."""

    format: Literal[1] = FORMAT
    channels: ChannelsTable


def cross(f: ActuatorsFile) -> Iterator[tuple[Path, str]]:
    """The checks between keys: ranges in order, at least one channel."""
    present = {n: c for n, c in f.channels if c is not None}
    if not present:
        yield (
            ("channels",),
            "no channel; give at least one [channels.NAME] table (NAME one of F1..F6, P1..P3)",
        )
    for name, c in present.items():
        for key in ("range_kpa", "range_deg"):
            lo, hi = getattr(c, key)
            if not lo < hi:
                yield ("channels", name, key), f"{key} = [{lo}, {hi}] must be [low, high] with low < high"

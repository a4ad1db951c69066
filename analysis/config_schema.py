"""The checks of an analysis config as pydantic models (its JSON Schema is ``softhand schema analysis``).

:mod:`analysis.config` builds its dataclasses from :class:`AnalysisFile`; the defaults here are theirs.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated, ClassVar, Literal

from pydantic import AfterValidator, Field, model_validator

from checked import Strict, list_default
from checked.lines import Path

Finger = Literal["F1", "F2", "F3", "F4", "F5", "F6"]
Group = Literal["front", "reverse"]
NonNegative = Annotated[float, Field(ge=0)]


def _odd(v: int) -> int:
    if v < 1 or v % 2 == 0:
        raise ValueError(f"window_frames must be a positive odd number, got {v}")
    return v


class SmoothingTable(Strict):
    window_frames: Annotated[int, AfterValidator(_odd)] = 11
    polyorder: Annotated[int, Field(ge=0)] = 1
    bridge_max_frames: Annotated[int, Field(ge=0)] = 2

    @model_validator(mode="after")
    def _order_below_window(self) -> SmoothingTable:
        if self.polyorder >= self.window_frames:
            raise ValueError(
                f"polyorder must be ≥ 0 and below window_frames ({self.window_frames}), got {self.polyorder}"
            )
        return self


class PressureAngleTable(Strict):
    degree: Annotated[int, Field(ge=0, le=5)] = 2
    min_rate_kpa_s: NonNegative = 1.0
    max_lag_s: NonNegative = 2.0
    min_points: Annotated[int, Field(ge=1)] = 8


class HumanTable(Strict):
    units: Literal["mm", "m"] = "mm"
    fps: Annotated[float, Field(gt=0)] = 30.0
    include_base_joint: bool = False


class CorrelationTable(Strict):
    points: Annotated[int, Field(ge=10)] = 200
    window_fraction: Annotated[float, Field(gt=0, le=1)] = 0.2


class DeflectionTable(Strict):
    # below 90°: a finger bent 90° is a grasp's satisfactory bending, so a threshold there would leave out φ
    # of nearly every pose a trial reaches
    min_theta_deg: Annotated[float, Field(ge=0, lt=90)] = 10.0


class StagesTable(Strict):
    bidirectional: list[str] = list_default("bidirectional", "release")
    initial: str = "rest"


class _Index(Strict):
    name: str | None = None
    group: Group

    @model_validator(mode="after")
    def _range(self) -> _Index:
        worst, best = self.ends()
        if worst == best:
            raise ValueError(f"worst and best are equal ({worst}); a zero range has no coefficient")
        return self

    def ends(self) -> tuple[float, float]:
        raise NotImplementedError


class BendingIndex(_Index):
    """θ of ``finger``, deg."""

    kind: Literal["bending"]
    finger: Finger
    worst_deg: float
    best_deg: float

    def ends(self) -> tuple[float, float]:
        return self.worst_deg, self.best_deg


class DistanceIndex(_Index):
    """Between the tips of the two ``fingers``, mm."""

    kind: Literal["distance"]
    fingers: Annotated[list[Finger], Field(min_length=2, max_length=2)]
    worst_mm: float
    best_mm: float

    def ends(self) -> tuple[float, float]:
        return self.worst_mm, self.best_mm


Index = Annotated[BendingIndex | DistanceIndex, Field(discriminator="kind")]


class EfficacyTable(Strict):
    index: Annotated[list[Index], Field(min_length=1)]


class AnalysisFile(Strict):
    """A whole analysis config; every section optional."""

    unknown: ClassVar[str] = "unknown section"
    smoothing: SmoothingTable = SmoothingTable()
    pressure_angle: PressureAngleTable = PressureAngleTable()
    human: HumanTable = HumanTable()
    correlation: CorrelationTable = CorrelationTable()
    deflection: DeflectionTable = DeflectionTable()
    stages: StagesTable = StagesTable()
    efficacy: EfficacyTable | None = None


def index_name(index: BendingIndex | DistanceIndex) -> str:
    if index.name:
        return index.name
    return (
        f"{index.finger}_bending"
        if isinstance(index, BendingIndex)
        else "_".join(index.fingers) + "_distance"
    )


def cross(config: AnalysisFile) -> Iterator[tuple[Path, str]]:
    """Index names unique."""
    if config.efficacy is not None:
        names = [index_name(i) for i in config.efficacy.index]
        for n, name in enumerate(names):
            if name in names[:n]:
                yield ("efficacy", "index", n), f"[[efficacy.index]] names must be unique, got {names}"

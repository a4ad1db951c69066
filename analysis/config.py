"""The analysis config: smoothing, pressure–angle fits, human data, correlation, stages, efficacy indexes.

Loaded from TOML (``examples/analysis/default.toml`` spells out every default). Defaults follow the paper:
Savitzky–Golay of polynomial order 1; the evaluation indexes are the fingers' bending angles and the
thumb-to-fingertip distances. The paper gives no numeric satisfactory / impermissible values; the defaults
here suit the default hand geometry (:mod:`kinematics.geometry`): the impermissible distances are those of
the open hand, the satisfactory ones those of a grasp on a ~50 mm object.

Index groups follow the bidirectional grasp: ``front`` indexes serve the grasp on the main-thumb (F5, +x)
side; ``reverse`` indexes serve the second grasp on the vice-thumb (F6) side, where the ring and little
fingers bend outward (θ < 0, suction).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from analysis.config_schema import AnalysisFile, BendingIndex, DistanceIndex, cross, index_name
from analysis.deflection import PHI_MIN_THETA_DEG
from analysis.errors import AnalysisError
from checked import FileProblems, parse_toml, read_text, validate


@dataclass(frozen=True)
class SmoothingConfig:
    """Savitzky–Golay per finger. ``window_frames`` odd; gaps of ≤ ``bridge_max_frames`` failed frames are
    bridged linearly *for the filter only* (the bridged frames stay marked); longer holes split the series."""

    window_frames: int = 11
    polyorder: int = 1
    bridge_max_frames: int = 2


@dataclass(frozen=True)
class PressureAngleConfig:
    """Per-channel pressure → angle fits: a polynomial of ``degree`` per branch (loading: pressure rising,
    unloading: falling); samples whose pressure changes slower than ``min_rate_kpa_s`` belong to neither
    branch. The command → bending lag is searched within ±``max_lag_s``."""

    degree: int = 2
    min_rate_kpa_s: float = 1.0
    max_lag_s: float = 2.0
    min_points: int = 8


@dataclass(frozen=True)
class HumanConfig:
    """Human keypoint files: ``units`` of the coordinates (mm or m), ``fps`` for files without a time column,
    and whether a finger's bending also counts the joint at its base (wrist → base → next point). The paper
    uses the four-point chain alone (``include_base_joint = false``)."""

    units: str = "mm"
    fps: float = 30.0
    include_base_joint: bool = False


@dataclass(frozen=True)
class CorrelationConfig:
    """Both time axes are mapped to a normalised axis (stage by stage where both have the stage marks) and
    resampled on ``points`` samples; the sliding window covers ``window_fraction`` of them."""

    points: int = 200
    window_fraction: float = 0.2


@dataclass(frozen=True)
class DeflectionConfig:
    """Where a finger's deflection φ counts: only where it bends at least ``min_theta_deg`` (|θ|, degrees),
    as φ, the direction of bending, is undefined at θ = 0 (:mod:`analysis.deflection`). Below it φ is left
    out of the plots, the statistics and the smoothing; the demo's deflection error uses it too."""

    min_theta_deg: float = PHI_MIN_THETA_DEG


@dataclass(frozen=True)
class StagesConfig:
    """Stages named by the trial's marks. ``bidirectional`` lists the stages in bidirectional status
    (s = 1 in the grasp coefficients); every other stage is single-direction status (s = 0). The release
    starts from the bidirectional pose, so it is in bidirectional status by default; in a trial without a
    reverse grasp the reverse indexes sit at their impermissible values (q = 1) and s changes nothing.
    The stage before the first mark is called ``initial``."""

    bidirectional: tuple[str, ...] = ("bidirectional", "release")
    initial: str = "rest"


@dataclass(frozen=True)
class IndexSpec:
    """One evaluation index. ``kind`` ``bending`` (θ of ``fingers[0]``, deg) or ``distance`` (between the tips
    of ``fingers[0]`` and ``fingers[1]``, mm); ``group`` ``front`` or ``reverse``; ``worst`` the impermissible
    and ``best`` the satisfactory value, in deg or mm."""

    name: str
    kind: str
    fingers: tuple[str, ...]
    group: str
    worst: float
    best: float

    @property
    def unit(self) -> str:
        return "deg" if self.kind == "bending" else "mm"


def _bend(finger: str, group: str, worst: float, best: float) -> IndexSpec:
    return IndexSpec(f"{finger}_bending", "bending", (finger,), group, worst, best)


def _dist(a: str, b: str, group: str, worst: float, best: float) -> IndexSpec:
    return IndexSpec(f"{a}_{b}_distance", "distance", (a, b), group, worst, best)


def default_indexes() -> tuple[IndexSpec, ...]:
    return (
        _bend("F1", "front", 0.0, 90.0),
        _bend("F2", "front", 0.0, 90.0),
        _bend("F5", "front", 0.0, 80.0),
        _dist("F5", "F1", "front", 100.0, 55.0),
        _dist("F5", "F2", "front", 112.0, 60.0),
        _bend("F3", "reverse", 0.0, -60.0),
        _bend("F4", "reverse", 0.0, -60.0),
        _bend("F6", "reverse", 0.0, 80.0),
        _dist("F6", "F3", "reverse", 104.0, 75.0),
        _dist("F6", "F4", "reverse", 86.0, 65.0),
    )


@dataclass(frozen=True)
class EfficacyConfig:
    indexes: tuple[IndexSpec, ...] = field(default_factory=default_indexes)

    def group(self, name: str) -> tuple[IndexSpec, ...]:
        return tuple(i for i in self.indexes if i.group == name)


@dataclass(frozen=True)
class AnalysisConfig:
    """The whole config; built checked by :func:`config_from_dict` (its defaults are valid)."""

    smoothing: SmoothingConfig = field(default_factory=SmoothingConfig)
    pressure_angle: PressureAngleConfig = field(default_factory=PressureAngleConfig)
    human: HumanConfig = field(default_factory=HumanConfig)
    correlation: CorrelationConfig = field(default_factory=CorrelationConfig)
    deflection: DeflectionConfig = field(default_factory=DeflectionConfig)
    stages: StagesConfig = field(default_factory=StagesConfig)
    efficacy: EfficacyConfig = field(default_factory=EfficacyConfig)


def config_from_dict(
    data: dict[str, Any], where: str = "analysis config", text: str | None = None
) -> AnalysisConfig:
    """An :class:`AnalysisConfig` from a parsed TOML table (parsed from ``text`` when given, so errors name
    lines); unknown keys and bad values raise :class:`AnalysisError`, naming every one."""
    try:
        f = validate(AnalysisFile, data, where, text, cross=cross)
    except FileProblems as exc:
        raise AnalysisError(str(exc)) from None
    efficacy = EfficacyConfig()
    if f.efficacy is not None:
        efficacy = EfficacyConfig(tuple(_index(i) for i in f.efficacy.index))
    return AnalysisConfig(
        smoothing=SmoothingConfig(**f.smoothing.model_dump()),
        pressure_angle=PressureAngleConfig(**f.pressure_angle.model_dump()),
        human=HumanConfig(**f.human.model_dump()),
        correlation=CorrelationConfig(**f.correlation.model_dump()),
        deflection=DeflectionConfig(**f.deflection.model_dump()),
        stages=StagesConfig(tuple(f.stages.bidirectional), f.stages.initial),
        efficacy=efficacy,
    )


def _index(i: BendingIndex | DistanceIndex) -> IndexSpec:
    if isinstance(i, BendingIndex):
        return IndexSpec(index_name(i), "bending", (i.finger,), i.group, i.worst_deg, i.best_deg)
    return IndexSpec(index_name(i), "distance", tuple(i.fingers), i.group, i.worst_mm, i.best_mm)


def load_config(path: str | Path | None) -> AnalysisConfig:
    """The analysis config in ``path`` (TOML, read through the guarded path), or the defaults when ``path``
    is None."""
    if path is None:
        return AnalysisConfig()
    path = Path(path)
    try:
        text = read_text(path, "analysis config (TOML)")
        data = parse_toml(text, str(path))
    except FileNotFoundError:
        raise AnalysisError(f"analysis config {path} does not exist; pass an existing TOML file") from None
    except OSError as exc:
        raise AnalysisError(f"analysis config {path}: cannot read it ({exc.strerror})") from None
    except FileProblems as exc:
        raise AnalysisError(str(exc)) from None
    return config_from_dict(data, str(path), text)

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

import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from analysis.errors import AnalysisError
from kinematics.names import FINGERS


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
    smoothing: SmoothingConfig = field(default_factory=SmoothingConfig)
    pressure_angle: PressureAngleConfig = field(default_factory=PressureAngleConfig)
    human: HumanConfig = field(default_factory=HumanConfig)
    correlation: CorrelationConfig = field(default_factory=CorrelationConfig)
    stages: StagesConfig = field(default_factory=StagesConfig)
    efficacy: EfficacyConfig = field(default_factory=EfficacyConfig)

    def __post_init__(self) -> None:
        s = self.smoothing
        if s.window_frames < 1 or s.window_frames % 2 == 0:
            raise AnalysisError(
                f"[smoothing] window_frames must be a positive odd number, got {s.window_frames}"
            )
        if not 0 <= s.polyorder < s.window_frames:
            raise AnalysisError(
                f"[smoothing] polyorder must be ≥ 0 and below window_frames ({s.window_frames}), got "
                f"{s.polyorder}"
            )
        if s.bridge_max_frames < 0:
            raise AnalysisError(f"[smoothing] bridge_max_frames must be ≥ 0, got {s.bridge_max_frames}")
        p = self.pressure_angle
        if not 0 <= p.degree <= 5:
            raise AnalysisError(f"[pressure_angle] degree must be 0..5, got {p.degree}")
        if p.max_lag_s < 0 or p.min_rate_kpa_s < 0:
            raise AnalysisError("[pressure_angle] max_lag_s and min_rate_kpa_s must be ≥ 0")
        if self.human.units not in ("mm", "m"):
            raise AnalysisError(f'[human] units must be "mm" or "m", got {self.human.units!r}')
        if not self.human.fps > 0:
            raise AnalysisError(f"[human] fps must be positive, got {self.human.fps}")
        c = self.correlation
        if c.points < 10:
            raise AnalysisError(f"[correlation] points must be ≥ 10, got {c.points}")
        if not 0 < c.window_fraction <= 1:
            raise AnalysisError(f"[correlation] window_fraction must be in (0, 1], got {c.window_fraction}")
        names = [i.name for i in self.efficacy.indexes]
        if len(set(names)) != len(names):
            raise AnalysisError(f"[[efficacy.index]] names must be unique, got {names}")
        if not self.efficacy.indexes:
            raise AnalysisError("[[efficacy.index]]: at least one index is needed")
        for i in self.efficacy.indexes:
            where = f"[[efficacy.index]] {i.name!r}"
            if i.kind not in ("bending", "distance"):
                raise AnalysisError(f'{where}: kind must be "bending" or "distance", got {i.kind!r}')
            if i.group not in ("front", "reverse"):
                raise AnalysisError(f'{where}: group must be "front" or "reverse", got {i.group!r}')
            need = 1 if i.kind == "bending" else 2
            if len(i.fingers) != need or any(f not in FINGERS for f in i.fingers):
                raise AnalysisError(
                    f"{where}: needs {need} finger(s) out of {', '.join(FINGERS)}, got {i.fingers}"
                )
            if i.worst == i.best:
                raise AnalysisError(
                    f"{where}: worst and best are equal ({i.worst}); a zero range has no coefficient"
                )


_SECTIONS: dict[str, type] = {
    "smoothing": SmoothingConfig,
    "pressure_angle": PressureAngleConfig,
    "human": HumanConfig,
    "correlation": CorrelationConfig,
    "stages": StagesConfig,
}


def _section(cls: type, table: Any, where: str) -> Any:
    if not isinstance(table, dict):
        raise AnalysisError(f"{where}: expected a table")
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise AnalysisError(f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(known)}")
    values: dict[str, Any] = {}
    default = cls()
    for key, value in table.items():
        want = type(getattr(default, key))
        if want is tuple:
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                raise AnalysisError(f"{where}.{key}: expected a list of names, got {value!r}")
            value = tuple(value)
        elif want is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        elif not isinstance(value, want) or (want is int and isinstance(value, bool)):
            raise AnalysisError(f"{where}.{key}: expected {want.__name__}, got {value!r}")
        values[key] = value
    return cls(**values)


def _index(table: Any, n: int, where: str) -> IndexSpec:
    where = f"{where}: [[efficacy.index]] #{n + 1}"
    if not isinstance(table, dict):
        raise AnalysisError(f"{where}: expected a table")
    kind = table.get("kind")
    unit = {"bending": "deg", "distance": "mm"}.get(kind)  # type: ignore[arg-type]
    if unit is None:
        raise AnalysisError(f'{where}: kind must be "bending" or "distance", got {kind!r}')
    finger_key = "finger" if kind == "bending" else "fingers"
    allowed = {"name", "kind", "group", finger_key, f"worst_{unit}", f"best_{unit}"}
    unknown = sorted(set(table) - allowed)
    missing = sorted(allowed - set(table) - {"name"})
    if unknown or missing:
        problems = []
        if unknown:
            problems.append("unknown key(s) " + ", ".join(unknown))
        if missing:
            problems.append("missing key(s) " + ", ".join(missing))
        raise AnalysisError(
            f"{where}: {'; '.join(problems)} (a {kind} index has {', '.join(sorted(allowed))})"
        )
    fingers = table[finger_key]
    fingers = (fingers,) if isinstance(fingers, str) else tuple(fingers)
    try:
        worst = float(table[f"worst_{unit}"])
        best = float(table[f"best_{unit}"])
    except (TypeError, ValueError) as exc:
        raise AnalysisError(f"{where}: worst_{unit} and best_{unit} must be numbers") from exc
    name = table.get("name") or (
        f"{fingers[0]}_bending" if kind == "bending" else "_".join(fingers) + "_distance"
    )
    return IndexSpec(str(name), kind, fingers, str(table["group"]), worst, best)


def config_from_dict(data: dict[str, Any], where: str = "analysis config") -> AnalysisConfig:
    """An :class:`AnalysisConfig` from a parsed TOML table; unknown keys and bad values raise, naming them."""
    unknown = sorted(set(data) - set(_SECTIONS) - {"efficacy"})
    if unknown:
        raise AnalysisError(
            f"{where}: unknown section(s) {', '.join(unknown)}; known: {', '.join([*_SECTIONS, 'efficacy'])}"
        )
    kwargs: dict[str, Any] = {
        k: _section(cls, data[k], f"{where}: [{k}]") for k, cls in _SECTIONS.items() if k in data
    }
    if "efficacy" in data:
        eff = data["efficacy"]
        if not isinstance(eff, dict) or set(eff) - {"index"}:
            raise AnalysisError(f"{where}: [efficacy] holds only [[efficacy.index]] tables")
        kwargs["efficacy"] = EfficacyConfig(
            tuple(_index(t, n, where) for n, t in enumerate(eff.get("index", [])))
        )
    try:
        return AnalysisConfig(**kwargs)
    except AnalysisError as exc:
        raise AnalysisError(f"{where}: {exc}") from None


def load_config(path: str | Path | None) -> AnalysisConfig:
    """The analysis config in ``path`` (TOML), or the defaults when ``path`` is None."""
    if path is None:
        return AnalysisConfig()
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise AnalysisError(f"analysis config {path} does not exist; pass an existing TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise AnalysisError(f"analysis config {path}: not valid TOML: {exc}") from None
    return config_from_dict(data, str(path))

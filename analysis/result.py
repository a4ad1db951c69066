"""What one analysis of a run holds: the smoothed angles, loops, contributions, correlation and efficacy that
the report, the plots and analysis.rrd show (:func:`analysis.pipeline.compute` fills it).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from analysis.actuator_fit import LawFits
from analysis.config import AnalysisConfig
from analysis.correlation import Alignment, Correlation
from analysis.human import HumanSequence
from analysis.indexes import GraspEfficacy
from analysis.pressure_angle import ChannelLoop
from analysis.runfolder import RunData, Stage
from analysis.smoothing import Smoothed


@dataclass
class HumanAnalysis:
    seq: HumanSequence
    bending: dict[str, Smoothed]
    alignment: Alignment
    labels: np.ndarray  # (M,) robot stage of each human frame, via the alignment
    shares: dict[str, float]
    shares_by_stage: dict[str, dict[str, float]]
    tau: np.ndarray  # (P,) the common normalised axis
    robot_resampled: dict[str, np.ndarray]  # F1..F6 → (P,)
    human_resampled: dict[str, np.ndarray]  # thumb..little → (P,)
    matrix: dict[str, dict[str, Correlation]]  # robot finger → human finger → r
    sliding_tau: np.ndarray
    sliding: dict[str, np.ndarray]  # matched robot finger → (S,) r
    efficacy: GraspEfficacy | None
    robot_common: GraspEfficacy | None  # the soft hand on the same indexes, s = 0, for the comparison
    efficacy_by_kind: dict[str, GraspEfficacy]  # "bending" / "distance" indexes alone (the paper's Fig. a, b)
    dropped_indexes: list[str]


@dataclass
class AnalysisResult:
    """Everything the report shows; ``out_dir`` holds the report, ``metrics`` is what metrics.json holds."""

    run: RunData
    config: AnalysisConfig
    out_dir: Path
    stages: list[Stage]
    labels: np.ndarray
    s: np.ndarray
    smoothed: dict[str, Smoothed]  # F1..F6 theta, P1..P3 phi
    smoothed_phi: dict[str, Smoothed]  # F1..F6 phi, of phi_defined
    phi_defined: dict[
        str, np.ndarray
    ]  # F1..F6 (N,) phi, deg, NaN where |theta| < config.deflection.min_theta_deg
    loops: dict[str, ChannelLoop]
    shares: dict[str, float]
    shares_matched: dict[str, float]
    shares_by_stage: dict[str, dict[str, float]]
    shares_matched_by_stage: dict[str, dict[str, float]]
    efficacy: GraspEfficacy
    efficacy_by_kind: dict[str, GraspEfficacy]  # "bending" / "distance" indexes alone (the paper's Fig. a, b)
    indexes_without_value: list[str]
    human: HumanAnalysis | None
    law_fits: LawFits | None = None  # the identified pressure → angle law per channel (analysis.actuator_fit)
    rerun_text: str = ""
    recording_id: str | None = None  # the id analysis.rrd was written under (None without rerun)
    metrics: dict[str, Any] = field(default_factory=dict)
    files: dict[str, Path] = field(default_factory=dict)

    @property
    def report_md(self) -> Path:
        return self.out_dir / "report.md"

    @property
    def report_html(self) -> Path:
        return self.out_dir / "report.html"

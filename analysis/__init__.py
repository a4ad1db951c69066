"""softhand: analysis — the paper's biomimetic evaluation of a recorded run.

Entry points (imported lazily, so ``import analysis`` stays cheap for the controller):

* :func:`analysis.pipeline.analyze_run` — analyse a run folder and write the report;
* :func:`analysis.human.generate_human_for_run`, :func:`analysis.human.generate_human_grasp`,
  :func:`analysis.human.save_human`,
  :func:`analysis.human.load_human` — human-hand keypoint sequences;
* :mod:`analysis.efficacy` — the efficacy coefficients (paper Eqs. 3–7).

Units: unlike the rest of the project this package keeps angles in degrees (positions in mm, pressures in
kPa), the units of the run tables and the report, because the paper's efficacy weights (Eq. 5) add up the
ranges of bending angles and fingertip distances: in radians the distances would outweigh the angles
some thirty times over.
"""

from __future__ import annotations

from typing import Any

_EXPORTS = {
    "analyze_run": "analysis.pipeline",
    "AnalysisResult": "analysis.pipeline",
    "generate_human_grasp": "analysis.human",
    "generate_human_for_run": "analysis.human",
    "save_human": "analysis.human",
    "load_human": "analysis.human",
    "HumanSequence": "analysis.human",
    "AnalysisError": "analysis.errors",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'analysis' has no attribute {name!r}")

"""What metrics.json holds: the analysis's figures as plain JSON (NaN and inf as ``null``, numpy as Python).

Angles in degrees, times in seconds, pressures in kPa, as in the run tables (see :mod:`analysis`).
"""

from __future__ import annotations

import math
from dataclasses import asdict
from typing import Any

import numpy as np

from analysis.human import HUMAN_FINGERS, ROBOT_TO_HUMAN
from analysis.indexes import GraspEfficacy
from analysis.pressure_angle import BranchFit, ChannelLoop
from analysis.result import AnalysisResult, HumanAnalysis
from analysis.runfolder import DROPPED_PREFIX, MISSING_ROW
from kinematics.names import CHANNELS, FINGERS


def _num(v: Any, digits: int = 4) -> float | None:
    """``v`` rounded to ``digits``, or None where it is not finite."""
    v = float(v)
    return round(v, digits) if math.isfinite(v) else None


def _clean(obj: Any) -> Any:
    """JSON-ready copy: NaN/inf → None, numpy → Python, tuples → lists."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [_clean(v) for v in obj.tolist()]
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return _num(obj, 6)
    return obj


def _series_stats(values: np.ndarray) -> dict[str, Any]:
    """Mean, max and last value of a (N,) series over its finite frames, and how many those are."""
    ok = np.isfinite(values)
    if not ok.any():
        return {"mean": None, "max": None, "final": None, "frames_with_value": 0}
    return {
        "mean": float(np.mean(values[ok])),
        "max": float(np.max(values[ok])),
        "final": float(values[ok][-1]),
        "frames_with_value": int(ok.sum()),
    }


def _efficacy_metrics(eff: GraspEfficacy) -> dict[str, Any]:
    return {
        "Q_S": _series_stats(eff.Q_S),
        "Q_B": _series_stats(eff.Q_B),
        "Q": _series_stats(eff.Q),
        "Q_total_eq4": _series_stats(eff.Q_total),
        "frames_without_Q": eff.missing,
        "weights": dict(zip(eff.names, eff.w.tolist(), strict=True)),
    }


def _fit(fit: BranchFit | None) -> dict[str, Any] | None:
    if fit is None:
        return None
    return {
        "coefficients_highest_power_first": fit.coefficients.tolist(),
        "r2": fit.r2,
        "points": fit.n_points,
        "pressure_range_kpa": list(fit.pressure_range_kpa),
    }


def frame_outcomes(ok: np.ndarray, failure: list[str]) -> dict[str, int]:
    """How many frames were ``dropped`` (frames.csv's failure ``dropped: ...``: never reconstructed),
    ``failed`` (reconstructed, no pose) and ``missing`` (no row in the table: ``missing row``)."""
    out = {"dropped": 0, "failed": 0, "missing": 0}
    for good, why in zip(ok, failure, strict=True):
        if not good:
            kind = (
                "missing" if why == MISSING_ROW else "dropped" if why.startswith(DROPPED_PREFIX) else "failed"
            )
            out[kind] += 1
    return out


def _run_metrics(result: AnalysisResult) -> dict[str, Any]:
    """The run itself: where it is, how many frames, how many were dropped (the reconstruction was busy and
    never took them), failed (taken, no pose) or missing from the table, its faults."""
    run = result.run
    outcome = frame_outcomes(run.ok, run.failure)
    failed = int(np.sum(~run.ok))
    return {
        "path": str(run.path),
        "trial": (run.summary.get("trial") or {}).get("name"),
        "recording_id": run.summary.get("recording_id") or result.recording_id,
        "frames": run.n_frames,
        "frames_reconstructed": int(np.sum(run.ok)),
        "frames_dropped": outcome["dropped"],
        "frames_failed": outcome["failed"],
        "frames_missing": outcome["missing"],
        "reconstruction_rate": 1.0 - failed / run.n_frames,
        "duration_s": float(run.time_s[-1] - run.time_s[0]),
        # a run cut off by a crash has none of its own (summary.json says complete: false)
        "final_state": run.summary.get("final_state") or ("cut off" if run.cut_off else None),
        "faults": [
            {"time_s": e.time_s, "source": e.name, "detail": e.detail}
            for e in run.events
            if e.kind == "fault"
        ],
    }


def deflection_metrics(result: AnalysisResult) -> dict[str, Any]:
    """Where finger deflection φ was left out: the θ threshold (deg) and, per finger, the frames with a
    measured φ that bent less than it (φ undefined near θ = 0, :mod:`analysis.deflection`)."""
    run = result.run
    below = {
        f: int(np.sum(np.isfinite(run.phi_deg[f]) & ~np.isfinite(result.phi_defined[f]))) for f in FINGERS
    }
    return {"min_theta_deg": result.config.deflection.min_theta_deg, "frames_left_out": below}


def _smoothing_metrics(result: AnalysisResult) -> dict[str, Any]:
    """Per smoothed series: its segments, the frames bridged and the frames left without a value."""
    return {
        name: {
            "segments": len(sm.segments),
            "bridged_frames": int(sm.bridged.sum()),
            "frames_without_value": int(np.sum(~np.isfinite(sm.values))),
        }
        for name, sm in result.smoothed.items()
    }


def _stage_metrics(result: AnalysisResult) -> list[dict[str, Any]]:
    """The stages with their times (s) and status s (1 bidirectional)."""
    return [
        {
            "name": st.name,
            "start_s": st.start_s,
            "end_s": st.end_s,
            "s": int(st.name in result.config.stages.bidirectional),
        }
        for st in result.stages
    ]


def _loop_metrics(loop: ChannelLoop) -> dict[str, Any]:
    """One channel's pressure–angle loop: the two fits, hysteresis (deg) and lag (s)."""
    return {
        "loading": _fit(loop.loading),
        "unloading": _fit(loop.unloading),
        "hysteresis_max_deg": loop.hysteresis_max_deg,
        "hysteresis_mean_deg": loop.hysteresis_mean_deg,
        "hysteresis_binned_deg": loop.hysteresis_binned_deg,
        "lag_s": loop.lag_s,
        "lag_correlation": loop.lag_correlation,
        "notes": list(loop.notes),
    }


def _law_metrics(result: AnalysisResult) -> dict[str, Any]:
    """Per channel the identified law (actuators.toml's keys) and its fit, or ``{"note": why not}``."""
    laws = result.law_fits
    out: dict[str, Any] = {}
    for c in CHANNELS:
        if laws is None or c not in laws.fits:
            out[c] = {"note": laws.notes.get(c, "not fitted") if laws is not None else "not fitted"}
            continue
        f = laws.fits[c]
        law = f.law
        out[c] = {
            "gain_pos_deg": law.gain_pos_deg,
            "ref_pos_kpa": law.ref_pos_kpa,
            "gain_neg_deg": law.gain_neg_deg,
            "ref_neg_kpa": law.ref_neg_kpa,
            "curvature": law.curvature,
            "hysteresis_deg": law.hysteresis_deg,
            "lag_s": law.lag_s,
            "camera_delay_s": f.stats.camera_delay_s,
            "range_kpa": list(law.range_kpa),
            "range_deg": list(f.stats.range_deg),
            "residual_rms_deg": f.stats.residual_rms_deg,
            "frames": f.stats.samples,
            "outliers": f.stats.outliers,
            "partner_gain": f.partner_gain,
            "sensitivity": laws.sensitivity(c),
        }
    return out


def _robot_efficacy_metrics(result: AnalysisResult) -> dict[str, Any]:
    """The efficacy indexes as configured and the soft hand's coefficients, overall and by kind."""
    return {
        "indexes": [
            {
                "name": i.name,
                "kind": i.kind,
                "fingers": i.fingers,
                "group": i.group,
                f"worst_{i.unit}": i.worst,
                f"best_{i.unit}": i.best,
            }
            for i in result.config.efficacy.indexes
        ],
        "robot": _efficacy_metrics(result.efficacy),
        "indexes_without_value": result.indexes_without_value,
        "robot_by_kind": {k: _efficacy_metrics(e) for k, e in result.efficacy_by_kind.items()},
    }


def _correlation_metrics(h: HumanAnalysis) -> dict[str, Any]:
    """Pearson r and p (robot finger → human finger), their notes and the sliding-window r's stats."""
    return {
        "alignment": h.alignment.note,
        "aligned_stages": list(h.alignment.aligned_stages),
        "pearson_r": {f: {hf: h.matrix[f][hf].r for hf in HUMAN_FINGERS} for f in FINGERS},
        "p_value": {f: {hf: h.matrix[f][hf].p_value for hf in HUMAN_FINGERS} for f in FINGERS},
        "notes": {
            f: {hf: h.matrix[f][hf].note for hf in HUMAN_FINGERS if h.matrix[f][hf].note} for f in FINGERS
        },
        "sliding": {f: _series_stats(r) for f, r in h.sliding.items()},
    }


def _add_human(metrics: dict[str, Any], h: HumanAnalysis) -> None:
    """Add the human hand's figures to ``metrics`` in place: its shares, correlation and efficacy."""
    metrics["human"] = {"source": h.seq.source, "frames": h.seq.n_frames}
    metrics["contributions"]["human"] = {"trial": h.shares, "by_stage": h.shares_by_stage}
    metrics["correlation"] = _correlation_metrics(h)
    if h.efficacy is not None and h.robot_common is not None:
        metrics["efficacy"]["human"] = _efficacy_metrics(h.efficacy)
        metrics["efficacy"]["robot_common_indexes"] = _efficacy_metrics(h.robot_common)
        metrics["efficacy"]["indexes_without_human_counterpart"] = h.dropped_indexes
        metrics["efficacy"]["human_by_kind"] = {
            k: _efficacy_metrics(e) for k, e in h.efficacy_by_kind.items()
        }


def build_metrics(result: AnalysisResult) -> dict[str, Any]:
    """What metrics.json holds, JSON-ready (see :func:`_clean`)."""
    metrics: dict[str, Any] = {
        "run": _run_metrics(result),
        "config": asdict(result.config),
        "smoothing": _smoothing_metrics(result),
        "deflection": deflection_metrics(result),
        "stages": _stage_metrics(result),
        "pressure_angle": {c: _loop_metrics(loop) for c, loop in result.loops.items()},
        "actuator_laws": _law_metrics(result),
        "contributions": {
            "robot_all_fingers": {"trial": result.shares, "by_stage": result.shares_by_stage},
            "robot_matched_fingers": {
                "trial": result.shares_matched,
                "by_stage": result.shares_matched_by_stage,
            },
        },
        "efficacy": _robot_efficacy_metrics(result),
        "correspondence": {f: ROBOT_TO_HUMAN[f] for f in FINGERS},
    }
    if result.human is not None:
        _add_human(metrics, result.human)
    return _clean(metrics)

"""The whole analysis of one run: read → smooth → loops, contributions, correlation, efficacy → report.

:func:`analyze_run` is the one entry point (the CLI's ``softhand analyze`` and the controller's demo call it).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from analysis.actuator_fit import fit_run
from analysis.config import AnalysisConfig, IndexSpec, load_config
from analysis.contributions import shares, shares_by_stage
from analysis.correlation import Alignment, align, pearson, resample, sliding_pearson
from analysis.deflection import defined_phi
from analysis.errors import AnalysisError
from analysis.human import HUMAN_FINGERS, ROBOT_TO_HUMAN, HumanSequence, load_human
from analysis.indexes import GraspEfficacy, grasp_efficacy, human_specs, index_values
from analysis.pressure_angle import ChannelLoop, analyse_channel
from analysis.result import AnalysisResult, HumanAnalysis
from analysis.runfolder import RunData, Stage, read_run, stage_labels
from analysis.smoothing import Smoothed, smooth
from kinematics.names import CHANNELS, FINGERS, PALM

MATCHED: tuple[str, ...] = ("F1", "F2", "F3", "F4", "F5")


def _smooth(values: np.ndarray, cfg: AnalysisConfig) -> Smoothed:
    s = cfg.smoothing
    return smooth(values, s.window_frames, s.polyorder, s.bridge_max_frames)


def _index_values(
    specs: list[IndexSpec], angles: dict[str, np.ndarray], tips_mm: dict, cfg: AnalysisConfig
) -> np.ndarray:
    """(N, K) the efficacy indexes' inputs x per frame (deg or mm), the distance columns smoothed as the
    angles are (the angles given are smoothed already)."""
    x = index_values(specs, angles, tips_mm)
    for k, spec in enumerate(specs):
        if spec.kind == "distance":
            x[:, k] = _smooth(x[:, k], cfg).values
    return x


def _efficacy_by_kind(specs: list[IndexSpec], x: np.ndarray, s: np.ndarray) -> dict[str, GraspEfficacy]:
    """The bending and the distance indexes evaluated apart (the paper's Fig. a, b); a kind without an
    index is left out. ``x`` (N, K) as for ``specs``, ``s`` (N,) the bidirectional status."""
    by_kind = {}
    for kind in ("bending", "distance"):
        cols = [k for k, spec in enumerate(specs) if spec.kind == kind]
        if cols:
            by_kind[kind] = grasp_efficacy([specs[k] for k in cols], x[:, cols], s)
    return by_kind


def _resampled(
    run: RunData,
    seq: HumanSequence,
    alignment: Alignment,
    smoothed: dict[str, Smoothed],
    human_angles: dict[str, np.ndarray],
    tau: np.ndarray,
    cfg: AnalysisConfig,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Both hands' bending (deg) on the common normalised axis ``tau`` (P,): robot F1..F6 and human
    thumb..little, each (P,); a hole longer than the bridged ones stays empty."""
    gap_r = (cfg.smoothing.bridge_max_frames + 1.5) * float(np.median(np.diff(run.time_s)))
    gap_h = (cfg.smoothing.bridge_max_frames + 1.5) * float(np.median(np.diff(seq.time_s)))
    robot_rs = {
        f: resample(run.time_s, smoothed[f].values, alignment.robot_time(tau), gap_r) for f in FINGERS
    }
    human_rs = {
        h: resample(seq.time_s, human_angles[h], alignment.human_time(tau), gap_h) for h in HUMAN_FINGERS
    }
    return robot_rs, human_rs


def _sliding(
    robot_rs: dict[str, np.ndarray], human_rs: dict[str, np.ndarray], tau: np.ndarray, cfg: AnalysisConfig
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The sliding-window Pearson r of each matched pair: the window centres on ``tau`` (S,) and per robot
    finger F1..F5 its (S,) r."""
    window = max(3, round(cfg.correlation.window_fraction * tau.size))
    sliding: dict[str, np.ndarray] = {}
    centres = np.zeros(0)
    for f in MATCHED:
        centres, r = sliding_pearson(robot_rs[f], human_rs[ROBOT_TO_HUMAN[f]], window)  # type: ignore[index]
        sliding[f] = r
    return np.interp(centres, np.arange(tau.size), tau), sliding


def _human_efficacy(
    seq: HumanSequence,
    human_angles: dict[str, np.ndarray],
    robot_specs: list[IndexSpec],
    robot_x: np.ndarray,
    cfg: AnalysisConfig,
) -> tuple[GraspEfficacy | None, GraspEfficacy | None, dict[str, GraspEfficacy], list[str]]:
    """The human hand on the indexes whose fingers it has (single-direction throughout, s = 0), the soft
    hand on those same indexes for the comparison (``robot_x`` (N, K) as for ``robot_specs``), the human
    indexes by kind, and the names of the indexes left out (None, None, {}, names where none is left)."""
    specs, dropped = human_specs(robot_specs)
    if not specs:
        return None, None, {}, dropped
    x = _index_values(specs, human_angles, seq.tips_mm(), cfg)
    efficacy = grasp_efficacy(specs, x, np.zeros(seq.n_frames))
    keep = [i for i, spec in enumerate(robot_specs) if spec.name not in dropped]
    common = [robot_specs[i] for i in keep]
    robot_common = grasp_efficacy(common, robot_x[:, keep], np.zeros(robot_x.shape[0]))
    by_kind = _efficacy_by_kind(specs, efficacy.x, np.zeros(seq.n_frames))
    return efficacy, robot_common, by_kind, dropped


def _human_analysis(
    run: RunData,
    result_stages: list[Stage],
    smoothed: dict[str, Smoothed],
    robot_specs: list[IndexSpec],
    robot_x: np.ndarray,
    seq: HumanSequence,
    cfg: AnalysisConfig,
) -> HumanAnalysis:
    """The human hand against the soft hand: the stage alignment, the shares, the correlation and the
    efficacy (``robot_x`` (N, K) the soft hand's index values for ``robot_specs``)."""
    bending_raw = seq.bending_deg(cfg.human.include_base_joint)
    bending = {f: _smooth(v, cfg) for f, v in bending_raw.items()}
    robot_span = (float(run.time_s[0]), float(run.time_s[-1]))
    human_span = (float(seq.time_s[0]), float(seq.time_s[-1]))
    alignment = align(result_stages, robot_span, seq.stages(cfg.stages.initial), human_span)
    # Each human frame belongs to the robot stage at the same normalised time.
    labels = stage_labels(alignment.robot_time(alignment.human_tau(seq.time_s)), result_stages)
    human_angles = {f: bending[f].values for f in HUMAN_FINGERS}
    stage_names = [st.name for st in result_stages]
    tau = np.linspace(0.0, 1.0, cfg.correlation.points)
    robot_rs, human_rs = _resampled(run, seq, alignment, smoothed, human_angles, tau, cfg)
    matrix = {f: {h: pearson(robot_rs[f], human_rs[h]) for h in HUMAN_FINGERS} for f in FINGERS}
    sliding_tau, sliding = _sliding(robot_rs, human_rs, tau, cfg)
    efficacy, robot_common, by_kind, dropped = _human_efficacy(seq, human_angles, robot_specs, robot_x, cfg)
    return HumanAnalysis(
        seq=seq,
        bending=bending,
        alignment=alignment,
        labels=labels,
        shares=shares({f: human_angles[f] for f in HUMAN_FINGERS}),
        shares_by_stage=shares_by_stage(human_angles, labels, stage_names),
        tau=tau,
        robot_resampled=robot_rs,
        human_resampled=human_rs,
        matrix=matrix,
        sliding_tau=sliding_tau,
        sliding=sliding,
        efficacy=efficacy,
        robot_common=robot_common,
        efficacy_by_kind=by_kind,
        dropped_indexes=dropped,
    )


def _loops(run: RunData, smoothed: dict[str, Smoothed], cfg: AnalysisConfig) -> dict[str, ChannelLoop]:
    """Per channel the (smoothed) angle against the measured pressure: fits, hysteresis and lag."""
    return {
        c: analyse_channel(
            c,
            run.time_s,
            run.pressure_kpa[c],
            run.setpoint_kpa[c],
            smoothed[c].values,
            cfg.pressure_angle,
            cfg.smoothing.window_frames,
        )
        for c in CHANNELS
    }


def _indexes_with_value(
    run: RunData, angles: dict[str, np.ndarray], cfg: AnalysisConfig
) -> tuple[list[IndexSpec], np.ndarray, list[str]]:
    """The configured indexes that have a value in some frame, their (N, K) values, and the names of the
    others (left out, reported)."""
    x = _index_values(cfg.efficacy.indexes, angles, run.tips_mm, cfg)
    # An index without a value in any frame (a finger never reconstructed) would leave every frame without Q;
    # it is left out instead, the weights renormalised over the rest, and the report lists it.
    has_value = np.isfinite(x).any(axis=0)
    specs = [spec for spec, ok in zip(cfg.efficacy.indexes, has_value, strict=True) if ok]
    no_value = [spec.name for spec, ok in zip(cfg.efficacy.indexes, has_value, strict=True) if not ok]
    if not specs:
        raise AnalysisError(
            f"{run.path}: no efficacy index has a value in any frame (no finger was reconstructed); "
            "check frames.csv or the reconstruction"
        )
    return specs, x[:, has_value], no_value


def compute(run: RunData, cfg: AnalysisConfig, human: HumanSequence | None, out_dir: Path) -> AnalysisResult:
    """All figures of the analysis, without writing anything."""
    if run.n_frames < 3:
        raise AnalysisError(f"{run.path}: only {run.n_frames} frame(s); the analysis needs at least 3")
    smoothed = {f: _smooth(run.theta_deg[f], cfg) for f in FINGERS}
    smoothed.update({p: _smooth(run.phi_deg[p], cfg) for p in PALM})
    # φ only where the finger bends enough for it to mean something (analysis.deflection)
    phi_min = cfg.deflection.min_theta_deg
    phi_defined = {f: defined_phi(run.theta_deg[f], run.phi_deg[f], phi_min) for f in FINGERS}
    smoothed_phi = {f: _smooth(phi_defined[f], cfg) for f in FINGERS}
    stages = run.stages(cfg.stages.initial)
    labels = stage_labels(run.time_s, stages)
    s = np.isin(labels, list(cfg.stages.bidirectional)).astype(float)
    angles = {f: smoothed[f].values for f in FINGERS}
    matched = {f: angles[f] for f in MATCHED}
    names = [st.name for st in stages]
    specs, x, no_value = _indexes_with_value(run, angles, cfg)
    return AnalysisResult(
        run=run,
        config=cfg,
        out_dir=out_dir,
        stages=stages,
        labels=labels,
        s=s,
        smoothed=smoothed,
        smoothed_phi=smoothed_phi,
        phi_defined=phi_defined,
        loops=_loops(run, smoothed, cfg),
        shares=shares(angles),
        shares_matched=shares(matched),
        shares_by_stage=shares_by_stage(angles, labels, names),
        shares_matched_by_stage=shares_by_stage(matched, labels, names),
        efficacy=grasp_efficacy(specs, x, s),
        efficacy_by_kind=_efficacy_by_kind(specs, x, s),
        indexes_without_value=no_value,
        human=_human_analysis(run, stages, smoothed, specs, x, human, cfg) if human is not None else None,
        law_fits=fit_run(run),
    )


#: The steps of :func:`analyze_run`, in order, as its ``on_step`` names them (the last only with ``rerun``).
STEPS = (
    "reading the run",
    "computing the figures",
    "drawing the plots and the report",
    "writing analysis.rrd",
)


def analyze_run(
    run_dir: str | Path,
    human: str | Path | HumanSequence | None = None,
    config: str | Path | AnalysisConfig | None = None,
    out_dir: str | Path | None = None,
    rerun: bool = True,
    on_step: Callable[[str], None] | None = None,
) -> AnalysisResult:
    """Analyse the run folder ``run_dir`` and write the report.

    ``human``: a keypoint file (CSV/JSON/.npy), a :class:`HumanSequence` (e.g. from
    :func:`analysis.human.generate_human_grasp`) or None (no human comparison). ``config``: a TOML path, an
    :class:`AnalysisConfig` or None (defaults). ``out_dir``: default ``run_dir/analysis``. With ``rerun`` the
    analysis series are written under the run's recording id to ``run_dir/analysis.rrd``, or to
    ``out_dir/analysis.rrd`` when ``out_dir`` is given (an analysis elsewhere leaves the run folder as it is).
    Returns the result, whose ``out_dir`` holds ``report.md``, ``report.html``, ``metrics.json`` and the PNG
    plots. ``on_step`` is called with each of :data:`STEPS` as it begins (a progress display).
    """
    step = on_step or (lambda _name: None)
    from analysis.report import write_report  # matplotlib loads only when a report is written
    from analysis.rerun_log import recording_identity, write_analysis_rrd  # and rerun only then

    cfg = config if isinstance(config, AnalysisConfig) else load_config(config)
    step(STEPS[0])
    run = read_run(run_dir)
    if human is not None and not isinstance(human, HumanSequence):
        human = load_human(human, units=cfg.human.units, fps=cfg.human.fps)
    out = Path(out_dir) if out_dir is not None else run.path / "analysis"
    out.mkdir(parents=True, exist_ok=True)
    step(STEPS[1])
    result = compute(run, cfg, human, out)
    rrd = (Path(out_dir) if out_dir is not None else run.path) / "analysis.rrd"
    if rerun:
        app_id, rec_id, note = recording_identity(run.path, run.summary)
        result.recording_id = rec_id
        result.rerun_text = (
            f"The analysis series are logged to `{rrd}` (application id `{app_id}`, recording id "
            f"`{rec_id}`); `rerun {run.path / 'trial.rrd'} {rrd}` shows them with the "
            f"recording.{' ' + note + '.' if note else ''}"
        )
    step(STEPS[2])
    write_report(result)
    if rerun:
        step(STEPS[3])
        result.files["rrd"] = write_analysis_rrd(result, rrd)
    return result

"""The report's text as a document: a list of blocks, each section of the report built by one function, that
:mod:`analysis.report` renders both to Markdown and to HTML.

A block is a tuple: ``("h1" | "h2" | "p", text)``, ``("table", header, rows)`` (strings) or
``("img", path, caption)``. Every missing figure is written ``n/a``, with its reason in the text.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from analysis.human import HUMAN_FINGERS, ROBOT_TO_HUMAN
from analysis.result import AnalysisResult
from kinematics.names import CHANNELS, FINGER_LABELS, FINGERS

Block = tuple


def fmt(v: float | None, spec: str = ".3f") -> str:
    """``v`` formatted with ``spec``, or ``n/a`` where it has no finite value."""
    return "n/a" if v is None or not math.isfinite(v) else format(v, spec)


def _header(result: AnalysisResult, metrics: dict[str, Any]) -> list[Block]:
    """The title, the run's frames and failures, its faults and the rerun note."""
    run = metrics["run"]
    b: list[Block] = [("h1", f"Analysis of {run['trial'] or result.run.path.name}")]
    b.append(
        (
            "p",
            f"Run folder `{run['path']}`; rerun recording id `{run['recording_id'] or 'n/a'}`. "
            f"{run['frames']} camera frames over {run['duration_s']:.2f} s: "
            f"{run['frames_reconstructed']} reconstructed (reconstruction rate "
            f"{run['reconstruction_rate']:.1%}), {run['frames_dropped']} dropped (the reconstruction was busy "
            f"and never took them), {run['frames_failed']} failed (reconstructed with no pose)"
            + (f", {run['frames_missing']} missing from frames.csv" if run["frames_missing"] else "")
            + ".",
        )
    )
    if run["final_state"] == "cut off":
        b.append(
            (
                "p",
                "**Cut off:** the controller ended without closing the run folder (summary.json says "
                "`complete: false`, e.g. it was killed): the tables end at their last flush before the end.",
            )
        )
    if run["faults"]:
        listed = "; ".join(f"{f['time_s']:.2f} s {f['source']}: {f['detail']}" for f in run["faults"])
        state = f" The run ended in state `{run['final_state']}`." if run["final_state"] else ""
        b.append(
            ("p", f"**Faults during the run:** {listed}.{state} Frames after a fault show the vented hand.")
        )
    if result.rerun_text:
        b.append(("p", result.rerun_text))
    return b


def _stages(metrics: dict[str, Any]) -> list[Block]:
    """The stage table: times (s) and status s."""
    b: list[Block] = []
    b.append(("h2", "Stages"))
    b.append(
        (
            "table",
            ["stage", "start (s)", "end (s)", "status s"],
            [
                [
                    st["name"],
                    f"{st['start_s']:.2f}",
                    f"{st['end_s']:.2f}",
                    "1 bidirectional" if st["s"] else "0 single-direction",
                ]
                for st in metrics["stages"]
            ],
        )
    )
    return b


def _angles(result: AnalysisResult, metrics: dict[str, Any], plots: dict[str, Path]) -> list[Block]:
    """How the angles were smoothed, the frames bridged and left empty, and the angle plot."""
    b: list[Block] = []
    sm = result.config.smoothing
    b.append(("h2", "Angles"))
    b.append(
        (
            "p",
            f"Savitzky–Golay smoothing per finger (polynomial order {sm.polyorder}, window "
            f"{sm.window_frames} "
            f"frames, scipy.signal.savgol_filter). Holes of at most {sm.bridge_max_frames} failed frames are "
            "bridged linearly for the filter (those frames are counted below); longer holes split the series "
            "and stay empty.",
        )
    )
    b.append(
        (
            "table",
            ["series", "segments", "bridged frames", "frames without value"],
            [
                [n, str(v["segments"]), str(v["bridged_frames"]), str(v["frames_without_value"])]
                for n, v in metrics["smoothing"].items()
            ],
        )
    )
    d = metrics["deflection"]
    left = ", ".join(f"{f} {n}" for f, n in d["frames_left_out"].items())
    b.append(
        (
            "p",
            f"A finger's deflection φ is the direction it bends in, undefined at θ = 0: near rest a millimetre "
            f"of fingertip noise turns it by tens of degrees. φ is therefore shown and smoothed only where "
            f"|θ| ≥ {d['min_theta_deg']:g}°; frames left out for that, per finger: {left}.",
        )
    )
    b.append(("img", plots["angles"], "Angles per finger and palm actuator over time, with the stage marks"))
    return b


def _loop_rows(metrics: dict[str, Any]) -> list[list[str]]:
    """One row per channel: the branch fits' R², hysteresis (deg), lag (s) and r at the lag, notes."""
    rows = []
    for c in CHANNELS:
        m = metrics["pressure_angle"][c]
        r2 = [fmt(m[k]["r2"]) if m[k] else "n/a" for k in ("loading", "unloading")]
        rows.append(
            [
                f"{c} {FINGER_LABELS[c]}",
                r2[0],
                r2[1],
                fmt(m["hysteresis_max_deg"], ".2f"),
                fmt(m["hysteresis_mean_deg"], ".2f"),
                fmt(m["hysteresis_binned_deg"], ".2f"),
                fmt(m["lag_s"], ".2f"),
                fmt(m["lag_correlation"]),
                "; ".join(m["notes"]),
            ]
        )
    return rows


def _pressure_angle(result: AnalysisResult, metrics: dict[str, Any], plots: dict[str, Path]) -> list[Block]:
    """The method of the pressure–angle loops, their table and plot."""
    b: list[Block] = []
    pa = result.config.pressure_angle
    b.append(("h2", "Pressure against bending"))
    b.append(
        (
            "p",
            f"Per channel the (smoothed) angle against the measured pressure, split by the pressure's rate: "
            f"loading where it rises faster than {pa.min_rate_kpa_s} kPa/s, unloading where it falls faster. "
            f"Model per branch: polynomial of degree {pa.degree}. Hysteresis: the gap between the two fits "
            "over their common pressure range (max and mean), and model-free the largest gap between the "
            "branches' mean angles in ten pressure bins. Lag: shift of the angle behind the setpoint that "
            f"maximises Pearson r (searched within ±{pa.max_lag_s} s).",
        )
    )
    b.append(
        (
            "table",
            [
                "channel",
                "R² loading",
                "R² unloading",
                "hysteresis max (deg)",
                "hysteresis mean (deg)",
                "hysteresis binned (deg)",
                "lag (s)",
                "r at lag",
                "notes",
            ],
            _loop_rows(metrics),
        )
    )
    b.append(("img", plots["pressure_angle"], "Pressure–angle loops"))
    return b


def _law_rows(metrics: dict[str, Any]) -> list[list[str]]:
    rows = []
    for c in CHANNELS:
        m = metrics["actuator_laws"][c]
        if "note" in m:
            rows.append([f"{c} {FINGER_LABELS[c]}", *(["n/a"] * 6), m["note"]])
            continue
        rows.append(
            [
                f"{c} {FINGER_LABELS[c]}",
                fmt(m["residual_rms_deg"], ".2f"),
                fmt(m["hysteresis_deg"], ".2f"),
                fmt(m["lag_s"], ".3f"),
                f"{fmt(m['gain_pos_deg'], '.1f')} @ {fmt(m['ref_pos_kpa'], '.0f')}",
                f"{fmt(m['gain_neg_deg'], '.1f')} @ −{fmt(m['ref_neg_kpa'], '.0f')}",
                fmt(m["sensitivity"], ".2f"),
                "",
            ]
        )
    return rows


def _actuator_laws(metrics: dict[str, Any], plots: dict[str, Path]) -> list[Block]:
    """The identified law per channel (softhand identify's fit), its table and plot."""
    b: list[Block] = [("h2", "Identified pressure → angle laws")]
    b.append(
        (
            "p",
            "Per channel the law `softhand identify` fits (docs/files/actuators.md), here from this run: a "
            "saturating curve θ = A·tanh(k·p/p_ref)/tanh(k) (A, p_ref per side), through a play operator "
            "of full width 'hysteresis' (loading θ = f(p) − h, unloading f(p) + h), then a first-order "
            "lag, fitted by least squares to the reconstructed angles against the control loop's measured "
            "pressures. Residual RMS: measured − law over the frames with an angle. 'vs nominal': the "
            "bending per kPa at low pressure relative to the hand's design law. A channel whose pressure "
            "hardly moved has no law.",
        )
    )
    b.append(
        (
            "table",
            [
                "channel",
                "residual RMS (deg)",
                "hysteresis (deg)",
                "lag (s)",
                "inward A (deg) @ p_ref (kPa)",
                "outward A (deg) @ p_ref (kPa)",
                "vs nominal",
                "notes",
            ],
            _law_rows(metrics),
        )
    )
    b.append(("img", plots["actuator_laws"], "Identified laws over the measured loops"))
    return b


def _contribution_rows(metrics: dict[str, Any]) -> tuple[list[str], list[list[str]]]:
    """The header and rows of the shares table: soft F1–F5 (and the human finger each matches) per stage."""
    contrib = metrics["contributions"]
    groups = ["trial"] + [st["name"] for st in metrics["stages"]]
    head = ["finger"] + [f"soft {g}" for g in groups]
    human = contrib.get("human")
    if human:
        head += [f"human {g}" for g in groups]
    rows = []
    for f in FINGERS[:5]:
        row = [f"{f} ↔ {ROBOT_TO_HUMAN[f]}"]
        rm = contrib["robot_matched_fingers"]
        row += [fmt(rm["trial"][f], ".1%")] + [fmt(rm["by_stage"][g][f], ".1%") for g in groups[1:]]
        if human:
            hf = ROBOT_TO_HUMAN[f]
            row += [fmt(human["trial"][hf], ".1%")] + [
                fmt(human["by_stage"][g][hf], ".1%") for g in groups[1:]
            ]
        rows.append(row)
    return head, rows


def _contributions(metrics: dict[str, Any], plots: dict[str, Path]) -> list[Block]:
    """Each finger's share of the bending, soft against human hand, and the contributions plot."""
    b: list[Block] = []
    b.append(("h2", "Finger contributions"))
    b.append(
        (
            "p",
            "Each finger's share of the total bending (mean |θ| over the frames with a value, divided by the "
            "sum over the fingers compared). Soft F1–F4 correspond to the human index, middle, ring and "
            "little "
            "fingers and F5 (main thumb) to the human thumb; **F6, the vice thumb, has no human "
            "counterpart**, "
            "so the comparison uses F1–F5 and F6's share is given among all six soft fingers.",
        )
    )
    b.append(("table", *_contribution_rows(metrics)))
    ra = metrics["contributions"]["robot_all_fingers"]
    b.append(
        (
            "p",
            "Shares among all six soft fingers: "
            + ", ".join(f"{f} {fmt(ra['trial'][f], '.1%')}" for f in FINGERS)
            + ".",
        )
    )
    b.append(("img", plots["contributions"], "Contributions, soft vs human hand, per stage"))
    return b


def _correlation(result: AnalysisResult, metrics: dict[str, Any], plots: dict[str, Path]) -> list[Block]:
    """Pearson r of every soft finger against every human finger, or why there is none."""
    cfg = result.config
    b: list[Block] = [("h2", "Correlation with the human hand")]
    if result.human is None:
        b.append(("p", "No human-hand sequence was given (`--human FILE`); no correlation."))
    else:
        corr = metrics["correlation"]
        b.append(
            (
                "p",
                f"Human data: {metrics['human']['source']} ({metrics['human']['frames']} frames). "
                f"{corr['alignment']}; both resampled on {cfg.correlation.points} points. Pearson r "
                "(scipy.stats.pearsonr) over the whole trial, and over a sliding window of "
                f"{cfg.correlation.window_fraction:.0%} of the trial for the matched fingers.",
            )
        )
        b.append(
            (
                "table",
                ["soft finger"] + [f"HF {h}" for h in HUMAN_FINGERS],
                [
                    [f"SF {f} {FINGER_LABELS[f]}"] + [fmt(corr["pearson_r"][f][h]) for h in HUMAN_FINGERS]
                    for f in FINGERS
                ],
            )
        )
        notes = [f"SF {f} × HF {h}: {n}" for f, d in corr["notes"].items() for h, n in d.items()]
        if notes:
            b.append(("p", "n/a entries: " + "; ".join(notes) + "."))
        b.append(("img", plots["correlation"], "Correlation matrix and sliding-window correlation"))
    return b


def _coefficient_rows(metrics: dict[str, Any]) -> list[list[str]]:
    """One row per hand and coefficient (Q_S, Q_B, Q): mean, max, final value, frames without Q."""
    rows = []
    labels = {
        "robot": "soft hand",
        "robot_common_indexes": "soft hand, common indexes",
        "human": "human hand",
    }
    for who in labels:
        e = metrics["efficacy"].get(who)
        if e:
            for q in ("Q_S", "Q_B", "Q"):
                rows.append(
                    [
                        labels[who],
                        q,
                        fmt(e[q]["mean"]),
                        fmt(e[q]["max"]),
                        fmt(e[q]["final"]),
                        str(e["frames_without_Q"]),
                    ]
                )
    return rows


def _efficacy(result: AnalysisResult, metrics: dict[str, Any], plots: dict[str, Path]) -> list[Block]:
    """The efficacy method (paper Eqs. 3–7), the indexes and their weights, the coefficients, what was left
    out, and the efficacy plot."""
    cfg = result.config
    b: list[Block] = []
    b.append(("h2", "Efficacy coefficients"))
    b.append(
        (
            "p",
            "Paper Eqs. 3–7: q = (x − x⁽ˢ⁾)/(x⁽ʰ⁾ − x⁽ˢ⁾) + 1 (inputs clipped to the "
            "impermissible..satisfactory "
            "range, so 1 ≤ q ≤ 2), w_k = |x⁽ʰ⁾ − x⁽ˢ⁾| / Σ|x⁽ʰ⁾ − x⁽ˢ⁾|, Q_S and Q_B from the front and "
            "reverse indexes with s = 1 in the bidirectional stages, Q = Q_S + Q_B. Q_S and Q_B are weighted "
            "geometric means of q minus 1 (the paper's −1 in Eq. 4), so they read 0 for a hand at its "
            "impermissible values and 1 at its satisfactory ones: the plots and tables show Q from 0, not q's "
            "1..2. q_S is each index's q in "
            "every frame; q_B is q in bidirectional frames and 1 elsewhere, so Q_B is the extra efficacy of "
            "the bidirectional grasp. The weights mix degrees and millimetres, as the paper's formula does. "
            "The human hand is in single-direction status throughout and is evaluated on the indexes whose "
            "fingers it has.",
        )
    )
    b.append(
        (
            "table",
            ["index", "group", "impermissible", "satisfactory", "weight"],
            [
                [
                    i.name,
                    i.group,
                    f"{i.worst:g} {i.unit}",
                    f"{i.best:g} {i.unit}",
                    fmt(metrics["efficacy"]["robot"]["weights"].get(i.name, math.nan)),
                ]
                for i in cfg.efficacy.indexes
            ],
        )
    )
    b.append(
        (
            "table",
            ["hand", "coefficient", "mean", "max", "final", "frames without Q"],
            _coefficient_rows(metrics),
        )
    )
    if metrics["efficacy"]["robot"]["frames_without_Q"]:
        b.append(
            (
                "p",
                "Frames without Q lack a value for at least one index (a failed frame in a long hole); they "
                "are gaps in the plot, not zeros.",
            )
        )
    if result.indexes_without_value:
        b.append(
            (
                "p",
                "Left out because they have no value in any frame (their finger was never reconstructed; the "
                "weights are renormalised over the rest): " + ", ".join(result.indexes_without_value) + ".",
            )
        )
    dropped = metrics["efficacy"].get("indexes_without_human_counterpart")
    if dropped:
        b.append(("p", "Left out for the human hand (no counterpart of F6): " + ", ".join(dropped) + "."))
    b.append(
        (
            "p",
            "The plot's lower panels evaluate the bending-angle and the distance indexes separately, as the "
            "paper's Fig. (a) and (b) do, soft and human hand on the normalised time axis.",
        )
    )
    b.append(("img", plots["efficacy"], "Q_S, Q_B and Q over the trial; bending and distance indexes apart"))
    return b


def _files_note(result: AnalysisResult) -> list[Block]:
    """Where the numbers behind the plots are."""
    return [
        (
            "p",
            "The numbers behind the plots: `series.csv` (per frame: stage, s, smoothed angles, index values x, "
            "single coefficients q, Q_S, Q_B, Q)"
            + (", `correlation.csv` (sliding-window r per matched pair)" if result.human is not None else "")
            + " and `metrics.json`; an empty cell has no value.",
        )
    ]


def blocks(result: AnalysisResult, metrics: dict[str, Any], plots: dict[str, Path]) -> list[Block]:
    """The whole report as blocks, from ``metrics`` (:func:`analysis.metrics.build_metrics`) and the plots'
    PNG files by name (:func:`analysis.plots.write_plots`)."""
    return [
        *_header(result, metrics),
        *_stages(metrics),
        *_angles(result, metrics, plots),
        *_pressure_angle(result, metrics, plots),
        *_actuator_laws(metrics, plots),
        *_contributions(metrics, plots),
        *_correlation(result, metrics, plots),
        *_efficacy(result, metrics, plots),
        *_files_note(result),
    ]

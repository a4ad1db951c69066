"""The report: metrics.json, report.md and a self-contained report.html (plots embedded as base64 PNG).

Every missing figure is written as ``n/a`` with its reason in the text, and as ``null`` in metrics.json;
a NaN never reaches either file.
"""

from __future__ import annotations

import base64
import csv
import html
import json
import math
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from analysis.human import HUMAN_FINGERS, ROBOT_TO_HUMAN
from analysis.indexes import GraspEfficacy
from analysis.plots import write_plots
from analysis.result import AnalysisResult
from kinematics.names import CHANNELS, FINGER_LABELS, FINGERS


def _num(v: Any, digits: int = 4) -> float | None:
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


def _fmt(v: float | None, spec: str = ".3f") -> str:
    return "n/a" if v is None or not math.isfinite(v) else format(v, spec)


def _series_stats(values: np.ndarray) -> dict[str, Any]:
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


def build_metrics(result: AnalysisResult) -> dict[str, Any]:
    run = result.run
    failed = int(np.sum(~run.ok))
    metrics: dict[str, Any] = {
        "run": {
            "path": str(run.path),
            "trial": (run.summary.get("trial") or {}).get("name"),
            "recording_id": run.summary.get("recording_id") or result.recording_id,
            "frames": run.n_frames,
            "frames_failed": failed,
            "reconstruction_rate": 1.0 - failed / run.n_frames,
            "duration_s": float(run.time_s[-1] - run.time_s[0]),
            "final_state": run.summary.get("final_state"),
            "faults": [
                {"time_s": e.time_s, "source": e.name, "detail": e.detail}
                for e in run.events
                if e.kind == "fault"
            ],
        },
        "config": asdict(result.config),
        "smoothing": {
            name: {
                "segments": len(sm.segments),
                "bridged_frames": int(sm.bridged.sum()),
                "frames_without_value": int(np.sum(~np.isfinite(sm.values))),
            }
            for name, sm in result.smoothed.items()
        },
        "stages": [
            {
                "name": st.name,
                "start_s": st.start_s,
                "end_s": st.end_s,
                "s": int(st.name in result.config.stages.bidirectional),
            }
            for st in result.stages
        ],
        "pressure_angle": {},
        "contributions": {
            "robot_all_fingers": {"trial": result.shares, "by_stage": result.shares_by_stage},
            "robot_matched_fingers": {
                "trial": result.shares_matched,
                "by_stage": result.shares_matched_by_stage,
            },
        },
        "efficacy": {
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
        },
        "correspondence": {f: ROBOT_TO_HUMAN[f] for f in FINGERS},
    }
    for c, loop in result.loops.items():
        metrics["pressure_angle"][c] = {
            "loading": _fit(loop.loading),
            "unloading": _fit(loop.unloading),
            "hysteresis_max_deg": loop.hysteresis_max_deg,
            "hysteresis_mean_deg": loop.hysteresis_mean_deg,
            "hysteresis_binned_deg": loop.hysteresis_binned_deg,
            "lag_s": loop.lag_s,
            "lag_correlation": loop.lag_correlation,
            "notes": list(loop.notes),
        }
    h = result.human
    if h is not None:
        metrics["human"] = {"source": h.seq.source, "frames": h.seq.n_frames}
        metrics["contributions"]["human"] = {"trial": h.shares, "by_stage": h.shares_by_stage}
        metrics["correlation"] = {
            "alignment": h.alignment.note,
            "aligned_stages": list(h.alignment.aligned_stages),
            "pearson_r": {f: {hf: h.matrix[f][hf].r for hf in HUMAN_FINGERS} for f in FINGERS},
            "p_value": {f: {hf: h.matrix[f][hf].p_value for hf in HUMAN_FINGERS} for f in FINGERS},
            "notes": {
                f: {hf: h.matrix[f][hf].note for hf in HUMAN_FINGERS if h.matrix[f][hf].note} for f in FINGERS
            },
            "sliding": {f: _series_stats(r) for f, r in h.sliding.items()},
        }
        if h.efficacy is not None and h.robot_common is not None:
            metrics["efficacy"]["human"] = _efficacy_metrics(h.efficacy)
            metrics["efficacy"]["robot_common_indexes"] = _efficacy_metrics(h.robot_common)
            metrics["efficacy"]["indexes_without_human_counterpart"] = h.dropped_indexes
            metrics["efficacy"]["human_by_kind"] = {
                k: _efficacy_metrics(e) for k, e in h.efficacy_by_kind.items()
            }
    return _clean(metrics)


def _fit(fit) -> dict[str, Any] | None:
    if fit is None:
        return None
    return {
        "coefficients_highest_power_first": fit.coefficients.tolist(),
        "r2": fit.r2,
        "points": fit.n_points,
        "pressure_range_kpa": list(fit.pressure_range_kpa),
    }


# -- document model: blocks rendered both to Markdown and to HTML -----------------------------------


def _blocks(result: AnalysisResult, metrics: dict[str, Any], plots: dict[str, Path]) -> list[tuple]:
    cfg = result.config
    run = metrics["run"]
    b: list[tuple] = [("h1", f"Analysis of {run['trial'] or result.run.path.name}")]
    b.append(
        (
            "p",
            f"Run folder `{run['path']}`; rerun recording id `{run['recording_id'] or 'n/a'}`. "
            f"{run['frames']} camera frames over {run['duration_s']:.2f} s; {run['frames_failed']} failed "
            f"(reconstruction rate {run['reconstruction_rate']:.1%}).",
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
    sm = cfg.smoothing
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
    b.append(("img", plots["angles"], "Angles per finger and palm actuator over time, with the stage marks"))
    pa = cfg.pressure_angle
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
    rows = []
    for c in CHANNELS:
        m = metrics["pressure_angle"][c]
        r2 = [_fmt(m[k]["r2"]) if m[k] else "n/a" for k in ("loading", "unloading")]
        rows.append(
            [
                f"{c} {FINGER_LABELS[c]}",
                r2[0],
                r2[1],
                _fmt(m["hysteresis_max_deg"], ".2f"),
                _fmt(m["hysteresis_mean_deg"], ".2f"),
                _fmt(m["hysteresis_binned_deg"], ".2f"),
                _fmt(m["lag_s"], ".2f"),
                _fmt(m["lag_correlation"]),
                "; ".join(m["notes"]),
            ]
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
            rows,
        )
    )
    b.append(("img", plots["pressure_angle"], "Pressure–angle loops"))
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
        row += [_fmt(rm["trial"][f], ".1%")] + [_fmt(rm["by_stage"][g][f], ".1%") for g in groups[1:]]
        if human:
            hf = ROBOT_TO_HUMAN[f]
            row += [_fmt(human["trial"][hf], ".1%")] + [
                _fmt(human["by_stage"][g][hf], ".1%") for g in groups[1:]
            ]
        rows.append(row)
    b.append(("table", head, rows))
    ra = contrib["robot_all_fingers"]
    b.append(
        (
            "p",
            "Shares among all six soft fingers: "
            + ", ".join(f"{f} {_fmt(ra['trial'][f], '.1%')}" for f in FINGERS)
            + ".",
        )
    )
    b.append(("img", plots["contributions"], "Contributions, soft vs human hand, per stage"))
    b.append(("h2", "Correlation with the human hand"))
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
                    [f"SF {f} {FINGER_LABELS[f]}"] + [_fmt(corr["pearson_r"][f][h]) for h in HUMAN_FINGERS]
                    for f in FINGERS
                ],
            )
        )
        notes = [f"SF {f} × HF {h}: {n}" for f, d in corr["notes"].items() for h, n in d.items()]
        if notes:
            b.append(("p", "n/a entries: " + "; ".join(notes) + "."))
        b.append(("img", plots["correlation"], "Correlation matrix and sliding-window correlation"))
    b.append(("h2", "Efficacy coefficients"))
    b.append(
        (
            "p",
            "Paper Eqs. 3–7: q = (x − x⁽ˢ⁾)/(x⁽ʰ⁾ − x⁽ˢ⁾) + 1 (inputs clipped to the "
            "impermissible..satisfactory "
            "range, so 1 ≤ q ≤ 2), w_k = |x⁽ʰ⁾ − x⁽ˢ⁾| / Σ|x⁽ʰ⁾ − x⁽ˢ⁾|, Q_S and Q_B from the front and "
            "reverse indexes with s = 1 in the bidirectional stages, Q = Q_S + Q_B. q_S is each index's q in "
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
                    _fmt(metrics["efficacy"]["robot"]["weights"].get(i.name, math.nan)),
                ]
                for i in cfg.efficacy.indexes
            ],
        )
    )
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
                        _fmt(e[q]["mean"]),
                        _fmt(e[q]["max"]),
                        _fmt(e[q]["final"]),
                        str(e["frames_without_Q"]),
                    ]
                )
    b.append(("table", ["hand", "coefficient", "mean", "max", "final", "frames without Q"], rows))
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
    b.append(
        (
            "p",
            "The numbers behind the plots: `series.csv` (per frame: stage, s, smoothed angles, index values x, "
            "single coefficients q, Q_S, Q_B, Q)"
            + (", `correlation.csv` (sliding-window r per matched pair)" if result.human is not None else "")
            + " and `metrics.json`; an empty cell has no value.",
        )
    )
    return b


def _md(blocks: list[tuple]) -> str:
    out = []
    for blk in blocks:
        kind = blk[0]
        if kind == "h1":
            out.append(f"# {blk[1]}\n")
        elif kind == "h2":
            out.append(f"## {blk[1]}\n")
        elif kind == "p":
            out.append(blk[1] + "\n")
        elif kind == "table":
            head, rows = blk[1], blk[2]
            out.append("| " + " | ".join(head) + " |")
            out.append("|" + "---|" * len(head))
            out.extend("| " + " | ".join(r) + " |" for r in rows)
            out.append("")
        elif kind == "img":
            out.append(f"![{blk[2]}]({blk[1].name})\n")
    return "\n".join(out)


def _inline(text: str) -> str:
    """Escape, then the two bits of Markdown the text uses: `code` and **bold**."""
    import re

    text = html.escape(text)
    text = re.sub(r"`([^`]+)`", r"<code>\1</code>", text)
    return re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", text)


def _html(blocks: list[tuple], title: str) -> str:
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title>",
        "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto;line-height:1.4}"
        "table{border-collapse:collapse;margin:1em 0;font-size:0.85em}td,th{border:1px solid "
        "#bbb;padding:2px 6px}"
        "th{background:#eee}img{max-width:100%;border:1px solid "
        "#ddd}figcaption{font-size:0.85em;color:#444}</style>",
        "</head><body>",
    ]
    for blk in blocks:
        kind = blk[0]
        if kind in ("h1", "h2"):
            parts.append(f"<{kind}>{_inline(blk[1])}</{kind}>")
        elif kind == "p":
            parts.append(f"<p>{_inline(blk[1])}</p>")
        elif kind == "table":
            parts.append("<table><tr>" + "".join(f"<th>{_inline(h)}</th>" for h in blk[1]) + "</tr>")
            parts.extend("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>" for r in blk[2])
            parts.append("</table>")
        elif kind == "img":
            data = base64.b64encode(Path(blk[1]).read_bytes()).decode("ascii")
            parts.append(
                f'<figure><img alt="{html.escape(blk[2])}" src="data:image/png;base64,{data}">'
                f"<figcaption>{html.escape(blk[2])}</figcaption></figure>"
            )
    parts.append("</body></html>")
    return "\n".join(parts)


def _cell(v: float) -> str:
    return f"{v:.6g}" if math.isfinite(v) else ""


def write_series(result: AnalysisResult) -> dict[str, Path]:
    """The numbers behind the plots as CSV (empty cell = no value): ``series.csv`` one row per frame, and
    with human data ``correlation.csv`` one row per sliding-window centre."""
    out = result.out_dir
    run, eff = result.run, result.efficacy
    header = ["frame", "time_s", "stage", "s"]
    cols: list[np.ndarray] = []
    for name, sm in result.smoothed.items():
        header.append(f"{name}_{'theta' if name.startswith('F') else 'phi'}_smoothed_deg")
        cols.append(sm.values)
    for k, name in enumerate(eff.names):
        spec = next(i for i in result.config.efficacy.indexes if i.name == name)
        header += [f"{name}_{spec.unit}", f"{name}_q"]
        cols += [eff.x[:, k], eff.q[:, k]]
    header += ["Q_S", "Q_B", "Q", "Q_total_eq4"]
    cols += [eff.Q_S, eff.Q_B, eff.Q, eff.Q_total]
    files = {"series": out / "series.csv"}
    with files["series"].open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        for i in range(run.n_frames):
            row = [str(run.frame[i]), f"{run.time_s[i]:.6f}", result.labels[i], str(int(result.s[i]))]
            writer.writerow(row + [_cell(c[i]) for c in cols])
    h = result.human
    if h is not None:
        files["correlation"] = out / "correlation.csv"
        robot_t = h.alignment.robot_time(h.sliding_tau)
        with files["correlation"].open("w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh)
            writer.writerow(["tau", "robot_time_s"] + [f"{f}_{ROBOT_TO_HUMAN[f]}_r" for f in h.sliding])
            for i, tau in enumerate(h.sliding_tau):
                writer.writerow(
                    [f"{tau:.6f}", f"{robot_t[i]:.6f}"] + [_cell(r[i]) for r in h.sliding.values()]
                )
    return files


def write_report(result: AnalysisResult) -> dict[str, Path]:
    """Write the plots, metrics.json, report.md and report.html into ``result.out_dir``."""
    out = result.out_dir
    plots = write_plots(result)
    result.files.update(write_series(result))
    metrics = build_metrics(result)
    result.metrics = metrics
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=False), encoding="utf-8")
    blocks = _blocks(result, metrics, plots)
    (out / "report.md").write_text(_md(blocks), encoding="utf-8")
    (out / "report.html").write_text(_html(blocks, str(blocks[0][1])), encoding="utf-8")
    result.files.update(plots)
    result.files.update(
        {"metrics": out / "metrics.json", "report_md": out / "report.md", "report_html": out / "report.html"}
    )
    return result.files

"""The report: metrics.json, report.md and a self-contained report.html (plots embedded as base64 PNG), and
the numbers behind the plots as CSV.

Every missing figure is written as ``n/a`` with its reason in the text, and as ``null`` in metrics.json;
a NaN never reaches either file. What the files say is built elsewhere: :mod:`analysis.metrics` (the
figures) and :mod:`analysis.sections` (the text); this module renders and writes them.
"""

from __future__ import annotations

import base64
import csv
import html
import json
import math
import re
from pathlib import Path

import numpy as np

from analysis.human import ROBOT_TO_HUMAN
from analysis.metrics import build_metrics
from analysis.plots import write_plots
from analysis.result import AnalysisResult
from analysis.sections import Block, blocks


def _md(doc: list[Block]) -> str:
    """The document as Markdown; images by file name (they sit beside report.md)."""
    out = []
    for blk in doc:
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
    text = html.escape(text)
    text = re.sub(r"`([^`]+)`", r"<code>\1</code>", text)
    return re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", text)


def _html(doc: list[Block], title: str) -> str:
    """The document as one self-contained HTML page, the PNG images embedded."""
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
    for blk in doc:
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
    doc = blocks(result, metrics, plots)
    (out / "report.md").write_text(_md(doc), encoding="utf-8")
    (out / "report.html").write_text(_html(doc, str(doc[0][1])), encoding="utf-8")
    result.files.update(plots)
    result.files.update(
        {"metrics": out / "metrics.json", "report_md": out / "report.md", "report_html": out / "report.html"}
    )
    return result.files

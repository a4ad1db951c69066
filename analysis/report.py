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
from pathlib import Path

import numpy as np
from markdown_it import MarkdownIt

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
            out.extend("| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in rows)
            out.append("")
        elif kind == "img":
            out.append(f"![{blk[2]}]({blk[1].name})\n")
    return "\n".join(out)


STYLE = (
    "body{font-family:sans-serif;max-width:1100px;margin:2em auto;line-height:1.4}"
    "table{border-collapse:collapse;margin:1em 0;font-size:0.85em}td,th{border:1px solid #bbb;padding:2px 6px}"
    "th{background:#eee}img{max-width:100%;border:1px solid #ddd}.caption{font-size:0.85em;color:#444}"
)


def _html(markdown: str, title: str, folder: Path) -> str:
    """report.md as one self-contained HTML page (markdown-it-py, CommonMark and tables; raw HTML in the
    text is escaped), each image embedded as a base64 PNG from ``folder`` with its caption under it."""
    md = MarkdownIt("commonmark", {"html": False}).enable("table")

    def image(self, tokens, idx, options, env) -> str:
        token = tokens[idx]
        alt = html.escape(self.renderInlineAsText(token.children or [], options, env))
        data = base64.b64encode((folder / str(token.attrGet("src"))).read_bytes()).decode("ascii")
        return f'<img alt="{alt}" src="data:image/png;base64,{data}"><br><span class="caption">{alt}</span>'

    md.add_render_rule("image", image)
    head = (
        f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">\n<title>{html.escape(title)}</title>'
    )
    return f"{head}\n<style>{STYLE}</style>\n</head><body>\n{md.render(markdown)}</body></html>\n"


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
    markdown = _md(doc)
    (out / "report.md").write_text(markdown, encoding="utf-8")
    (out / "report.html").write_text(_html(markdown, str(doc[0][1]), out), encoding="utf-8")
    result.files.update(plots)
    result.files.update(
        {"metrics": out / "metrics.json", "report_md": out / "report.md", "report_html": out / "report.html"}
    )
    return result.files

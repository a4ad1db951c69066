"""The files of ``softhand compare``: compare.json, compare.md, compare.html (self-contained, markdown-it-py),
theta_diff.png (Δθ over the frames per finger) and compare.rrd (both reconstructions on one timeline:
``a/…`` and ``b/…``, θ per finger and the fingertips in 3D)."""

from __future__ import annotations

import base64
import json
from pathlib import Path

import numpy as np

from batch.compare import Comparison
from kinematics.names import FINGERS


def _f(v: float | None, digits: int = 3) -> str:
    # significant digits, not decimals: a difference of 1e-6° must not print as 0.000
    return "–" if v is None else f"{v:.{digits}g}"


def markdown(c: Comparison, plot: str | None) -> str:
    s = c.summary()
    lines = [
        "# Comparison of two reconstructions",
        "",
        f"- A: `{s['a']}`",
        f"- B: `{s['b']}`",
        f"- frames compared: {s['frames_compared']} (only in A: {s['only_in_a']}, only in B: {s['only_in_b']})",
        f"- ok in A, failed in B: {len(s['ok_to_failed'])}; failed in A, ok in B: {len(s['failed_to_ok'])}",
        "",
        "Differences are B − A over the frames where both reconstructed the finger; φ only where both bend by "
        f"at least {s['phi_min_theta_deg']:g}° (a straight finger has no bending plane).",
        "",
        "| finger | n | θ median ° | θ p95 ° | θ max ° | φ n | φ median ° | φ p95 ° | φ max ° |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for f, d in s["per_finger"].items():
        t, p = d["theta_deg"], d["phi_deg"]
        lines.append(
            f"| {f} | {t['n']} | {_f(t['median'])} | {_f(t['p95'])} | {_f(t['max'])} | {p['n']} | "
            f"{_f(p['median'])} | {_f(p['p95'])} | {_f(p['max'])} |"
        )
    lines += [
        "",
        "## Largest changes of θ",
        "",
        "| frame | finger | θ A ° | θ B ° | Δθ ° |",
        "|---|---|---|---|---|",
    ]
    for r in s["largest_changes"]:
        lines.append(
            f"| {r['frame']} | {r['finger']} | {r['theta_a_deg']:.3f} | {r['theta_b_deg']:.3f} | "
            f"{r['d_theta_deg']:+.3f} |"
        )
    for title, frames in (
        ("ok in A, failed in B", s["ok_to_failed"]),
        ("failed in A, ok in B", s["failed_to_ok"]),
    ):
        if frames:
            shown = ", ".join(map(str, frames[:50])) + (" …" if len(frames) > 50 else "")
            lines += ["", f"## Frames {title}", "", shown]
    if plot:
        lines += ["", "## Δθ per frame", "", f"![Δθ per frame]({plot})"]
    return "\n".join(lines) + "\n"


def _plot(c: Comparison, path: Path) -> bool:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not np.isfinite(c.d_theta).any():
        return False
    fig, ax = plt.subplots(figsize=(9, 3.6), layout="constrained", dpi=110)  # laid out as saved
    for j, f in enumerate(FINGERS):
        ax.plot(c.frames, c.d_theta[:, j], ".", ms=2.5, label=f)
    ax.set_xlabel("frame")
    ax.set_ylabel("Δθ = B − A (°)")
    ax.grid(alpha=0.3)
    ax.legend(
        ncols=6, loc="upper center", bbox_to_anchor=(0.5, -0.22), frameon=False
    )  # below: no data hidden
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def _html(md: str, png: Path | None) -> str:
    from markdown_it import MarkdownIt

    body = MarkdownIt("commonmark").enable("table").render(md)
    if png is not None:  # self-contained: the plot inline
        data = base64.b64encode(png.read_bytes()).decode()
        body = body.replace(f'src="{png.name}"', f'src="data:image/png;base64,{data}"')
    style = "body{font-family:sans-serif;max-width:60em;margin:2em auto}table{border-collapse:collapse}" + (
        "td,th{border:1px solid #ccc;padding:.2em .5em;text-align:right}"
    )
    return f"<!doctype html><html><head><meta charset='utf-8'><title>softhand compare</title><style>{style}</style></head><body>{body}</body></html>\n"


def _recording(c: Comparison, path: Path) -> None:
    import rerun as rr

    rec = rr.RecordingStream("softhand-compare")
    rec.save(str(path))
    colours = {"a": [60, 130, 230], "b": [235, 120, 40]}
    for i, frame in enumerate(c.frames):
        rec.set_time("frame", sequence=int(frame))
        for side, theta, tips in (("a", c.theta_a, c.tips_a), ("b", c.theta_b, c.tips_b)):
            for j, f in enumerate(FINGERS):
                if np.isfinite(theta[i, j]):
                    rec.log(f"{side}/theta_deg/{f}", rr.Scalars(float(theta[i, j])))
            ok = np.isfinite(tips[i]).all(axis=1)
            rec.log(
                f"hand/{side}/tips",
                rr.Points3D(
                    tips[i][ok],
                    colors=[colours[side]],
                    radii=2.0,
                    labels=[f for f, k in zip(FINGERS, ok, strict=True) if k],
                ),
            )
    rec.flush(timeout_sec=30.0)
    rec.disconnect()


def write(c: Comparison, out: Path) -> dict[str, Path]:
    """Every file into ``out``; returns them by name."""
    out.mkdir(parents=True, exist_ok=True)
    paths = {k: out / f"compare.{k}" for k in ("json", "md", "html", "rrd")}
    png = out / "theta_diff.png"
    has_plot = _plot(c, png)
    paths["json"].write_text(json.dumps(c.summary(), indent=2) + "\n", encoding="utf-8")
    md = markdown(c, png.name if has_plot else None)
    paths["md"].write_text(md, encoding="utf-8")
    paths["html"].write_text(_html(md, png if has_plot else None), encoding="utf-8")
    _recording(c, paths["rrd"])
    if has_plot:
        paths["png"] = png
    return paths


__all__ = ["markdown", "write"]

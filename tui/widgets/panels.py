"""Figure panels of the live view: the control loop and its link, the camera and the reconstruction."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from rich.table import Table
from rich.text import Text
from textual.widgets import Static

from kinematics.names import FINGERS
from tui.model import LiveModel

#: Width of the label column: fixed, so the values do not move when one of them gains a digit.
LABEL_WIDTH = 14
#: Longest error text shown; it wraps over as many lines as it needs, up to this.
MAX_MESSAGE = 240


def _message(text: Any, style: str) -> Text:
    """An error or failure message, whole (up to :data:`MAX_MESSAGE`), wrapped inside the panel."""
    text = str(text)
    return Text(text if len(text) <= MAX_MESSAGE else text[: MAX_MESSAGE - 1] + "…", style=style)


def _num(value: Any, spec: str) -> str:
    if value is None:
        return "—"
    try:
        number = float(value)
    except (TypeError, ValueError):
        return str(value)
    return "—" if math.isnan(number) else format(number, spec)


class _Figures(Static):
    """A two-column table of figures that redraws only when a figure changed, and lays out again only
    when the number of rows changed (a layout pass over the whole screen is the costly part)."""

    _rows: tuple = ()

    def _put(self, rows: list[tuple[str, str | Text]]) -> None:
        key = tuple((label, str(value)) for label, value in rows)
        if key == self._rows:
            return
        relayout = len(key) != len(self._rows)
        self._rows = key
        # the whole panel's width, the labels in a fixed column: values stay put as they change
        table = Table.grid(padding=(0, 1), expand=True)
        table.add_column(style="bold", no_wrap=True, width=LABEL_WIDTH)
        table.add_column(justify="right", ratio=1, overflow="fold")
        for label, value in rows:
            table.add_row(label, value)
        self.update(table, layout=relayout)


class LinkPanel(_Figures):
    """Cycle rate, cycles, late cycles, cycles within 1 ms of schedule, skipped cycles, the worst gap; the
    link's state, transactions, errors and latency."""

    def show(self, model: LiveModel) -> None:
        st, link = model.stats, model.link
        rows: list[tuple[str, str | Text]] = []
        rows.append(("cycle rate", f"{_num(st.get('cycle_rate_hz'), '.1f')} Hz"))
        rows.append(("cycles", _num(st.get("cycles"), ".0f")))
        rows.append(("late cycles", _num(st.get("late_cycles"), ".0f")))
        # the loop's timing in this trial: on schedule, skipped cycles, the longest gap between two
        within = st.get("within_1ms")
        rows.append(("within 1 ms", "—" if within is None else f"{within * 100:.1f} %"))
        skipped = st.get("overruns")
        rows.append(("skipped", Text(_num(skipped, ".0f"), style="bold yellow" if skipped else "")))
        rows.append(("worst gap", f"{_num(st.get('worst_gap_ms'), '.1f')} ms"))
        rows.append(("link", str(link.get("state", "—"))))
        rows.append(("transactions", _num(link.get("transactions"), ".0f")))
        errors = model.link_errors()
        rows.append(("link errors", Text(str(errors), style="bold red" if errors else "")))
        rows.append(("retries", _num(link.get("retries"), ".0f")))
        lat = link.get("latency_ms") or {}
        rows.append(("latency p50/99", f"{_num(lat.get('p50'), '.1f')}/{_num(lat.get('p99'), '.1f')} ms"))
        if link.get("last_error"):
            rows.append(("last error", _message(link["last_error"], "red")))
        self._put(rows)


class VisionPanel(_Figures):
    """Camera fps, reconstruction rate, frames dropped (the reconstruction was busy) and failed (no pose)
    apart, latency and the latest θ per finger, degrees."""

    def show(self, model: LiveModel) -> None:
        st = model.stats
        rows: list[tuple[str, str | Text]] = []
        rows.append(("camera", f"{_num(st.get('fps'), '.1f')} fps"))
        rows.append(("frames", _num(st.get("frames", model.frames or None), ".0f")))
        rate = model.reconstruction_rate()
        rows.append(("reconstructed", "—" if math.isnan(rate) else f"{rate * 100:.0f} %"))
        dropped = st.get("dropped_frames")
        busy = f"{_num(dropped, '.0f')} busy" if dropped is not None else "—"
        rows.append(("dropped", Text(busy, style="bold yellow" if dropped else "")))
        failed = model.frames_failed
        rows.append(("failed", Text(f"{failed} no pose", style="bold yellow" if failed else "")))
        rows.append(("latency", f"{_num(model.latency_ms, '.0f')} ms"))
        angles = [f"{f} {_num(t, '+5.1f')}" for f, t in zip(FINGERS, model.theta_deg, strict=True)]
        rows.append(("θ deg", " ".join(angles[:3])))
        rows.append(("", " ".join(angles[3:])))
        targets = model.angle_targets_deg
        if np.isfinite(targets).any():  # angle control: each target beside its reconstructed θ
            pairs = [
                f"{f} {_num(t, '+5.1f')}→{_num(m, '+5.1f')}"
                for f, t, m in zip(FINGERS, targets, model.theta_deg, strict=True)
                if math.isfinite(t)
            ]
            rows.append(("θ target→meas", " ".join(pairs[:2])))
            for k in range(2, len(pairs), 2):
                rows.append(("", " ".join(pairs[k : k + 2])))
        if model.last_failure:
            rows.append(("last failure", _message(model.last_failure, "yellow")))
        self._put(rows)

"""Figure panels of the live view: the control loop and its link, the camera and the reconstruction."""

from __future__ import annotations

import math
from typing import Any

from rich.table import Table
from rich.text import Text
from textual.widgets import Static

from kinematics.names import FINGERS
from tui.model import LiveModel


def _num(value: Any, spec: str) -> str:
    if value is None:
        return "—"
    try:
        number = float(value)
    except (TypeError, ValueError):
        return str(value)
    return "—" if math.isnan(number) else format(number, spec)


def _grid() -> Table:
    table = Table.grid(padding=(0, 1))
    table.add_column(style="bold", no_wrap=True)
    table.add_column(justify="right", no_wrap=True)
    return table


class LinkPanel(Static):
    """Cycle rate, cycles, late cycles; the link's state, transactions, errors and latency."""

    def show(self, model: LiveModel) -> None:
        st, link = model.stats, model.link
        table = _grid()
        table.add_row("cycle rate", f"{_num(st.get('cycle_rate_hz'), '.1f')} Hz")
        table.add_row("cycles", _num(st.get("cycles"), ".0f"))
        table.add_row("late cycles", _num(st.get("late_cycles"), ".0f"))
        table.add_row("link", str(link.get("state", "—")))
        table.add_row("transactions", _num(link.get("transactions"), ".0f"))
        errors = model.link_errors()
        table.add_row("link errors", Text(str(errors), style="bold red" if errors else ""))
        table.add_row("retries", _num(link.get("retries"), ".0f"))
        lat = link.get("latency_ms") or {}
        table.add_row("latency p50/p99", f"{_num(lat.get('p50'), '.1f')}/{_num(lat.get('p99'), '.1f')} ms")
        if link.get("last_error"):
            table.add_row("last error", Text(str(link["last_error"])[:40], style="red"))
        self.update(table)


class VisionPanel(Static):
    """Camera fps, reconstruction rate, dropped frames, latency and the latest θ per finger, degrees."""

    def show(self, model: LiveModel) -> None:
        st = model.stats
        table = _grid()
        table.add_row("camera", f"{_num(st.get('fps'), '.1f')} fps")
        table.add_row("frames", _num(st.get("frames", model.frames or None), ".0f"))
        rate = model.reconstruction_rate()
        table.add_row("reconstructed", "—" if math.isnan(rate) else f"{rate * 100:.0f} %")
        dropped = st.get("dropped_frames")
        table.add_row("dropped", Text(_num(dropped, ".0f"), style="bold yellow" if dropped else ""))
        table.add_row("latency", f"{_num(model.latency_ms, '.0f')} ms")
        angles = [f"{f} {_num(t, '+5.1f')}" for f, t in zip(FINGERS, model.theta_deg, strict=True)]
        table.add_row("θ deg", "  ".join(angles[:3]))
        table.add_row("", "  ".join(angles[3:]))
        if model.last_failure:
            table.add_row("last failure", Text(model.last_failure[:40], style="yellow"))
        self.update(table)

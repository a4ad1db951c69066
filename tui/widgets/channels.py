"""A row per channel F1..F6, P1..P3: setpoint, measured pressure, valve output, limits, a gauge and a trace.

The whole table is one widget that renders one Rich table (Textual's Bar and Sparkline renderables in
its cells): at 20 redraws a second, dozens of small widgets would cost more than the rest of the UI.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from rich.color import Color
from rich.table import Table
from rich.text import Text
from textual.renderables.bar import Bar
from textual.renderables.sparkline import Sparkline
from textual.widget import Widget

from kinematics.names import CHANNELS

COLUMNS = ("ch", "set kPa", "meas kPa", "valve", "limits kPa", "gauge (0 → measured)", "last 10 s")
#: Widths of the fixed columns; the gauge and the trace share the rest.
FIXED = (3, 8, 8, 6, 11)
#: A reading within this fraction of its limit (on its side of zero) is drawn as near the limit.
NEAR_LIMIT = 0.9
#: The trace's colour (the height already shows the value; one style per row keeps redraws cheap).
TRACE_LOW = TRACE_HIGH = Color.parse("#e9c46a")  # one colour: fewer distinct styles to draw


def fmt(value: float, spec: str = "7.1f") -> str:
    """A number for the table, ``—`` when unknown (NaN)."""
    return "—" if value is None or math.isnan(value) else format(value, spec)


def gauge(kpa: float, p_min: float, p_max: float, width: int) -> Bar:
    """A bar across ``[p_min, p_max]`` kPa lit from 0 to ``kpa`` (left of 0 is suction)."""
    if math.isnan(kpa):
        return Bar((0, 0), width=width)
    span = p_max - p_min

    def pos(value: float) -> float:
        return (min(max(value, p_min), p_max) - p_min) / span * width

    zero, here = pos(0.0), pos(kpa)
    limit = p_max if kpa >= 0 else p_min
    near = limit != 0 and kpa / limit >= NEAR_LIMIT
    style = "bold red" if near else ("dodger_blue1" if kpa < 0 else "green3")
    return Bar((min(zero, here), max(zero, here)), highlight_style=style, width=width)


class ChannelTable(Widget):
    """The nine channels. :meth:`show` takes the latest values and redraws once."""

    DEFAULT_CSS = "ChannelTable { height: 11; }"

    def __init__(self, limits: dict[str, tuple[float, float]], **kwargs) -> None:
        """``limits``: channel name → (p_min_kpa, p_max_kpa)."""
        super().__init__(**kwargs)
        self.limits = limits
        nan = np.full(len(CHANNELS), np.nan)
        self.setpoints, self.pressures, self.outputs = nan, nan.copy(), nan.copy()
        self.history: dict[str, list[float]] = {c: [] for c in CHANNELS}

    def show(
        self,
        setpoints: Sequence[float],
        pressures: Sequence[float],
        outputs: Sequence[float],
        history: dict[str, Sequence[float]],
    ) -> None:
        """Latest values, (9,) kPa (outputs in the valve's units), and each channel's recent pressures."""
        self.setpoints = np.asarray(setpoints, dtype=float)
        self.pressures = np.asarray(pressures, dtype=float)
        self.outputs = np.asarray(outputs, dtype=float)
        self.history = {c: list(history.get(c, ())) for c in CHANNELS}
        self.refresh()

    def render(self) -> Table:
        free = max(self.size.width - sum(FIXED) - 2 * len(COLUMNS), 10)
        trace_w = min(free // 2, 30)
        bar_w = free - trace_w
        table = Table(box=None, padding=(0, 1), show_edge=False, header_style="bold dim", expand=False)
        for title, width in zip(COLUMNS, (*FIXED, bar_w, trace_w), strict=True):
            table.add_column(title, width=width, no_wrap=True, justify="left" if width == 3 else "right")
        for i, name in enumerate(CHANNELS):
            lo, hi = self.limits[name]
            data = self.history[name]
            trace = Sparkline(data, width=trace_w, min_color=TRACE_LOW, max_color=TRACE_HIGH)
            table.add_row(
                Text(name, style="bold"),
                fmt(self.setpoints[i]),
                fmt(self.pressures[i]),
                fmt(self.outputs[i], "+.2f"),
                f"{lo:.0f} … {hi:.0f}",
                gauge(float(self.pressures[i]), lo, hi, bar_w),
                trace if data else Text(""),
            )
        return table

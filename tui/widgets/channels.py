"""A row per channel F1..F6, P1..P3: setpoint, measured pressure, valve output, limits, a gauge and a trace."""

from __future__ import annotations

import math
from collections.abc import Sequence

from rich.text import Text
from textual.app import ComposeResult
from textual.containers import Grid
from textual.reactive import reactive
from textual.renderables.bar import Bar
from textual.widget import Widget
from textual.widgets import Label, Sparkline, Static

from kinematics.names import CHANNELS

COLUMNS = ("ch", "set kPa", "meas kPa", "valve", "limits kPa", "pressure within limits", "last 10 s")
#: Within this fraction of a limit's distance from zero a reading is shown as near the limit.
NEAR_LIMIT = 0.9


def fmt(value: float, spec: str = "7.1f") -> str:
    """A number for the table, ``—`` when unknown (NaN)."""
    return "—".rjust(len(format(0.0, spec))) if value is None or math.isnan(value) else format(value, spec)


class PressureGauge(Widget):
    """A bar across ``[p_min, p_max]`` kPa, lit from 0 to the measured pressure (left of 0 is suction)."""

    DEFAULT_CSS = "PressureGauge { height: 1; }"
    kpa: reactive[float] = reactive(math.nan)

    def __init__(self, p_min: float, p_max: float, **kwargs) -> None:
        super().__init__(**kwargs)
        self.p_min, self.p_max = float(p_min), float(p_max)

    def render(self) -> Bar:
        width = max(self.size.width, 1)
        span = self.p_max - self.p_min
        pos = lambda kpa: (min(max(kpa, self.p_min), self.p_max) - self.p_min) / span * width  # noqa: E731
        if math.isnan(self.kpa):
            return Bar((0, 0), width=width)
        zero, here = pos(0.0), pos(self.kpa)
        limit = self.p_max if self.kpa >= 0 else self.p_min
        near = limit != 0 and self.kpa / limit >= NEAR_LIMIT
        style = "bold red" if near else ("dodger_blue1" if self.kpa < 0 else "green3")
        return Bar((min(zero, here), max(zero, here)), highlight_style=style, width=width)


class ChannelTable(Widget):
    """The nine channels. :meth:`show` takes the latest values; widgets redraw only where text changed."""

    def __init__(self, limits: dict[str, tuple[float, float]], **kwargs) -> None:
        """``limits``: channel name → (p_min_kpa, p_max_kpa)."""
        super().__init__(**kwargs)
        self.limits = limits
        self._cells: dict[tuple[str, str], Static] = {}
        self._text: dict[tuple[str, str], str] = {}
        self._gauges: dict[str, PressureGauge] = {}
        self._traces: dict[str, Sparkline] = {}

    def compose(self) -> ComposeResult:
        with Grid(id="channel-grid"):
            for title in COLUMNS:
                yield Label(title, classes="column-title")
            for name in CHANNELS:
                lo, hi = self.limits[name]
                yield Label(name, classes="channel-name")
                for key in ("set", "meas", "out"):
                    cell = Static(fmt(math.nan), classes=f"cell {key}")
                    self._cells[(name, key)] = cell
                    yield cell
                yield Label(f"{lo:6.0f} … {hi:4.0f}", classes="cell limits")
                self._gauges[name] = PressureGauge(lo, hi, id=f"gauge-{name}")
                self._traces[name] = Sparkline([], id=f"trace-{name}", classes="trace")
                yield self._gauges[name]
                yield self._traces[name]

    def show(
        self,
        setpoints: Sequence[float],
        pressures: Sequence[float],
        outputs: Sequence[float],
        history: dict[str, Sequence[float]],
    ) -> None:
        for i, name in enumerate(CHANNELS):
            for key, value, spec in (
                ("set", setpoints[i], "7.1f"),
                ("meas", pressures[i], "7.1f"),
                ("out", outputs[i], "+6.2f"),
            ):
                text = fmt(float(value), spec)
                if self._text.get((name, key)) != text:
                    self._text[(name, key)] = text
                    self._cells[(name, key)].update(Text(text))
            kpa = float(pressures[i])
            gauge = self._gauges[name]
            if not (kpa == gauge.kpa or (math.isnan(kpa) and math.isnan(gauge.kpa))):
                gauge.kpa = kpa
            data = list(history.get(name, ()))
            if data != (self._traces[name].data or []):
                self._traces[name].data = data

"""A row per channel F1..F6, P1..P3: setpoint, measured pressure, valve output, limits, a gauge and a trace.

The whole table is one widget drawn through Textual's line API, a strip of styled segments per line, with
the gauge and the trace drawn as characters: at 20 redraws a second, dozens of small widgets (or a rich
Table of Textual's Bar and Sparkline renderables) cost more than the rest of the UI together, and so did one
rich Text per redraw, which Textual converted, wrapped and formatted again each time (a third of a core with
the rig idle, against 6 % for the rest of the UI).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache

import numpy as np
from rich.segment import Segment
from rich.style import Style
from rich.text import Text
from textual.strip import Strip
from textual.widget import Widget

from kinematics.names import CHANNELS

COLUMNS = ("ch", "set kPa", "meas kPa", "valve", "limits kPa", "gauge (0 → measured)", "last 10 s")
#: Widths of the fixed columns; the gauge and the trace share the rest.
FIXED = (3, 8, 8, 6, 11)
#: Below this many cells for the gauge and the trace together, the limits column gives its room to them
#: (the limits are in the trial picker and the manual dialog too).
MIN_FREE = 30
#: A reading within this fraction of its limit (on its side of zero) is drawn as near the limit.
NEAR_LIMIT = 0.9
#: The trace's colour (its height already shows the value).
TRACE_STYLE = "#e9c46a"
#: The smallest range a trace is scaled to, kPa: sensor noise of a few tenths of a kPa stays a flat line
#: instead of filling the whole height.
MIN_TRACE_SPAN_KPA = 5.0
#: The gauge's glyphs: the lit part is drawn heavier near a limit, so it reads without colour too.
LIT, LIT_NEAR_LIMIT = "━", "█"


def fmt(value: float, spec: str = "7.1f") -> str:
    """A number for the table, ``—`` when unknown (NaN)."""
    return "—" if value is None or math.isnan(value) else format(value, spec)


BARS = "▁▂▃▄▅▆▇█"


#: A row of the table: its pieces of text, each with a rich style definition ("" for none).
Pieces = list[tuple[str, str]]


def gauge_pieces(kpa: float, p_min: float, p_max: float, width: int) -> Pieces:
    """A bar across ``[p_min, p_max]`` kPa lit from 0 to ``kpa`` (left of 0 is suction), as Textual's
    ``Bar`` draws it but in whole cells, so a row is a few pieces rather than a renderable per cell."""
    if math.isnan(kpa):
        return [(LIT * width, "grey37")]
    span = p_max - p_min

    def pos(value: float) -> int:
        return round((min(max(value, p_min), p_max) - p_min) / span * width)

    lo, hi = sorted((pos(0.0), pos(kpa)))
    hi = min(max(hi, lo + 1), width)
    limit = p_max if kpa >= 0 else p_min
    near = limit != 0 and kpa / limit >= NEAR_LIMIT
    style = "bold red" if near else ("dodger_blue1" if kpa < 0 else "green3")
    lit = LIT_NEAR_LIMIT if near else LIT
    return [(LIT * lo, "grey37"), (lit * (hi - lo), style), (LIT * (width - hi), "grey37")]


def gauge(kpa: float, p_min: float, p_max: float, width: int) -> Text:
    """:func:`gauge_pieces` as one rich Text."""
    return _text([gauge_pieces(kpa, p_min, p_max, width)])


def _text(rows: list[Pieces]) -> Text:
    out = Text(no_wrap=True, overflow="crop")
    for i, row in enumerate(rows):
        if i:
            out.append("\n")
        for piece, style in row:
            out.append(piece, style)
    return out


@lru_cache(maxsize=64)
def _rich_style(base: Style, spec: str) -> Style:
    return base + Style.parse(spec) if spec else base


def trace(values: Sequence[float], width: int, min_span: float = MIN_TRACE_SPAN_KPA) -> str:
    """A sparkline of ``values`` in ``width`` cells: each cell the largest value of its share, scaled
    between the smallest and the largest value (as Textual's Sparkline does), over at least ``min_span``
    (kPa) so that noise does not look like a signal."""
    data = np.asarray(values, dtype=float)
    if data.size == 0 or width <= 0:
        return ""
    # the cells of np.array_split (the first n % k one value longer), their maxima in one reduceat: this
    # runs for nine channels at every redraw, 20 times a second
    k = min(width, data.size)
    size, extra = divmod(data.size, k)
    starts = np.arange(k) * size + np.minimum(np.arange(k), extra)
    buckets = np.maximum.reduceat(data, starts)
    lo, hi = float(data.min()), float(data.max())
    extent = max(hi - lo, min_span) or 1.0
    top = len(BARS) - 1
    levels = np.minimum(((buckets - lo) / extent * top).astype(np.int64), top)
    return "".join(BARS[i] for i in levels.tolist())


class ChannelTable(Widget):
    """The nine channels. :meth:`show` takes the latest values and redraws once."""

    DEFAULT_CSS = "ChannelTable { height: 10; }"

    def __init__(self, limits: dict[str, tuple[float, float]], **kwargs) -> None:
        """``limits``: channel name → (p_min_kpa, p_max_kpa)."""
        super().__init__(**kwargs)
        self.limits = limits
        nan = np.full(len(CHANNELS), np.nan)
        self.setpoints, self.pressures, self.outputs = nan, nan.copy(), nan.copy()
        self.history: dict[str, list[float]] = {c: [] for c in CHANNELS}
        self._strips: list[Strip] | None = None
        self._strips_width = -1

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
        self._strips = None
        self.refresh()

    def rows(self, width: int) -> list[Pieces]:
        """The table at ``width`` cells: the header, then a row per channel."""
        free = max(width - sum(FIXED) - len(COLUMNS), 10)
        with_limits = free >= MIN_FREE
        if not with_limits:
            free += FIXED[4] + 1
        trace_w = min(free // 2, 30)
        bar_w = free - trace_w - 1
        columns = [(t, w) for t, w in zip(COLUMNS, (*FIXED, bar_w, trace_w), strict=True)]
        if not with_limits:
            del columns[4]
        header: Pieces = []
        for title, w in columns:
            title = title if len(title) <= w else title.split(" (")[0][:w]
            header.append((title.ljust(w) if w == 3 else title.rjust(w), "bold dim"))
            header.append((" ", ""))
        rows = [header]
        for i, name in enumerate(CHANNELS):
            lo, hi = self.limits[name]
            row: Pieces = [(name.ljust(FIXED[0]), "bold")]
            for value, spec, w in (
                (self.setpoints[i], "7.1f", FIXED[1]),
                (self.pressures[i], "7.1f", FIXED[2]),
                (self.outputs[i], "+.2f", FIXED[3]),
            ):
                row.append((" " + fmt(value, spec).rjust(w), ""))
            row.append((" " + f"{lo:.0f} … {hi:.0f}".rjust(FIXED[4]) + "  " if with_limits else "  ", ""))
            row.extend(gauge_pieces(float(self.pressures[i]), lo, hi, bar_w))
            row.append((" " + trace(self.history[name], trace_w).rjust(trace_w), TRACE_STYLE))
            rows.append(row)
        return rows

    def render(self) -> Text:
        """The table as one rich Text (what :meth:`render_line` draws, for a caller that wants text)."""
        return _text(self.rows(self.size.width))

    def render_line(self, y: int) -> Strip:
        """Line ``y`` of the table; the strips are built once per :meth:`show` (or resize) for all lines."""
        width = self.size.width
        if self._strips is None or self._strips_width != width:
            self._strips = self._build_strips(width)
            self._strips_width = width
        if y < len(self._strips):
            return self._strips[y]
        return Strip.blank(width, self.visual_style.rich_style)

    def _build_strips(self, width: int) -> list[Strip]:
        base = self.visual_style.rich_style
        return [
            Strip(
                [Segment(piece, _rich_style(base, spec)) for piece, spec in row if piece]
            ).adjust_cell_length(width, base)
            for row in self.rows(width)
        ]

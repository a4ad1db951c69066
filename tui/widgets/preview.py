"""The planned pressure profile of a trial, one sparkline per channel, with its range in kPa."""

from __future__ import annotations

from textual.app import ComposeResult
from textual.containers import Grid
from textual.widget import Widget
from textual.widgets import Label, Sparkline

from kinematics.names import CHANNELS
from tui.trials import TrialEntry


class ProfilePreview(Widget):
    """Shows :meth:`TrialEntry.profile` of every channel; a flat channel reads as its one value."""

    def compose(self) -> ComposeResult:
        with Grid(id="preview-grid"):
            for name in CHANNELS:
                yield Label(name, classes="channel-name")
                yield Sparkline([], id=f"plan-{name}", classes="plan")
                yield Label("", id=f"range-{name}", classes="plan-range")

    def show(self, entry: TrialEntry | None) -> None:
        self.display = entry is not None and entry.timeline is not None
        for name in CHANNELS:
            data = entry.profile(name) if entry is not None else []
            self.query_one(f"#plan-{name}", Sparkline).data = data
            label = self.query_one(f"#range-{name}", Label)
            if not data:
                label.update("")
            elif min(data) == max(data):
                label.update(f"{data[0] + 0.0:6.1f} kPa")  # + 0.0: no "-0.0"
            else:
                label.update(f"{min(data) + 0.0:6.1f} … {max(data) + 0.0:6.1f} kPa")

"""The runner's state in a banner that cannot be missed: colour by state, FAULT larger and with its reason."""

from __future__ import annotations

from rich.text import Text
from textual.reactive import reactive
from textual.widgets import Static

#: What the operator should do next, per state.
HINTS: dict[str, str] = {
    "IDLE": "pick a trial (t) or set a channel by hand (m)",
    "ARMED": "press s to start",
    "RUNNING": "p pause · a abort · space E-STOP",
    "PAUSED": "p resume · a abort · space E-STOP",
    "DONE": "trial finished · r opens the recording",
    "ABORTED": "aborted and vented · r opens the recording",
    "FAULT": "vented and latched · fix the cause, then c to clear",
    "CONNECTING": "opening the rig …",
    "OFFLINE": "not connected to the rig",
}


class StateBanner(Static):
    """Shows ``state`` (a runner state name, or CONNECTING / OFFLINE) with ``reason`` and ``detail``.

    The CSS class ``-<state>`` (``-fault``, ``-running`` …) sets colour and height in ``app.tcss``.
    """

    state: reactive[str] = reactive("CONNECTING")
    reason: reactive[str] = reactive("")
    detail: reactive[str] = reactive("")

    def watch_state(self, old: str, new: str) -> None:
        self.remove_class(f"-{old.lower()}")
        self.add_class(f"-{new.lower()}")

    def on_mount(self) -> None:
        self.add_class(f"-{self.state.lower()}")

    def show(self, state: str, reason: str = "", detail: str = "") -> None:
        """Set all three at once (one redraw)."""
        self.state, self.reason, self.detail = state, reason, detail

    def render(self) -> Text:
        title = "■ E-STOP / FAULT ■" if self.state == "FAULT" else self.state
        text = Text(title, style="bold")
        if self.reason:
            text.append(f"  {self.reason}")
        if self.detail:
            text.append(f"\n{self.detail}")
        hint = HINTS.get(self.state)
        if hint:
            text.append(f"\n{hint}", style="italic")
        text.justify = "center"
        return text

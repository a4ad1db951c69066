"""The live view: banner, channels, loop/link and camera figures, event log."""

from __future__ import annotations

from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.screen import Screen
from textual.widgets import Footer, Header, RichLog

from tui.model import TRIAL_CLOCK, LiveModel
from tui.widgets.banner import StateBanner
from tui.widgets.channels import ChannelTable
from tui.widgets.panels import LinkPanel, VisionPanel

LOG_STYLES = {"error": "bold red", "warning": "yellow", "state": "bold", "step": "cyan", "mark": "magenta"}
#: How each clock's time is drawn: the clock's name leads every line, trial time stands out
CLOCK_STYLES = {TRIAL_CLOCK: "bold", "session": "dim"}
#: The event log's title: what its two clocks count from
LOG_TITLE = "events · trial: s since the trial's start · session: s since the TUI started"


class LiveScreen(Screen[None]):
    """Everything the runner reports, redrawn from a :class:`LiveModel` by :meth:`show`."""

    def __init__(self, limits: dict[str, tuple[float, float]]) -> None:
        super().__init__(id="live")
        self.limits = limits

    def compose(self) -> ComposeResult:
        yield Header()
        yield StateBanner(id="banner")
        with Horizontal(id="live-body"):
            yield ChannelTable(self.limits, id="channels")
            with Vertical(id="figures"):
                yield LinkPanel(id="link", classes="panel")
                yield VisionPanel(id="vision", classes="panel")
        yield RichLog(id="log", max_lines=500, wrap=False, markup=False)
        yield Footer(show_command_palette=False)  # ctrl+p still opens it; the keys need the room

    def on_mount(self) -> None:
        self.query_one("#link").border_title = "control loop · link"
        self.query_one("#vision").border_title = "camera · reconstruction"
        self.query_one("#log").border_title = LOG_TITLE

    def show(self, model: LiveModel, banner: tuple[str, str, str], log_lines: list) -> None:
        self.query_one(StateBanner).show(*banner)
        self.query_one(ChannelTable).show(
            model.setpoints_kpa, model.pressures_kpa, model.outputs, model.history
        )
        self.query_one(LinkPanel).show(model)
        self.query_one(VisionPanel).show(model)
        log = self.query_one(RichLog)
        for line in log_lines:
            log.write(_log_text(line))


def _log_text(line):
    """``trial    12.34 s  text`` or ``session  75.10 s  text``: one clock per line, named."""
    from rich.text import Text

    text = Text(f"{line.clock:<7} {max(line.t_s, 0.0):8.2f} s  ", style=CLOCK_STYLES.get(line.clock, ""))
    text.append(line.text, style=LOG_STYLES.get(line.level, ""))
    return text

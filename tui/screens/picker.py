"""The trial picker: the trials of a folder, each one's description, duration, planned profile and errors."""

from __future__ import annotations

from typing import ClassVar

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.screen import Screen
from textual.widgets import Footer, Header, OptionList, Static
from textual.widgets.option_list import Option

from tui.trials import TrialEntry
from tui.widgets.banner import StateBanner
from tui.widgets.preview import ProfilePreview


class PickerScreen(Screen[TrialEntry | None]):
    """Lists ``entries``; Enter loads the highlighted trial (dismisses with it), Escape goes back.

    A trial with an error cannot be chosen: Enter shows why instead.
    """

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("enter", "choose", "Load trial", priority=False),
        Binding("escape", "back", "Back"),
    ]

    def __init__(self, entries: list[TrialEntry], folder: str) -> None:
        super().__init__(id="picker")
        self.entries = entries
        self.folder = folder

    def compose(self) -> ComposeResult:
        yield Header()
        yield StateBanner(id="picker-banner", classes="compact")
        with Horizontal(id="picker-body"):
            options = [Option(self._label(e), id=str(i)) for i, e in enumerate(self.entries)]
            yield OptionList(*options, id="trial-list")
            with Vertical(id="trial-details"):
                yield Static(id="trial-info")
                yield Static(id="trial-error")
                yield ProfilePreview(id="preview")
        yield Footer(show_command_palette=False)  # ctrl+p still opens it; the keys need the room

    def on_mount(self) -> None:
        trial_list = self.query_one(OptionList)
        trial_list.border_title = f"trials in {self.folder}"
        self.query_one("#trial-details").border_title = "planned pressure profile"
        if self.entries:
            trial_list.highlighted = 0
        else:
            self.query_one("#trial-info", Static).update(f"No trial files (*.toml) in {self.folder}.")
        trial_list.focus()

    @staticmethod
    def _label(entry: TrialEntry) -> Text:
        # only the marker is red: a whole red line read as "invalid" for every trial
        text = Text()
        text.append("✗ " if not entry.ok else "  ", style="bold red")
        text.append(entry.path.name)
        if entry.duration_s is not None:
            text.append(f"  {entry.duration_s:.1f} s", style="dim")
        return text

    @property
    def current(self) -> TrialEntry | None:
        index = self.query_one(OptionList).highlighted
        return None if index is None else self.entries[index]

    def on_option_list_option_highlighted(self, event: OptionList.OptionHighlighted) -> None:
        self._describe(self.entries[event.option_index])

    def on_option_list_option_selected(self, event: OptionList.OptionSelected) -> None:
        self.action_choose()

    def _describe(self, entry: TrialEntry) -> None:
        info = Text(entry.name, style="bold")
        if entry.description:
            info.append(f"\n{entry.description}")
        info.append(f"\nfile: {entry.path}", style="dim")
        if entry.duration_s is not None:
            info.append(f"\nduration: {entry.duration_s:.1f} s")
        steps = getattr(entry.trial, "steps", None)
        if steps is not None:
            info.append(f"   steps: {len(steps)}")
        for line in entry.angle_plan():
            info.append(f"\n{line}", style="cyan")
        self.query_one("#trial-info", Static).update(info)
        error = self.query_one("#trial-error", Static)
        error.update(Text(f"cannot run: {entry.error}", style="bold red") if entry.error else "")
        error.set_class(bool(entry.error), "-shown")
        self.query_one(ProfilePreview).show(entry)

    def action_choose(self) -> None:
        entry = self.current
        if entry is None:
            return
        if not entry.ok:
            self.notify(f"{entry.path.name} cannot run: {entry.error}", severity="error", timeout=6)
            return
        self.dismiss(entry)

    def action_back(self) -> None:
        self.dismiss(None)

    def show(self, model, banner: tuple[str, str, str], log_lines: list) -> None:
        self.query_one(StateBanner).show(*banner)

"""Dialogs: confirm quitting during a trial, and set one channel's pressure (or one finger's bending angle,
under angle control) by hand within its limits."""

from __future__ import annotations

from typing import ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.screen import ModalScreen
from textual.validation import Number
from textual.widgets import Button, Input, Label, Select

from kinematics.names import CHANNELS, FINGERS


class PressureInput(Input):
    """A number input that leaves the space bar to the app: space is the e-stop, even while typing."""

    def check_consume_key(self, key: str, character: str | None) -> bool:
        return key != "space" and super().check_consume_key(key, character)


class ConfirmQuit(ModalScreen[bool]):
    """Asks before leaving while a trial runs; leaving aborts the trial and vents the rig."""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("y", "answer(True)", "Yes, abort, vent and quit"),
        Binding("n,escape", "answer(False)", "No, keep running"),
    ]

    def __init__(self, state: str) -> None:
        super().__init__(id="confirm-quit")
        self.state = state

    def compose(self) -> ComposeResult:
        with Vertical(classes="dialog"):
            yield Label(f"A trial is {self.state}. Abort it, vent the rig and quit?", classes="question")
            with Horizontal(classes="buttons"):
                yield Button("Abort, vent, quit (y)", variant="error", id="yes")
                yield Button("Keep running (n)", variant="primary", id="no")

    def on_mount(self) -> None:
        self.query_one("#no", Button).focus()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        self.dismiss(event.button.id == "yes")

    def action_answer(self, yes: bool) -> None:
        self.dismiss(yes)


class ManualDialog(ModalScreen[tuple[str, float] | None]):
    """Pick a channel and a pressure; the value is checked against that channel's limits before it is sent.

    ``limits``: channel → (p_min_kpa, p_max_kpa). Dismisses with ``(channel, kpa)`` or ``None``.
    With ``angle`` True it picks a finger and a bending angle θ instead (``limits``: finger → its
    reachable range in degrees), for the manual angle mode.
    """

    BINDINGS: ClassVar[list[BindingType]] = [Binding("escape", "cancel", "Cancel")]

    def __init__(
        self, limits: dict[str, tuple[float, float]], channel: str = "F1", angle: bool = False
    ) -> None:
        super().__init__(id="manual-angle" if angle else "manual")
        self.limits = limits
        self.channel = channel
        self.angle = angle
        self.unit = "°" if angle else " kPa"

    def compose(self) -> ComposeResult:
        title = (
            "Manual angle mode: hold one finger at a bending angle θ (the law's feed-forward; trials close the loop)"
            if self.angle
            else "Manual mode: hold one channel at a pressure"
        )
        with Vertical(classes="dialog"):
            yield Label(title, classes="question")
            yield Select(
                [(c, c) for c in (FINGERS if self.angle else CHANNELS)],
                value=self.channel,
                allow_blank=False,
                id="manual-channel",
            )
            yield PressureInput(
                placeholder="degrees" if self.angle else "kPa",
                type="number",
                id="manual-kpa",
                validators=[self._validator()],
            )
            yield Label(self._hint(), id="manual-hint")
            with Horizontal(classes="buttons"):
                yield Button("Set (enter)", variant="warning", id="set")
                yield Button("Cancel (esc)", id="cancel")

    def on_mount(self) -> None:
        self.query_one(Input).focus()

    def _validator(self) -> Number:
        lo, hi = self.limits[self.channel]
        return Number(
            minimum=lo, maximum=hi, failure_description=f"{self.channel} takes {lo:g} … {hi:g}{self.unit}"
        )

    def _hint(self, error: str = "") -> str:
        lo, hi = self.limits[self.channel]
        where = "its reachable range" if self.angle else "the rig's limits"
        return error or f"{self.channel}: {lo:g} … {hi:g}{self.unit} ({where})"

    def on_select_changed(self, event: Select.Changed) -> None:
        self.channel = str(event.value)
        field = self.query_one(Input)
        field.validators = [self._validator()]
        self.query_one("#manual-hint", Label).update(self._hint())
        if field.value:
            field.validate(field.value)

    def _ask(self) -> str:
        return "enter an angle in degrees" if self.angle else "enter a pressure in kPa"

    def _submit(self) -> None:
        field = self.query_one(Input)
        result = field.validate(field.value)
        if not field.value or (result is not None and not result.is_valid):
            reasons = result.failure_descriptions if result is not None else []
            self.query_one("#manual-hint", Label).update(self._hint(f"✗ {'; '.join(reasons) or self._ask()}"))
            self.query_one("#manual-hint", Label).add_class("-error")
            return
        self.dismiss((self.channel, float(field.value)))

    def on_input_submitted(self, event: Input.Submitted) -> None:
        self._submit()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        if event.button.id == "set":
            self._submit()
        else:
            self.dismiss(None)

    def action_cancel(self) -> None:
        self.dismiss(None)

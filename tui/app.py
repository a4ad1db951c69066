"""softhand's terminal UI: pick a scripted grasp trial, run it, watch the rig live, stop it safely.

    app = SoftHandApp(rig_config, factory, Path("examples/trials"))
    app.run()

``factory`` (a :data:`tui.contract.RunnerFactory`) opens the rig and builds the runner; the app calls it
once in a worker thread, so a slow or failing connection never freezes the screen. The runner has its own
control-loop thread; the app drains the runner's event queue on a timer (:attr:`SoftHandApp.DRAIN_HZ`)
and sends commands through :class:`tui.commands.CommandThread`, so no device I/O happens on the UI thread.
The e-stop key (space) is an App-level priority binding: it works on every screen, dialogs included.
"""

from __future__ import annotations

import math
import queue
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, ClassVar

from textual import work
from textual.app import App
from textual.binding import Binding, BindingType
from textual.css.query import NoMatches
from textual.message import Message
from textual.screen import ModalScreen, Screen

from kinematics.names import CHANNELS, FINGERS
from tui.commands import CommandThread
from tui.contract import (
    ACTIVE_STATES,
    ARMED,
    ENDED_STATES,
    FAULT,
    IDLE,
    PAUSED,
    RUNNING,
    Connection,
    RunnerFactory,
    state_name,
)
from tui.errors import TuiError
from tui.model import LiveModel
from tui.screens.dialogs import ConfirmQuit, ManualDialog
from tui.screens.live import LiveScreen
from tui.screens.picker import PickerScreen
from tui.trials import TrialEntry, scan_trials
from tui.viewer import open_recording

#: Most events folded per timer tick; the rest wait for the next tick, so a flood cannot stall a redraw.
MAX_EVENTS_PER_TICK = 5000


class CommandDone(Message):
    """A runner call finished (``error`` is None) or failed; posted from the command thread."""

    def __init__(self, name: str, error: BaseException | None) -> None:
        super().__init__()
        self.name = name
        self.error = error


class ViewerExited(Message):
    """The rerun viewer exited with an error soon after it was started."""

    def __init__(self, code: int, tail: str) -> None:
        super().__init__()
        self.code = code
        self.tail = tail


def angle_ranges(rig_config: Any, laws: dict[str, Any] | None) -> dict[str, tuple[float, float]]:
    """Each finger's reachable θ range (degrees, rounded inward to 0.1°) on ``rig_config``."""
    from controller.trial import reachable_deg  # lazy: the controller's models

    out = {}
    for f in FINGERS:
        lo, hi, _ = reachable_deg(f, rig_config, laws)
        out[f] = (math.ceil(lo * 10) / 10, math.floor(hi * 10) / 10)
    return out


def _scan_with(laws: dict[str, Any]) -> Callable[[Path, Any], list[TrialEntry]]:
    """:func:`tui.trials.scan_trials` checking and planning angle steps on ``laws``."""

    def scan(folder: Path, rig_config: Any) -> list[TrialEntry]:
        from controller import load_trial, plan_timeline

        return scan_trials(
            folder,
            rig_config,
            load=lambda p: load_trial(p, rig_config, laws),
            plan=lambda trial, config: plan_timeline(trial, config, None, laws),
        )

    return scan


class SoftHandApp(App[int]):
    """The rig's operator console. See the module docstring for threads; ``app.tcss`` for looks."""

    CSS_PATH = Path(__file__).with_name("app.tcss")
    TITLE = "softhand"
    DRAIN_HZ = 20.0
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("space", "estop", "E-STOP", priority=True, key_display="space"),
        Binding("s", "start", "Start"),
        Binding("p", "pause", "Pause"),
        Binding("a", "abort", "Abort"),
        Binding("c", "clear_fault", "Clear"),
        Binding("m", "manual", "Manual"),
        Binding("g", "manual_angle", "Angle"),
        Binding("t", "trials", "Trials"),
        Binding("r", "rerun", "Rerun"),
        Binding("q", "quit", "Quit"),
    ]

    def __init__(
        self,
        rig_config: Any,
        factory: RunnerFactory,
        trials_dir: Path,
        *,
        viewer: Sequence[str] | None = None,
        open_picker: bool = True,
        scan: Callable[[Path, Any], list[TrialEntry]] = scan_trials,
        laws: dict[str, Any] | None = None,
    ) -> None:
        """``rig_config``: the rig's :class:`hal.RigConfig` (limits, name); ``viewer``: the command that
        opens a recording (default: ``rerun``); ``open_picker``: show the trial picker at start;
        ``scan``: lists a trial folder (default :func:`tui.trials.scan_trials`, the controller's loader);
        ``laws``: the angle controller's pressure → angle laws by channel (None: the nominal ones), for
        the fingers' reachable ranges and the trials' checks."""
        super().__init__()
        self.rig_config = rig_config
        self.sub_title = f"{rig_config.name} · {rig_config.transport.describe()}"
        self.factory = factory
        self.trials_dir = Path(trials_dir)
        self.viewer = viewer
        self.open_picker = open_picker
        self.scan = scan if laws is None or scan is not scan_trials else _scan_with(laws)
        self.angle_ranges = angle_ranges(rig_config, laws)
        self.limits = {
            c: (rig_config.channel(c).p_min_kpa, rig_config.channel(c).p_max_kpa) for c in CHANNELS
        }
        self.model = LiveModel()
        self.connection: Connection | None = None
        self.connect_error: str = ""
        self.entries: list[TrialEntry] = []
        self.trial_name = ""
        self.ticks = 0  # timer ticks so far (the benchmark's redraw count)
        self._queue: queue.Queue[Any] | None = None
        self._shown_key: tuple[int, int, int] | None = None
        self._shown_state = ""
        self._leaving = False
        self._rig_closed = threading.Event()
        self.commands = CommandThread(lambda name, error: self.post_message(CommandDone(name, error)))

    # -- start-up ---------------------------------------------------------------------------------------
    def on_mount(self) -> None:
        self.push_screen(LiveScreen(self.limits))
        self.set_interval(1.0 / self.DRAIN_HZ, self._tick)
        self._redraw(force=True)
        self._connect()
        if self.open_picker:
            self._scan_and_pick()

    @work(thread=True, exclusive=True, group="connect", exit_on_error=False)
    def _connect(self) -> None:
        try:
            connection = self.factory()
            connection.runner.start_loop()
            events = connection.runner.subscribe()
            state = state_name(connection.runner.state)
        except Exception as exc:  # shown in the banner: the operator must see why there is no rig
            self.call_from_thread(self._offline, f"{type(exc).__name__}: {exc}")
            return
        self.call_from_thread(self._online, connection, events, state)

    def _online(self, connection: Connection, events: queue.Queue[Any], state: str) -> None:
        self.connection = connection
        self._queue = events
        self.model.state = state
        self.model.version += 1
        if self._leaving:  # the operator quit while we were connecting
            self._close_and_exit()
        self._redraw()

    def _offline(self, reason: str) -> None:
        self.connect_error = reason
        self.model.version += 1
        self.notify(f"cannot open the rig: {reason}", severity="error", timeout=10)
        self._redraw()

    @work(thread=True, exclusive=True, group="trials", exit_on_error=False)
    def _scan_and_pick(self) -> None:
        try:
            entries = self.scan(self.trials_dir, self.rig_config)
        except Exception as exc:
            self.call_from_thread(self.notify, f"cannot read trials: {exc}", severity="error")
            return
        self.call_from_thread(self._show_picker, entries)

    def _show_picker(self, entries: list[TrialEntry]) -> None:
        self.entries = entries
        if isinstance(self.screen, PickerScreen) or self._leaving:
            return
        self.push_screen(PickerScreen(entries, str(self.trials_dir)), self._picked)
        self._redraw(force=True)

    def _picked(self, entry: TrialEntry | None) -> None:
        if entry is None:
            return
        runner = self._runner("load a trial")
        if runner is None:
            return
        if self.model.state in ACTIVE_STATES:
            self.notify("a trial is running: abort it (a) before loading another", severity="warning")
            return
        self.trial_name = entry.name
        self.commands.submit(f"load {entry.path.name}", lambda: runner.load(entry.trial))

    # -- the timer: drain events, redraw ----------------------------------------------------------------
    def _tick(self) -> None:
        self.ticks += 1
        q = self._queue
        if q is not None:
            for _ in range(MAX_EVENTS_PER_TICK):
                try:
                    event = q.get_nowait()
                except queue.Empty:
                    break
                self.model.apply(event)
        self._redraw()

    def banner(self) -> tuple[str, str, str]:
        """(state, reason, detail) for the banners."""
        if self.connection is None:
            if self.connect_error:
                return "OFFLINE", self.connect_error, ""
            return "CONNECTING", "", ""
        m = self.model
        reason = m.fault_reason if m.state == FAULT else (m.reason if m.state != RUNNING else "")
        parts = [self.trial_name] if self.trial_name and m.state != IDLE else []
        if m.step:
            parts.append(m.step)
        if m.state in ACTIVE_STATES:
            parts.append(f"t = {m.t_s:.1f} s")
        run_dir = getattr(self.connection.runner, "run_dir", None)
        if run_dir is not None and (m.state in ENDED_STATES or (m.state == FAULT and m.fault_ended_trial)):
            parts.append(f"run saved in {banner_path(run_dir)}")
        if self._leaving:
            parts.append("venting and closing …")
        return m.state, reason, " · ".join(parts)

    def _redraw(self, force: bool = False) -> None:
        # a newly pushed screen has to be filled in even when nothing new arrived
        key = (self.model.version, len(self.screen_stack), id(self.screen))
        if not force and key == self._shown_key:
            return
        self._shown_key = key
        log_lines = self.model.take_log()
        banner = self.banner()
        visible = _visible(self.screen_stack)
        for screen in self.screen_stack:
            show = getattr(screen, "show", None)
            if show is None:
                continue
            if screen not in visible or not screen.is_mounted:
                # a screen under a full one (the live view under the picker) is not drawn: its widgets'
                # refreshes cost the compositor as much as a visible one's, 20 times a second. It is filled
                # in when it shows again (the key above changes with the top screen); its log lines wait
                if not screen.is_mounted:
                    self._shown_key = None  # try again on the next tick
                if isinstance(screen, LiveScreen):
                    self.model.pending_log[:0] = log_lines
                continue
            try:
                show(self.model, banner, log_lines if isinstance(screen, LiveScreen) else [])
            except NoMatches:  # the screen is being taken down (the app is leaving)
                self._shown_key = None
        if banner[0] != self._shown_state:
            self._shown_state = banner[0]
            self.refresh_bindings()

    # -- commands ---------------------------------------------------------------------------------------
    def _runner(self, what: str):
        if self.connection is None:
            self.notify(f"cannot {what}: not connected to the rig", severity="error")
            return None
        return self.connection.runner

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        """Keys that make no sense in the current state are shown dimmed in the footer."""
        state = self.model.state if self.connection is not None else ""
        allowed = {
            # after a trial, s stays live to say what to do instead of doing nothing
            "start": state in (ARMED, *ENDED_STATES),
            "pause": state in ACTIVE_STATES,
            "abort": state in (ARMED, RUNNING, PAUSED),
            "clear_fault": state == FAULT,
            "manual": state == IDLE,
            "manual_angle": state == IDLE,
        }
        return True if allowed.get(action, True) else None

    def action_estop(self) -> None:
        runner = self._runner("e-stop")
        if runner is None:
            return
        self.commands.estop(lambda: runner.estop("operator e-stop (TUI)"))
        self.notify("E-STOP: venting every channel", severity="error")

    def action_start(self) -> None:
        if (runner := self._runner("start")) is None:
            return
        if self.model.state in ENDED_STATES:
            where = f" (its run is in {runner.run_dir})" if runner.run_dir else ""
            self.notify(f"the trial has ended{where}: pick a trial with t, then s to start it", timeout=8)
            return
        self.commands.submit("start", runner.start)

    def action_pause(self) -> None:
        if (runner := self._runner("pause")) is None:
            return
        if self.model.state == PAUSED:
            self.commands.submit("resume", runner.resume)
        else:
            self.commands.submit("pause", runner.pause)

    def action_abort(self) -> None:
        if (runner := self._runner("abort")) is not None:
            self.commands.submit("abort", runner.abort)

    def action_clear_fault(self) -> None:
        if (runner := self._runner("clear the fault")) is None:
            return

        def clear() -> None:
            if not runner.clear_fault():
                raise TuiError(f"the fault is still there ({runner.fault_reason or 'cause not gone'})")

        self.commands.submit("clear fault", clear)

    def action_manual(self) -> None:
        if self._runner("set a channel") is None:
            return
        self.push_screen(ManualDialog(self.limits), self._manual_chosen)

    def _manual_chosen(self, choice: tuple[str, float] | None) -> None:
        runner = self._runner("set a channel")
        if choice is None or runner is None:
            return
        channel, kpa = choice
        self.commands.submit(f"set {channel} to {kpa:g} kPa", lambda: runner.set_manual(channel, kpa))

    def action_manual_angle(self) -> None:
        if self._runner("set a finger's angle") is None:
            return
        self.push_screen(ManualDialog(self.angle_ranges, angle=True), self._angle_chosen)

    def _angle_chosen(self, choice: tuple[str, float] | None) -> None:
        runner = self._runner("set a finger's angle")
        if choice is None or runner is None:
            return
        finger, deg = choice
        self.commands.submit(f"set {finger} to θ = {deg:g}°", lambda: runner.set_manual_angle(finger, deg))

    def action_trials(self) -> None:
        if not isinstance(self.screen, PickerScreen):
            self._scan_and_pick()

    def action_rerun(self) -> None:
        runner = self._runner("open the recording")
        if runner is None:
            return
        try:
            open_recording(
                runner.run_dir, self.viewer, lambda code, tail: self.post_message(ViewerExited(code, tail))
            )
        except TuiError as exc:
            self.notify(str(exc), severity="error", timeout=8)
            return
        self.notify(f"opening {runner.run_dir}/trial.rrd in rerun")

    def on_command_done(self, message: CommandDone) -> None:
        if message.error is not None:
            self.notify(f"{message.name} failed: {message.error}", severity="error", timeout=8)
        elif message.name.startswith("load"):
            self.notify(f"{message.name[5:]} armed: press s to start")

    def on_viewer_exited(self, message: ViewerExited) -> None:
        detail = f": {message.tail}" if message.tail else ""
        self.notify(f"rerun exited with code {message.code}{detail}", severity="error", timeout=10)

    # -- leaving: ask while a trial runs, vent before leaving -------------------------------------------
    async def action_quit(self) -> None:
        if self.connection is not None and self.model.state in ACTIVE_STATES:
            self.push_screen(ConfirmQuit(self.model.state), self._quit_answered)
        else:
            self._leave()

    def _quit_answered(self, yes: bool | None) -> None:
        if yes:
            self._leave()

    def _leave(self) -> None:
        if self._leaving:
            return
        self._leaving = True
        self.model.version += 1
        self._redraw()
        if self.connection is not None or self.connect_error:
            self._close_and_exit()
        # still connecting: _online() closes and exits when the connection arrives

    @work(thread=True, exclusive=True, group="close", exit_on_error=False)
    def _close_and_exit(self) -> None:
        self.close_rig()
        self.call_from_thread(self.exit, 0)

    def close_rig(self) -> None:
        """Abort a running trial, stop the runner (it vents) and close the rig; once, from any thread."""
        if self._rig_closed.is_set():
            return
        self._rig_closed.set()
        self.commands.close()
        connection = self.connection
        if connection is None:
            return
        try:
            if state_name(connection.runner.state) in ACTIVE_STATES:
                connection.runner.abort()
        finally:
            connection.close()

    def on_unmount(self) -> None:
        # however the app ends (an exception, a test that just stops), the rig is vented and closed
        self.close_rig()


def banner_path(path: Path | str, room: int = 60) -> str:
    """A run folder as the banner shows it, on one line: relative to the working directory when inside it
    (``runs/20261217-…``), else from ``~`` when under the home directory; a path still longer than ``room``
    characters keeps its last two parts (``…/runs/20261217-…``). A long path does not fold at a space, so
    the banner would cut it (the folder's own name last) and push its hint off."""
    p = Path(path)
    try:
        text = str(p.resolve().relative_to(Path.cwd().resolve()))
    except (OSError, ValueError):
        home = Path.home()
        text = f"~/{p.relative_to(home)}" if p.is_absolute() and p.is_relative_to(home) else str(p)
    if len(text) > room and len(p.parts) > 2:
        text = str(Path("…", *p.parts[-2:]))
    return text


def _visible(stack: Sequence[Screen]) -> list[Screen]:
    """The screens of ``stack`` (bottom first) that the operator sees: the top one, and below it every
    screen down to the first full one, as long as the ones above are modal (drawn over it)."""
    seen: list[Screen] = []
    for screen in reversed(stack):
        seen.append(screen)
        if not isinstance(screen, ModalScreen):
            break
    return seen

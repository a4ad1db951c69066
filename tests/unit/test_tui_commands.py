"""CommandThread: runner calls in order off the UI thread; e-stop does not wait behind them."""

from __future__ import annotations

import threading

from tui.commands import CommandThread


def test_calls_run_in_order_and_report_errors() -> None:
    done: list[tuple[str, str | None]] = []
    finished = threading.Event()

    def on_done(name: str, error: BaseException | None) -> None:
        done.append((name, None if error is None else str(error)))
        if name == "last":
            finished.set()

    commands = CommandThread(on_done)
    order: list[tuple[int, str]] = []
    commands.submit("one", lambda: order.append((1, threading.current_thread().name)))
    commands.submit("boom", lambda: 1 / 0)
    commands.submit("last", lambda: order.append((3, threading.current_thread().name)))
    assert finished.wait(5)
    commands.close()
    assert order == [(1, "tui-commands"), (3, "tui-commands")], "in order, on the command thread"
    assert done == [("one", None), ("boom", "division by zero"), ("last", None)]


def test_estop_runs_while_a_command_is_stuck() -> None:
    release = threading.Event()
    vented = threading.Event()
    commands = CommandThread(lambda name, error: None)
    commands.submit("slow load", lambda: release.wait(5))
    commands.estop(vented.set)
    assert vented.wait(2), "e-stop must not queue behind a blocked call"
    release.set()
    commands.close()


def test_nothing_runs_after_close() -> None:
    ran: list[str] = []
    commands = CommandThread(lambda name, error: ran.append(name))
    commands.close()
    commands.submit("late", lambda: None)
    assert ran == []

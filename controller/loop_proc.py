"""The control loop's own process: the rig's links, the control cycle and its interlocks, the state machine
and the program player, the loop watchdog — and nothing else, so no camera decoding, recording or UI work
can take its time (the other side, :class:`controller.loop_runner.ProcessRunner`, does those).

Started as ``python -m controller.loop_proc CMD_FD DATA_FD`` by the front (:func:`main`; :func:`serve` runs
it), on two one-way pipes:

- commands in (``("cmd", id, name, args)``, ``("angles", {name: deg})``, ``("poses", θ (6,),
  capture_ns, arrival_ns, exact)``: exact, the capture is the frame's stamped exposure), read by this process's main
  thread and run on the loop as :class:`controller.runner.TrialRunner` runs any command;
- everything out in batches (a list of tuples, in the order they happened), sent by a thread of its own so
  the loop only appends to a queue and never waits for the pipe: ``("ev", Event)``, ``("h", t_ns,
  setpoints (9,), pressures (9,))`` for every cycle (frame pairing), ``("rs", cycle, t_s, state value,
  setpoints, pressures, outputs)`` and ``("re", t_s, kind, name, detail)`` for the recording,
  ``("fin", state value, fault_reason, t_end_s, stats)`` when a trial's folder is to be closed,
  ``("reply", id, ok, value, snapshot)`` for every command, ``("ready", pid)`` once.

If the other side goes away (the command pipe ends: it exited or crashed), the loop vents, closes the rig
and this process exits; while this process is stopped or dead nobody feeds the device watchdog, so the
device vents by itself. SIGINT is ignored (the operator's Ctrl-C is the front's to handle); SIGTERM vents
and exits.
"""

from __future__ import annotations

import contextlib
import queue
import signal
import sys
import threading
import time
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from controller.events import Event, RunnerState
from controller.runner import TrialRunner
from controller.safety import Trip
from hal.realtime import request_realtime


class _Outbox:
    """The one way out: the loop appends (a C-level queue, never blocks); a thread sends in batches."""

    def __init__(self, conn: Any) -> None:
        self.conn = conn
        self._q: queue.SimpleQueue[tuple | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._send_loop, name="loop-outbox", daemon=True)
        self._thread.start()

    def put(self, item: tuple) -> None:
        self._q.put(item)

    def close(self) -> None:
        self._q.put(None)
        self._thread.join(5.0)

    def _send_loop(self) -> None:
        while True:
            item = self._q.get()
            batch = []
            while item is not None:
                batch.append(item)
                try:
                    item = self._q.get_nowait()
                except queue.Empty:
                    break
            if batch:
                try:
                    self.conn.send(batch)
                except (OSError, ValueError):  # the front is gone; the command pipe's end stops us
                    return
            if item is None:
                return


class _Bus:
    """The state machine's event bus here: every event goes out, in order."""

    def __init__(self, out: _Outbox) -> None:
        self.out = out
        self.dropped = 0

    def publish(self, event: Event) -> None:
        self.out.put(("ev", event))


class _History:
    """The state machine's sample history here: each cycle's sample goes out for the frame pairing."""

    def __init__(self, out: _Outbox) -> None:
        self.out = out

    def append(self, t_ns: int, setpoints: np.ndarray, pressures: np.ndarray) -> None:
        self.out.put(("h", t_ns, setpoints, pressures))


class _Recording:
    """The recorder as the state machine sees it here: rows go out to the front, which records them."""

    def __init__(self, out: _Outbox) -> None:
        self.out = out

    def sample(self, cycle: int, t_s: float, state: RunnerState, *arrays: np.ndarray) -> None:
        self.out.put(("rs", cycle, t_s, state.value, *arrays))

    def event(self, t_s: float, kind: str, name: str, detail: str) -> None:
        self.out.put(("re", t_s, kind, name, detail))


class LoopServer:
    """The loop of this process around a :class:`TrialRunner` on the rig opened here."""

    def __init__(self, runner: TrialRunner, out: _Outbox) -> None:
        self.runner = runner
        self.out = out
        self.recording = _Recording(out)

    def snapshot(self) -> tuple[str, str | None, int]:
        r = self.runner
        return r.state.value, r.fault_reason, r.t0_ns

    def handle(self, message: tuple) -> None:
        kind = message[0]
        if kind == "angles":
            self.runner._machine.angles.update(message[1])
            return
        if kind == "poses":
            self.runner.angle.offer(*message[1:])
            return
        _, ident, name, args = message
        try:
            value = self.command(name, args)
        except BaseException as exc:  # handed back to the front, which raises it in its caller's thread
            self.out.put(("reply", ident, False, exc, self.snapshot()))
        else:
            self.out.put(("reply", ident, True, value, self.snapshot()))

    def command(self, name: str, args: tuple) -> Any:
        r, m = self.runner, self.runner._machine
        run = r._run_command
        if name == "load":
            trial, program = args
            return run(lambda: m.load(trial, program))
        if name == "begin":
            recording = self.recording if args[0] else None
            run(lambda: m.begin(recording, None))  # type: ignore[arg-type]
            return m.t0_ns
        if name == "set_manual":
            return run(lambda: m.set_manual(*args))
        if name == "set_manual_angle":
            return run(lambda: m.set_manual_angle(*args))
        if name == "stats":
            return r.stats()
        simple = {
            "pause": m.request_pause,
            "resume": m.resume,
            "abort": lambda: m.abort(*args),
            "estop": lambda: m.trip(Trip(*args)),
            "clear_fault": m.clear_fault,
            "close": m.close,
        }
        return run(simple[name])


def serve(
    commands: Any,
    data: Any,
    rig_config: Any,
    options: dict[str, Any],
    scheduling: tuple[bool, str] = (False, "normal scheduling"),
) -> None:
    """The process's entry point: open the rig, start the loop, say ready, then run commands until the
    command pipe ends. ``options``: :class:`TrialRunner` keywords (rate, watchdog, margin, ...);
    ``scheduling``: what :func:`hal.realtime.request_realtime` granted (asked before any thread started)."""
    import hal  # lazy: the front imports this module's names, never a rig's drivers

    out = _Outbox(data)
    rig = runner = None
    realtime, note = scheduling
    try:
        rig = _open_rig(hal, rig_config)
        runner = TrialRunner(
            rig,
            rig_config,
            out_dir=None,
            bus=_Bus(out),  # type: ignore[arg-type]
            history=_History(out),  # type: ignore[arg-type]
            hand_off=lambda state, reason, t_end, stats: out.put(("fin", state.value, reason, t_end, stats)),
            **options,
        )
        runner.scheduling = note
        if not realtime and rig_config.loop_realtime_priority > 0:
            runner._machine.log("warning", f"control loop: {note}")
        runner.start_loop()
        _warm(runner)
        out.put(("ready", runner.stats()))
        server = LoopServer(runner, out)
        while True:
            try:
                message = commands.recv()
            except (EOFError, OSError):
                break  # the front is gone: vent and exit
            server.handle(message)
    except Exception as exc:
        out.put(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        if runner is not None:
            runner.close()  # stops the loop, vents
        if rig is not None:
            with contextlib.suppress(Exception):
                rig.close()
        out.close()


def _open_rig(hal: Any, rig_config: Any, attempts: int = 3) -> Any:
    """Open the rig; a link error at opening is retried (a host busy at that moment, not a dead device),
    up to ``attempts`` times, then raised."""
    for attempt in range(attempts):
        try:
            return hal.open_rig(rig_config)
        except hal.HalError:
            if attempt == attempts - 1:
                raise
            threading.Event().wait(0.2 * (attempt + 1))  # back off before the next attempt
    raise AssertionError("unreachable")


def _warm(runner: TrialRunner, cycles: int = 10, timeout_s: float = 10.0) -> None:
    """Ready means cycling: wait until the loop has run ``cycles`` cycles (the links' first transactions,
    numpy's first calls) before a trial can be armed."""
    deadline = time.monotonic() + timeout_s
    tick = threading.Event()  # never set: a wait with a timeout
    while runner._machine.loop_cycles < cycles and time.monotonic() < deadline:
        tick.wait(0.01)


def _on_sigterm(signum: int, frame: Any) -> None:
    raise SystemExit(0)  # out of the command loop: vent, close the rig, exit


def main(argv: list[str]) -> int:
    """``python -m controller.loop_proc CMD_FD DATA_FD``: the descriptors of the two pipes; the first
    command is ``(rig_config, options)``."""
    # Ctrl-C is for the front (pause, then abort), which tells this process by a command
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _on_sigterm)
    commands = Connection(int(argv[0]), writable=False)
    data = Connection(int(argv[1]), readable=False)
    try:
        rig_config, options = commands.recv()
    except (EOFError, OSError):
        return 1
    # before any thread starts, so the loop's, the outbox's and the watchdog's threads all inherit it
    scheduling = request_realtime(rig_config.loop_realtime_priority)
    serve(commands, data, rig_config, options, scheduling)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

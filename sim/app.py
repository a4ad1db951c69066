"""``softhand sim``: the simulated rig in its own process.

Starts the plant, a Modbus TCP server with the rig's register map, optionally RTU over TCP, RTU on a
pty pair and the valve board on a pty, the control channel and the simulated camera; prints one
``name: address`` line per endpoint, then ``ready``; runs until SIGTERM or SIGINT, then vents and closes.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import os
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TextIO

from hal.config import RigConfig
from sim.board import BoardServer
from sim.control import ControlServer
from sim.device import SimRigDevice
from sim.faults import FaultBoard
from sim.modbus_server import PtyPair, start_rtu_pty, start_tcp

#: How often the plant is advanced between requests while it moves. At rest the ticker sleeps until the
#: next event instead: the watchdog's deadline, or a write that sets the plant moving.
TICK_S = 0.01
#: How long the camera's thread waits for the loop to bring the plant up to date before it renders the
#: last state computed instead (the loop may be busy, or shutting down).
POSE_WAIT_S = 0.05


@dataclass
class SimOptions:
    host: str = "127.0.0.1"
    port: int = 5020
    rtu_pty: bool = False
    rtu_tcp_port: int | None = None
    board_pty: bool = False
    control_port: int = 0
    seed: int = 0
    camera: bool = True
    camera_port: int = 8081
    fps: float = 30.0
    #: SCHED_FIFO priority of the device's threads (0: normal scheduling); see :meth:`SimApp._realtime`
    realtime_priority: int = 30
    #: stop (vented) when the process that started this one ends, however it ended (SimProcess sets it)
    exit_with_parent: bool = False


class SimApp:
    """The running simulated rig. ``endpoints`` maps endpoint names to addresses once started."""

    def __init__(self, config: RigConfig, options: SimOptions, out: TextIO = sys.stdout) -> None:
        self.config = config
        self.options = options
        self.out = out
        self.faults = FaultBoard()
        self.device = SimRigDevice(config, seed=options.seed, faults=self.faults)
        self.endpoints: dict[str, str] = {}
        self.camera: Any = None
        self._servers: list[Any] = []
        self._ptys: list[PtyPair] = []
        self.board: BoardServer | None = None
        self._control = ControlServer(self)
        self._stop = asyncio.Event()
        self._camera_fault: str | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._wake = asyncio.Event()  # set when the ticker's planned wake-up is too late
        self._wake_at = 0.0  # loop time of the ticker's planned wake-up (inf: none)
        self.device.on_change = self._device_changed

    # -- what the camera and the control channel see ---------------------------------------------------
    def pose(self) -> tuple[int, Any]:
        """``(t_ns, HandConfig)`` of the true state now; called from the camera's thread.

        The plant is advanced lazily (a resting plant is not ticked), so the loop brings it up to date
        first; if the loop does not answer within ``POSE_WAIT_S``, the last state computed is used.
        """
        state = self.device.latest()
        loop = self._loop
        if loop is not None and not loop.is_closed():
            done: concurrent.futures.Future = concurrent.futures.Future()

            def sync() -> None:
                try:
                    done.set_result(self.device.sync())
                except Exception as exc:  # handed to the camera's thread, which reports it
                    done.set_exception(exc)

            with contextlib.suppress(RuntimeError, concurrent.futures.TimeoutError):
                loop.call_soon_threadsafe(sync)  # RuntimeError: the loop has closed meanwhile
                state = done.result(timeout=POSE_WAIT_S)
        return state.t_ns, state.hand_config()

    def faults_changed(self) -> None:
        """Forward camera faults to the camera, if one runs."""
        name = None
        if self.faults.peek("camera_frozen"):
            name = "frozen"
        elif self.faults.peek("camera_corrupt"):
            name = "corrupt"
        self._wake.set()  # a leak or a pump failure sets the plant moving
        if name != self._camera_fault:
            self._camera_fault = name
            if self.camera is not None:
                self.camera.set_fault(name)

    # -- lifecycle --------------------------------------------------------------------------------------
    def announce(self, name: str, address: str) -> None:
        self.endpoints[name] = address
        print(f"{name}: {address}", file=self.out, flush=True)

    async def run(self) -> int:
        loop = asyncio.get_running_loop()
        self._loop = loop
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, self._stop.set)
        opts = self.options
        try:
            await self._start(loop, opts)
            print("ready", file=self.out, flush=True)
            tasks = [asyncio.create_task(self._tick())]
            if opts.exit_with_parent:
                tasks.append(asyncio.create_task(self._watch_parent(os.getppid())))
            await self._stop.wait()
            for task in tasks:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task
        finally:
            await self._shutdown(loop)
        return 0

    async def _start(self, loop: asyncio.AbstractEventLoop, opts: SimOptions) -> None:
        server, port = await start_tcp(self.device, opts.host, opts.port, "socket")
        self._servers.append(server)
        self.announce("modbus-tcp", f"{opts.host}:{port}")
        if opts.rtu_tcp_port is not None:
            server, port = await start_tcp(self.device, opts.host, opts.rtu_tcp_port, "rtu")
            self._servers.append(server)
            self.announce("modbus-rtu-tcp", f"{opts.host}:{port}")
        if opts.rtu_pty:
            server, pair = await start_rtu_pty(self.device)
            self._servers.append(server)
            self._ptys.append(pair)
            self.announce("modbus-rtu", pair.client_path)
        if opts.board_pty:
            self.board = BoardServer(self.device)
            self.board.start(loop)
            self.announce("serial-board", self.board.path)
        port = await self._control.start(opts.host, opts.control_port)
        self.announce("control", f"{opts.host}:{port}")
        if opts.camera:
            self._start_camera(opts)
        self._realtime(opts.realtime_priority)

    def _realtime(self, priority: int) -> None:
        """The simulator stands in for a valve board, whose firmware answers within a millisecond whatever
        the host PC does; a normally scheduled simulator on a loaded two-core host answers 30 ms late at
        p99 and the controller would be blamed for it. So the thread that serves the device (this one,
        the asyncio loop: Modbus, the board, the control channel, the ticker) asks for SCHED_FIFO — after
        the camera's threads started, so they keep normal scheduling and cannot starve the host — and the
        interpreter hands the GIL over every 0.5 ms instead of 5, so the camera's Python code (it renders
        in threads of this process) delays a request by about that, not by a whole 5 ms slice."""
        from hal.realtime import request_realtime

        granted, note = request_realtime(priority)
        if granted:
            sys.setswitchinterval(0.0005)
        print(f"scheduling: {note} (device threads)", file=self.out, flush=True)

    def _start_camera(self, opts: SimOptions) -> None:
        try:
            from sim.camera import SimCamera  # lazy: the renderer and OpenCV only with a camera
        except ImportError as exc:
            print(f"camera: unavailable ({exc})", file=self.out, flush=True)
            return
        self.camera = SimCamera(
            pose_source=self.pose,
            calib=None,
            fps=opts.fps,
            host=opts.host,
            port=opts.camera_port,
            seed=opts.seed,
        )
        url = self.camera.start()
        self.announce("camera", str(url))
        if self._camera_fault is not None:
            self.camera.set_fault(self._camera_fault)

    async def _watch_parent(self, parent: int) -> None:
        """Stop once the parent is gone: a `softhand run --sim` killed with SIGKILL cannot stop its sim,
        which runs in a process group of its own (so the terminal's Ctrl-C reaches only the controller);
        orphaned, its parent id changes."""
        while os.getppid() == parent:
            await asyncio.sleep(0.5)
        self._stop.set()
        with contextlib.suppress(OSError):  # the parent read our output: that pipe may be gone with it
            print("parent process ended: stopping", file=self.out, flush=True)

    async def _tick(self) -> None:
        """Keep the plant, its ground truth and the watchdog current between requests.

        Every ``TICK_S`` while the plant moves; at rest, once at the watchdog's deadline (so it trips on
        time with no client asking), else not until a write or a fault wakes it.
        """
        loop = asyncio.get_running_loop()
        while True:
            self.device.sync()
            delay = self._next_tick_s()
            if delay == TICK_S:
                self._wake_at = loop.time() + delay
                await asyncio.sleep(delay)
                continue
            self._wake.clear()
            self._wake_at = loop.time() + delay
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._wake.wait(), None if delay == float("inf") else delay)

    def _next_tick_s(self) -> float:
        """Seconds until the ticker must next sync the device (inf: only when woken)."""
        if not self.device.plant.resting():
            return TICK_S
        deadline = self.device.watchdog_deadline_ns()
        if deadline is None:
            return float("inf")
        # just past the deadline: the device trips once "now" is beyond it, dating the trip at it
        return max(0.0, (deadline - time.monotonic_ns()) * 1e-9) + 1e-3

    def _device_changed(self) -> None:
        """After a write: wake the ticker if it now has to run sooner than it planned."""
        loop = self._loop
        asleep = loop is not None and self._wake_at > loop.time() + TICK_S
        if asleep and loop.time() + self._next_tick_s() < self._wake_at:  # type: ignore[union-attr]
            self._wake.set()

    async def _shutdown(self, loop: asyncio.AbstractEventLoop) -> None:
        self.device.sync()
        self.device.set_vent(True)  # leave the hand vented, whatever the clients did
        if self.camera is not None:
            with contextlib.suppress(Exception):
                self.camera.stop()
        await self._control.close()
        for server in self._servers:
            with contextlib.suppress(Exception):
                await server.shutdown()
        if self.board is not None:
            self.board.close()
        for pair in self._ptys:
            pair.close(loop)
        with contextlib.suppress(OSError):  # a reader that is gone must not keep the vent from being said
            print("stopped: vented", file=self.out, flush=True)


def run_sim(config: RigConfig, options: SimOptions, out: TextIO = sys.stdout) -> int:
    """Run until SIGTERM/SIGINT; returns the exit code."""
    return asyncio.run(SimApp(config, options, out).run())


def wait_until(predicate: Callable[[], bool], timeout_s: float, poll_s: float = 0.005) -> bool:
    """Poll ``predicate`` until true or the deadline passes (tests and the benchmark use it)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(poll_s)
    return bool(predicate())

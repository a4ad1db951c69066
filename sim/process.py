"""Run ``softhand sim`` in a subprocess: start it, parse its endpoints, tear it down.

For tests and benchmarks in any package (``tests/system/simrig.py`` re-exports it as ``SimRig``)::

    with SimProcess(rtu_pty=True) as sim:
        rig = hal.open_rig(sim.rig_config())       # a RigConfig pointing at this sim's Modbus TCP port
        sim.control.fault("no_reply", count=1)     # sim.control.SimControl
        sim.truth()                                # the plant's true state

The ``sim_rig`` fixture (tests/system/conftest.py) gives a started one without camera.
"""

from __future__ import annotations

import os
import selectors
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import hal
from hal.config import RigConfig
from hal.errors import HalError
from sim.control import SimControl

ROOT = Path(__file__).resolve().parents[1]  # the checkout: softhand runs from here
SIM_TOML = ROOT / "examples" / "rigs" / "sim.toml"
ENDPOINT_NAMES = ("modbus-tcp", "modbus-rtu-tcp", "modbus-rtu", "serial-board", "control", "camera")


class SimProcess:
    """A ``softhand sim`` process. ``endpoints`` maps names (``modbus-tcp``, ``control``, ...) to addresses."""

    def __init__(
        self,
        *,
        rig: Path = SIM_TOML,
        port: int = 0,
        rtu_pty: bool = False,
        rtu_tcp: bool = False,
        board_pty: bool = False,
        camera: bool = False,
        camera_port: int = 0,
        fps: float = 30.0,
        seed: int = 0,
        extra: list[str] | None = None,
        startup_timeout_s: float = 20.0,
        own_process_group: bool = False,
    ) -> None:
        self.rig_path = Path(rig)
        self.args = [sys.executable, "-m", "softhand", "sim", "--rig", str(rig), "--port", str(port)]
        self.args += ["--seed", str(seed), "--exit-with-parent"]  # never outlives a killed caller
        if rtu_pty:
            self.args.append("--rtu-pty")
        if rtu_tcp:
            self.args += ["--rtu-tcp-port", "0"]
        if board_pty:
            self.args.append("--board-pty")
        if camera:
            self.args += ["--camera-port", str(camera_port), "--fps", str(fps)]
        else:
            self.args.append("--no-camera")
        self.args += extra or []
        self.startup_timeout_s = startup_timeout_s
        # its own process group: the operator's Ctrl-C (sent to the terminal's foreground process group)
        # then reaches only the controller, whose first Ctrl-C must pause the trial, not stop the rig.
        # Not its own session: Linux schedules each session as one group (autogroup), and a sim alone in
        # its group waits behind the controller's busy group for the CPU: Modbus replies then miss a
        # 50 ms timeout several times a trial on two cores (seen in `softhand demo`).
        self.own_process_group = own_process_group
        self.proc: subprocess.Popen[bytes] | None = None
        self._drain: threading.Thread | None = None
        self.endpoints: dict[str, str] = {}
        self.lines: list[str] = []
        self._control: SimControl | None = None

    # -- lifecycle ------------------------------------------------------------------------------------
    def start(self) -> SimProcess:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen(
            self.args,
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            env=env,
            process_group=0 if self.own_process_group else None,
        )
        assert self.proc.stdout is not None
        fd = self.proc.stdout.fileno()
        deadline = time.monotonic() + self.startup_timeout_s
        buf = b""
        with selectors.DefaultSelector() as sel:
            sel.register(fd, selectors.EVENT_READ)
            while "ready" not in self.lines:
                if time.monotonic() > deadline:
                    self.stop()
                    raise HalError(
                        f"softhand sim did not become ready in {self.startup_timeout_s:g} s: {self.lines}"
                    )
                if not sel.select(timeout=0.1):
                    continue
                chunk = os.read(fd, 4096)
                if not chunk:
                    raise HalError(f"softhand sim exited with {self.proc.wait()}: {self.lines}")
                buf += chunk
                while b"\n" in buf and "ready" not in self.lines:
                    raw, buf = buf.split(b"\n", 1)
                    self._line(raw.decode(errors="replace"))
        for raw in buf.split(b"\n"):
            if raw:
                self._line(raw.decode(errors="replace"))
        # keep draining stdout so the sim never blocks on a full pipe
        self._drain = threading.Thread(target=self._drain_stdout, daemon=True)
        self._drain.start()
        return self

    def _line(self, line: str) -> None:
        self.lines.append(line)
        name, sep, address = line.partition(": ")
        if sep and name in ENDPOINT_NAMES and not address.startswith("unavailable"):
            self.endpoints[name] = address

    def _drain_stdout(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for raw in iter(self.proc.stdout.readline, b""):
            self.lines.append(raw.decode(errors="replace").rstrip("\n"))

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = 10.0) -> int | None:
        """Stop the process (SIGTERM by default) and return its exit code."""
        if self._control is not None:
            self._control.close()
            self._control = None
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self._drain is not None:
            self._drain.join(timeout_s)
        if self.proc.stdout:
            self.proc.stdout.close()
        return self.proc.returncode

    def __enter__(self) -> SimProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- helpers --------------------------------------------------------------------------------------
    @property
    def control(self) -> SimControl:
        if self._control is None:
            self._control = SimControl(self.endpoints["control"])
        return self._control

    def truth(self) -> dict[str, Any]:
        return self.control.truth()

    def address(self, name: str = "modbus-tcp") -> tuple[str, int]:
        host, _, port = self.endpoints[name].rpartition(":")
        return host, int(port)

    def rig_config(self, kind: str = "modbus-tcp", **changes: Any) -> RigConfig:
        """The rig file this sim serves, its transport pointed at this sim's ``kind`` endpoint."""
        config = hal.load_rig(self.rig_path)
        if kind in ("modbus-tcp", "modbus-rtu-tcp"):
            host, port = self.address(kind)
            return hal.with_transport(config, kind=kind, host=host, port=port, **changes)
        if kind == "modbus-rtu":
            return hal.with_transport(config, kind=kind, device=self.endpoints["modbus-rtu"], **changes)
        if kind == "ascii-serial":
            return hal.with_transport(config, kind=kind, device=self.endpoints["serial-board"], **changes)
        raise ValueError(f"unknown endpoint kind {kind!r}")

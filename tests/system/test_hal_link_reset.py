"""A device that accepts the connection and then resets it: the link names the fault, never a traceback.

A real TCP server (a thread in this process with a real socket) accepts every connection and closes it
with an RST (SO_LINGER 0), so the first request after the connect meets ``ConnectionResetError`` or
``BrokenPipeError``. Whatever the operating system reports, softhand's link classifies it as a link
error, counts it in the statistics and names the link's address in the fault. Through ``softhand run``:
a reset at connect and one mid-trial (a proxy in front of ``softhand sim`` that resets its connections
on demand) both exit 3 with the link's address and the reason.
"""

from __future__ import annotations

import contextlib
import json
import re
import socket
import struct
import threading
import time
from pathlib import Path

import pytest

import hal
from tests.system.holdrun import HOLD
from tests.system.runhelp import softhand, wait_for
from tests.system.simrig import SIM_TOML, SimRig

SIM = Path(__file__).resolve().parents[2] / "examples" / "rigs" / "sim.toml"


class ResettingServer:
    """Accepts each connection and resets it at once (or after the first request bytes)."""

    def __init__(self, after_request: bool) -> None:
        self.after_request = after_request
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.accepted = 0
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.accepted += 1
            if self.after_request:
                conn.settimeout(2.0)
                with contextlib.suppress(OSError):
                    conn.recv(256)
            conn.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            conn.close()  # with SO_LINGER 0: an RST, not a FIN

    def close(self) -> None:
        self.sock.close()


@pytest.mark.timeout(30)
@pytest.mark.parametrize("after_request", [False, True], ids=["at-connect", "after-request"])
def test_a_reset_connection_is_a_named_link_error(after_request: bool) -> None:
    server = ResettingServer(after_request)
    address = f"127.0.0.1:{server.port}"
    config = hal.with_transport(
        hal.load_rig(SIM),
        host="127.0.0.1",
        port=server.port,
        timeout_s=0.2,
        backoff_initial_s=0.001,  # try again almost at once: the test is about the fault, not the backoff
        backoff_max_s=0.002,
    )
    rig = hal.open_rig(config, connect=False)
    try:
        for _ in range(3):
            with pytest.raises(hal.LinkError) as caught:
                rig.connect()
                rig.read_pressures()
            assert address in str(caught.value), str(caught.value)
            assert caught.value.kind in ("connection", "timeout", "bad_frame")
            time.sleep(0.01)
        stats = rig.link_stats()
        assert stats["errors"].get("connection", 0) >= 1, stats
        assert stats["state"] != "up", "a reset link is not left up"
        assert address in stats["name"] and stats["last_error"]
        assert server.accepted >= 1
    finally:
        rig.close()
        server.close()


def reset(conn: socket.socket) -> None:
    """Close ``conn`` with an RST (SO_LINGER 0), not a FIN."""
    with contextlib.suppress(OSError):
        conn.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        conn.close()


class ResettingProxy:
    """Forwards TCP to ``upstream`` until :meth:`reset_all`; from then on resets every connection."""

    def __init__(self, upstream: tuple[str, int]) -> None:
        self.upstream = upstream
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.resetting = threading.Event()
        self.clients: list[socket.socket] = []
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            if self.resetting.is_set():
                reset(conn)
                continue
            up = socket.create_connection(self.upstream)
            self.clients.append(conn)
            for a, b in ((conn, up), (up, conn)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    def _pump(self, src: socket.socket, dst: socket.socket) -> None:
        with contextlib.suppress(OSError):
            while data := src.recv(4096):
                dst.sendall(data)
        reset(dst)

    def reset_all(self) -> None:
        self.resetting.set()
        for conn in self.clients:
            reset(conn)

    def close(self) -> None:
        self.sock.close()


def rig_at(folder: Path, port: int) -> Path:
    """sim.toml pointed at ``port``, with timeouts for a shared machine (a reset is not a timeout)."""
    text = re.sub(r"(?m)^port = \d+", f"port = {port}", SIM_TOML.read_text(encoding="utf-8"), count=1)
    text = text.replace("timeout_s = 0.05", "timeout_s = 0.2").replace(
        "sensor_timeout_s = 0.2", "sensor_timeout_s = 1.0"
    )
    path = folder / "rig.toml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.timeout(60)
def test_softhand_run_against_a_device_that_resets_at_connect_exits_3_naming_the_link(tmp_path: Path) -> None:
    server = ResettingServer(after_request=False)
    try:
        trial = tmp_path / "hold.toml"
        trial.write_text(HOLD, encoding="utf-8")
        rig = rig_at(tmp_path, server.port)
        proc = softhand("run", str(trial), "--rig", str(rig), "--no-vision", "--out", str(tmp_path / "runs"))
        out, err = proc.communicate(timeout=50)
    finally:
        server.close()
    assert proc.returncode == 3, (out, err)
    line = err.strip().splitlines()[-1]
    assert line.startswith("softhand: error: ") and "Traceback" not in err, err
    assert f"127.0.0.1:{server.port}" in line and re.search(r"reset|closed|connection lost", line), line
    assert "retrying" not in line, "softhand exits here: nothing is retried"
    assert not (tmp_path / "runs").exists(), "nothing ran: no run folder"


@pytest.mark.timeout(90)
def test_softhand_run_whose_device_resets_mid_trial_exits_3_naming_the_link(tmp_path: Path) -> None:
    with SimRig() as sim:
        proxy = ResettingProxy(sim.address())
        try:
            trial = tmp_path / "hold.toml"
            trial.write_text(HOLD, encoding="utf-8")
            rig = rig_at(tmp_path, proxy.port)
            proc = softhand(
                "run", str(trial), "--rig", str(rig), "--no-vision", "--out", str(tmp_path / "runs"), "--json"
            )
            running = wait_for(
                lambda: sim.truth()["pressure_kpa"][0] > 15.0 or proc.poll() is not None, 30, 0.05
            )
            assert running and proc.poll() is None, proc.communicate(timeout=30)
            proxy.reset_all()
            out, err = proc.communicate(timeout=60)
        finally:
            proxy.close()
        assert proc.returncode == 3, (out[-2000:], err[-2000:])
        summary = json.loads(out)
        reason = summary["fault_reason"]
        assert reason.startswith("link lost: ") and f"127.0.0.1:{proxy.port}" in reason, reason
        assert re.search(r"reset|closed|connection lost|port failed", reason), reason
        assert summary["link"]["errors"].get("connection", 0) >= 1, summary["link"]
        # the device watchdog (the proxy's resets keep the controller out) vents the plant
        assert wait_for(lambda: sim.truth()["vented"], 10.0, 0.05)

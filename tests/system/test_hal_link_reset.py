"""A device that accepts the connection and then resets it: the link names the fault, never a traceback.

A real TCP server (a thread in this process with a real socket) accepts every connection and closes it
with an RST (SO_LINGER 0), so the first request after the connect meets ``ConnectionResetError`` or
``BrokenPipeError``. Whatever the operating system reports, softhand's link classifies it as a link
error, counts it in the statistics and names the link's address in the fault.
"""

from __future__ import annotations

import contextlib
import socket
import struct
import threading
import time
from pathlib import Path

import pytest

import hal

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

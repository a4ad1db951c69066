"""Hypothesis feeds malformed Modbus replies to a real :class:`hal.modbus.ModbusLink` over a real socket.

A raw TCP server (a thread in this process, speaking bytes, not pymodbus) answers every request with
whatever Hypothesis draws: random bytes, frames with a wrong length, byte count, protocol id or CRC,
truncated frames, exception replies, silence. Whatever arrives, the link either returns nine 16-bit
registers or raises a :class:`hal.LinkError`; it never crashes, and every transaction is counted.
A slow device's late RTU replies (well-formed, but answers to an earlier request) are never taken for
the answer to a later one.
"""

from __future__ import annotations

import contextlib
import socket
import struct
import threading
from collections.abc import Callable

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymodbus.framer.rtu import FramerRTU

from hal.config import Transport
from hal.errors import ERROR_KINDS, LinkError
from hal.modbus import ModbusLink


class RawServer:
    """Answers each request with ``self.reply(request_bytes)``; RTU or MBAP framing of requests."""

    def __init__(self, framing: str) -> None:
        self.framing = framing
        self.reply: Callable[[bytes], bytes] = lambda req: b""
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self._stop = False
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while not self._stop:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            threading.Thread(target=self._serve, args=(conn,), daemon=True).start()

    def _serve(self, conn: socket.socket) -> None:
        size = 12 if self.framing == "socket" else 8  # read input registers request
        buf = b""
        with conn:
            while not self._stop:
                try:
                    data = conn.recv(256)
                except OSError:
                    return
                if not data:
                    return
                buf += data
                while len(buf) >= size:
                    req, buf = buf[:size], buf[size:]
                    out = self.reply(req)
                    if out:
                        try:
                            conn.sendall(out)
                        except OSError:
                            return

    def close(self) -> None:
        self._stop = True
        self.sock.close()


def _mbap(req: bytes, pdu: bytes, pid: int = 0, length_delta: int = 0) -> bytes:
    return req[:2] + struct.pack(">HH", pid, max(0, len(pdu) + 1 + length_delta)) + req[6:7] + pdu


def _rtu(pdu: bytes, unit: int = 1, good_crc: bool = True) -> bytes:
    body = bytes([unit]) + pdu
    crc = FramerRTU.compute_CRC(body)
    if not good_crc:
        crc ^= 0x1234
    return body + crc.to_bytes(2, "big")


pdus = st.one_of(
    st.binary(max_size=30),
    st.builds(lambda n, regs: bytes([4, n]) + regs, st.integers(0, 255), st.binary(max_size=30)),
    st.builds(lambda regs: bytes([4, len(regs)]) + regs, st.binary(min_size=0, max_size=24)),
    st.builds(lambda code: bytes([0x84, code]), st.integers(0, 255)),
    st.builds(lambda fc: bytes([fc, 18]) + bytes(18), st.integers(0, 255)),
)
socket_replies = st.one_of(
    st.builds(lambda pdu: lambda req: _mbap(req, pdu), pdus),
    st.builds(lambda pdu, pid: lambda req: _mbap(req, pdu, pid=pid), pdus, st.integers(1, 65535)),
    st.builds(lambda pdu, d: lambda req: _mbap(req, pdu, length_delta=d), pdus, st.integers(-3, 3)),
    st.builds(lambda pdu, k: lambda req: _mbap(req, pdu)[:k], pdus, st.integers(0, 12)),
    st.builds(lambda raw: lambda req: raw, st.binary(max_size=40)),
    st.builds(
        lambda tid: lambda req: tid.to_bytes(2, "big") + _mbap(req, bytes([4, 18]) + bytes(18))[2:],
        st.integers(0, 65535),
    ),
)
rtu_replies = st.one_of(
    st.builds(lambda pdu, good: lambda req: _rtu(pdu, good_crc=good), pdus, st.booleans()),
    st.builds(lambda pdu, unit: lambda req: _rtu(pdu, unit=unit), pdus, st.integers(0, 255)),
    st.builds(lambda pdu, k: lambda req: _rtu(pdu)[:k], pdus, st.integers(0, 8)),
    st.builds(lambda raw: lambda req: raw, st.binary(max_size=40)),
)


def _link(framing: str, port: int) -> ModbusLink:
    kind = "modbus-tcp" if framing == "socket" else "modbus-rtu-tcp"
    transport = Transport(
        kind=kind,
        host="127.0.0.1",
        port=port,
        timeout_s=0.02,
        retries=0,
        backoff_initial_s=1e-4,
        backoff_max_s=1e-4,
    )
    return ModbusLink(transport)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("framing", ["socket", "rtu"])
def test_malformed_replies_are_rejected_and_counted_never_crash(framing: str) -> None:
    server = RawServer(framing)
    link = _link(framing, server.port)
    outcomes: dict[str, int] = {}
    strategy = socket_replies if framing == "socket" else rtu_replies

    @settings(
        max_examples=60,
        deadline=None,
        suppress_health_check=list(HealthCheck),
        database=None,
        derandomize=True,
    )
    @given(reply=strategy)
    def check(reply) -> None:
        server.reply = reply
        before = link.stats.snapshot()["transactions"]
        try:
            regs = link.read_input_registers(0, 9)
        except LinkError as exc:
            outcomes[exc.kind] = outcomes.get(exc.kind, 0) + 1
        else:
            assert len(regs) == 9 and all(0 <= r <= 0xFFFF for r in regs)
            outcomes["ok"] = outcomes.get("ok", 0) + 1
        after = link.stats.snapshot()
        assert after["transactions"] in (before, before + 1)  # a refused connect is not a transaction

    try:
        check()
        # a well-formed reply still works after all that
        good = (
            (lambda req: _mbap(req, bytes([4, 18]) + bytes(range(18))))
            if framing == "socket"
            else (lambda req: _rtu(bytes([4, 18]) + bytes(range(18))))
        )
        server.reply = good
        regs = None
        for _ in range(20):
            try:
                regs = link.read_input_registers(0, 9)
                break
            except LinkError:
                continue
        assert regs == [0x0001, 0x0203, 0x0405, 0x0607, 0x0809, 0x0A0B, 0x0C0D, 0x0E0F, 0x1011]
        stats = link.stats.snapshot()
        assert len(outcomes) >= 2, outcomes  # Hypothesis reached both rejection and acceptance paths
        assert sum(stats["errors"].values()) > 0
        assert set(stats["errors"]) <= set(ERROR_KINDS)
    finally:
        link.close()
        server.close()


class CountingServer(RawServer):
    """RTU over TCP, a slow device: request ``n`` (from 1) is answered with nine registers holding ``n``.
    Request 1 is answered ``late_s`` late. Request 4 is answered only when request 5 comes, just ahead
    of reply 5 (a device catching up). Reply 8 is sent twice (a stray copy behind the real one)."""

    def __init__(self, late_s: float) -> None:
        super().__init__("rtu")
        self.count = 0
        self.late_s = late_s
        self.reply = self._answer

    @staticmethod
    def _frame(n: int) -> bytes:
        return _rtu(bytes([4, 18]) + n.to_bytes(2, "big") * 9)

    def _answer(self, req: bytes) -> bytes:
        self.count += 1
        n = self.count
        if n == 1:
            conn = self._conn

            def send_late() -> None:
                with contextlib.suppress(OSError):
                    conn.sendall(self._frame(1))

            threading.Timer(self.late_s, send_late).start()
            return b""
        if n == 4:
            return b""
        if n == 5:
            return self._frame(4) + self._frame(5)
        if n == 8:
            return self._frame(8) + self._frame(8)
        return self._frame(n)

    def _serve(self, conn: socket.socket) -> None:
        self._conn = conn
        super()._serve(conn)


@pytest.mark.timeout(60)
def test_a_late_rtu_reply_is_never_taken_for_a_later_requests_answer() -> None:
    """RTU frames carry no transaction id. A late reply that comes while the link waits out a failed
    attempt, one that comes just ahead of the retry's answer, and a stray copy behind an answer: every
    read still returns the answer to its own last request, and the late bytes are counted as stale."""
    timeout = 0.1
    server = CountingServer(late_s=1.5 * timeout)  # in the timeout the link waits after a failed attempt
    transport = Transport(
        kind="modbus-rtu-tcp",
        host="127.0.0.1",
        port=server.port,
        timeout_s=timeout,
        retries=2,
        backoff_initial_s=1e-4,
        backoff_max_s=1e-4,
    )
    link = ModbusLink(transport)
    try:
        got = []
        for _ in range(8):
            regs = link.read_input_registers(0, 9)
            assert regs == [server.count] * 9, (got, regs[0], server.count)  # the answer to its own request
            got.append(regs[0])
        assert got[:3] == [2, 3, 6]  # 1 waited out, 4 (ahead of 5) and so 5 asked again
        assert link.stats.snapshot()["errors"].get("stale", 0) >= 3
    finally:
        link.close()
        server.close()

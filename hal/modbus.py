"""Modbus links (TCP, RTU on a serial port, RTU over TCP) on pymodbus 3.16's synchronous clients.

A :class:`ModbusLink` owns one pymodbus client on its own thread (:class:`hal.owner.OwnerThread`).
It sets short explicit timeouts, retries a failed attempt itself (pymodbus' own retries are off, so
every attempt is seen and classified), and reconnects with capped exponential backoff. Every attempt
lands in :class:`hal.stats.LinkStats`: a timeout (nothing came back), a bad frame (bytes came back but
no valid reply: bad CRC, truncated, wrong length), an exception reply (with its code), a
connection failure, or (RTU framing) a stale reply dropped.

RTU frames carry no transaction id, so a reply that comes after its timeout would be read as the answer
to the next request, and every reply after it would be one request late. On RTU links (serial, or RTU
over TCP) the link therefore waits out a failed attempt: it discards what arrives until the line has
been quiet for a few character times (at most one timeout), before every request it drops any bytes
already waiting, and a reply that came with more bytes behind it (perhaps a late answer followed by the
real one) is asked for again. Each counts as ``stale``. What remains: a late reply that comes in the
moment between that check and the real reply is taken for it once (the real one is dropped before the
next request, so nothing stays shifted). Modbus TCP needs none of this: pymodbus matches the MBAP
transaction id.
"""

from __future__ import annotations

import contextlib
import logging
import select
import time
from collections.abc import Callable
from typing import Any

from pymodbus.client import ModbusSerialClient, ModbusTcpClient
from pymodbus.exceptions import ConnectionException, ModbusException, ModbusIOException
from pymodbus.framer import FramerType

from hal.config import Transport
from hal.errors import BadReply, DeviceException, HalError, LinkLost
from hal.owner import OwnerThread
from hal.stats import Backoff, LinkStats

# pymodbus logs every failed attempt at ERROR; the link counts and reports them itself.
_PYMODBUS_LOG = logging.getLogger("pymodbus.logging")


class ModbusLink:
    """One Modbus connection, all its calls on one owner thread.

    ``on_connect`` callables run on the owner thread after every (re)connection, before any other
    request (the rig arms the device watchdog there).
    """

    def __init__(self, transport: Transport) -> None:
        if not transport.is_modbus:
            raise HalError(f"transport {transport.kind!r} is not a Modbus transport")
        self.transport = transport
        self.unit = transport.unit
        self.stats = LinkStats(transport.describe())
        self.on_connect: list[Callable[[], None]] = []
        self._backoff = Backoff(transport.backoff_initial_s, transport.backoff_max_s)
        self._client: ModbusTcpClient | ModbusSerialClient | None = None
        self._rx_len = 0  # bytes received during the current attempt (any: a bad frame, not a timeout)
        self._ever_connected = False
        # RTU framing has no transaction id: late replies must be drained, not parsed (module notes)
        self._rtu = transport.kind in ("modbus-rtu", "modbus-rtu-tcp")
        self._resync = False  # an attempt failed on an RTU link: wait its late reply out first
        # 3.5 character times of 11 bits at the line's rate (the RTU inter-frame gap), at least 2 ms
        baud = transport.baud if transport.kind == "modbus-rtu" else 0
        self._quiet_s = max(0.002, 3.5 * 11 / baud) if baud else 0.002
        self._owner = OwnerThread(f"hal-link {transport.describe()}")
        if _PYMODBUS_LOG.level == logging.NOTSET:
            _PYMODBUS_LOG.setLevel(logging.CRITICAL)

    # -- lifecycle ----------------------------------------------------------------------------------
    def open(self) -> None:
        """Connect now; :class:`LinkLost` if the device cannot be reached."""
        self._owner.call(self._connect_now)

    def close(self) -> None:
        def _close() -> None:
            if self._client is not None:
                self._client.close()
                self._client = None
            self.stats.record_state("closed")

        with contextlib.suppress(HalError):
            self._owner.call(_close)
        self._owner.close()

    @property
    def up(self) -> bool:
        return self.stats.state == "up"

    # -- requests (each runs on the owner thread) ---------------------------------------------------
    def read_input_registers(self, address: int, count: int) -> list[int]:
        return self._owner.call(lambda: self.read_input_now(address, count))

    def read_holding_registers(self, address: int, count: int) -> list[int]:
        return self._owner.call(
            lambda: self.transact(
                f"read holding registers {address}..{address + count - 1}",
                lambda c: c.read_holding_registers(address, count=count, device_id=self.unit),
                lambda r: _registers(r, 3, count),
            )
        )

    def write_registers(self, address: int, values: list[int]) -> None:
        self._owner.call(lambda: self.write_registers_now(address, values))

    def write_registers_now(self, address: int, values: list[int]) -> None:
        if len(values) == 1:
            self.transact(
                f"write holding register {address}",
                lambda c: c.write_register(address, values[0], device_id=self.unit),
                lambda r: _function(r, 6),
            )
        else:
            self.transact(
                f"write holding registers {address}..{address + len(values) - 1}",
                lambda c: c.write_registers(address, values, device_id=self.unit),
                lambda r: _function(r, 16),
            )

    def write_coil(self, address: int, value: bool) -> None:
        self._owner.call(lambda: self.write_coil_now(address, value))

    def write_coil_now(self, address: int, value: bool) -> None:
        """Owner thread only (from :meth:`call` or a hook)."""
        self.transact(
            f"write coil {address}",
            lambda c: c.write_coil(address, bool(value), device_id=self.unit),
            lambda r: _function(r, 5),
        )

    def read_input_now(self, address: int, count: int) -> list[int]:
        """Owner thread only (from :meth:`call` or a hook)."""
        return self.transact(
            f"read input registers {address}..{address + count - 1}",
            lambda c: c.read_input_registers(address, count=count, device_id=self.unit),
            lambda r: _registers(r, 4, count),
        )

    def read_coils(self, address: int, count: int) -> list[bool]:
        return self._owner.call(
            lambda: self.transact(
                f"read coils {address}..{address + count - 1}",
                lambda c: c.read_coils(address, count=count, device_id=self.unit),
                lambda r: list(_function(r, 1).bits[:count]),
            )
        )

    def call(self, fn: Callable[[], Any]) -> Any:
        """Run ``fn`` on the owner thread (to group several requests without interleaving)."""
        return self._owner.call(fn)

    def submit(self, fn: Callable[[], Any]):
        return self._owner.submit(fn)

    # -- the machinery (owner thread only) ----------------------------------------------------------
    def _trace(self, sending: bool, data: bytes) -> bytes:
        if not sending and data:
            self._rx_len = max(self._rx_len, len(data))  # pymodbus passes all it has received so far
        return data

    def _make_client(self) -> ModbusTcpClient | ModbusSerialClient:
        t = self.transport
        common: dict[str, Any] = {"timeout": t.timeout_s, "retries": 0, "trace_packet": self._trace}
        if t.kind == "modbus-tcp":
            client = ModbusTcpClient(t.host, port=t.port, framer=FramerType.SOCKET, **common)
        elif t.kind == "modbus-rtu-tcp":
            client = ModbusTcpClient(t.host, port=t.port, framer=FramerType.RTU, **common)
        else:
            client = ModbusSerialClient(
                t.device,
                framer=FramerType.RTU,
                baudrate=t.baud,
                bytesize=t.bytesize,
                parity=t.parity,
                stopbits=t.stopbits,
                **common,
            )
        # The link decides when a connection is dead, not pymodbus' no-response counter.
        client.set_max_no_responses(1 << 30)
        return client

    def _connect_now(self) -> None:
        if self._client is not None:
            return
        if self._ever_connected:
            self.stats.record_reconnect_attempt()
        client = self._make_client()
        if not client.connect():
            client.close()
            self._backoff.failed()
            self.stats.record_error("connection", f"cannot connect to {self.transport.describe()}")
            raise LinkLost(
                f"cannot connect to {self.transport.describe()}: check that the device (or `softhand sim`) "
                f"is running and the address in rig.toml; retrying in {self._backoff.delay_s:.2f} s",
                "connection",
            )
        self._client = client
        self._ever_connected = True
        self._backoff.reset()
        self.stats.record_state("up")
        try:
            for hook in self.on_connect:
                hook()
        except HalError:
            self._drop()
            raise

    def _ensure_connected(self) -> ModbusTcpClient | ModbusSerialClient:
        if self._client is None:
            if not self._backoff.ready():
                raise LinkLost(
                    f"{self.transport.describe()} is down ({self.stats.last_error}); "
                    f"next reconnect attempt in {self._backoff.wait_s() * 1e3:.0f} ms",
                    "connection",
                )
            self._connect_now()
        assert self._client is not None
        return self._client

    def _drop(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
        self._resync = False  # a new connection has no late reply in flight (a reopened port's bytes are
        # still dropped before the first request)
        self._backoff.failed()
        self.stats.record_state("down")

    def _drop_stale(self, client: ModbusTcpClient | ModbusSerialClient, wait: bool) -> None:
        """Discard the bytes waiting on an RTU link; with ``wait`` (an attempt just failed), also what
        arrives until the line has been quiet for ``_quiet_s`` (at most one timeout): the late reply."""
        sock = getattr(client, "socket", None)
        if sock is None:
            return
        start = time.perf_counter()
        hard = start + self.transport.timeout_s  # never more than one timeout here, even on a noisy line
        first = start + (self.transport.timeout_s if wait else 0.0)  # how long a late reply may take to begin
        dropped = 0
        while (now := time.perf_counter()) < hard:
            # until bytes come, wait for a late reply to begin; once they flow, for the gap after it
            timeout = min(self._quiet_s, hard - now) if dropped else max(0.0, first - now)
            try:
                ready, _, _ = select.select([sock], [], [], timeout)
            except (OSError, ValueError):  # closed under us: the next request reports it
                return
            if not ready:
                break
            try:
                data = sock.read(sock.in_waiting or 1) if hasattr(sock, "in_waiting") else sock.recv(4096)
            except OSError:
                break
            if not data:
                break
            dropped += len(data)
        if dropped:
            self.stats.record_error("stale", f"dropped {dropped} late byte(s) before the next request")

    def transact(self, what: str, op: Callable[[Any], Any], check: Callable[[Any], Any]) -> Any:
        """One request with retries and classification; owner thread only. ``op(client)`` sends it,
        ``check(reply)`` validates and converts the reply (raising :class:`BadReply`)."""
        client = self._ensure_connected()
        t = self.transport
        start = time.perf_counter()
        attempts = 0
        kind, detail = "timeout", ""
        while attempts <= t.retries:
            attempts += 1
            self._rx_len = 0
            if self._rtu:
                self._drop_stale(client, wait=self._resync)
                self._resync = True  # until this attempt has succeeded
            try:
                reply = op(client)
            except ConnectionException as exc:
                self.stats.record_error("connection", f"{what}: {exc}")
                self.stats.record_failed(attempts)
                self._drop()
                raise LinkLost(
                    f"{t.describe()}: connection lost during {what} ({exc}); reconnecting with backoff",
                    "connection",
                ) from None
            except ModbusIOException as exc:
                kind = "bad_frame" if self._rx_len else "timeout"
                detail = str(exc)
                self.stats.record_error(kind, f"{what}: {kind}")
                continue
            except (ModbusException, ValueError, IndexError, TypeError) as exc:
                # pymodbus could not make sense of what came back
                kind, detail = "bad_frame", str(exc)
                self.stats.record_error(kind, f"{what}: {exc}")
                continue
            if reply.isError():
                self._resync = False  # an exception reply is a whole answer: nothing late to wait for
                code = int(getattr(reply, "exception_code", 0))
                self.stats.record_error("exception", f"{what}: exception code {code}", code=code)
                self.stats.record_failed(attempts)
                raise DeviceException(
                    f"{t.describe()}: device refused {what} with Modbus exception code {code} "
                    f"({_EXCEPTION_NAMES.get(code, 'unknown')}); check the register map in rig.toml",
                    code,
                )
            try:
                value = check(reply)
            except BadReply as exc:
                kind, detail = "bad_frame", str(exc)
                self.stats.record_error(kind, f"{what}: {exc}")
                continue
            # an RTU frame (address, function, data, CRC) that came with more bytes behind it may be a
            # late answer to an earlier request with the real one following: asked again
            extra = self._rx_len - (4 + len(reply.encode())) if self._rtu else 0
            if extra > 0:
                kind, detail = (
                    "stale",
                    f"{extra} byte(s) came with the reply, which may answer an earlier request",
                )
                self.stats.record_error(kind, f"{what}: {detail}")
                continue
            self.stats.record_ok(time.perf_counter() - start, attempts)
            self._resync = False
            return value
        self.stats.record_failed(attempts)
        self._drop()
        tail = f"; {detail}" if detail and kind in ("bad_frame", "stale") else ""
        raise LinkLost(
            f"{t.describe()}: no valid reply to {what} in {attempts} attempt(s) "
            f"of {t.timeout_s * 1e3:.0f} ms (last: {kind}{tail}); "
            "the device watchdog will vent the rig; reconnecting with backoff",
            kind,
        )


_EXCEPTION_NAMES = {
    1: "illegal function",
    2: "illegal data address",
    3: "illegal data value",
    4: "device failure",
    5: "acknowledge",
    6: "device busy",
    10: "gateway path unavailable",
    11: "gateway target failed to respond",
}


def _function(reply: Any, code: int) -> Any:
    if reply.function_code != code:
        raise BadReply(f"reply has function code {reply.function_code}, expected {code}")
    return reply


def _registers(reply: Any, code: int, count: int) -> list[int]:
    _function(reply, code)
    regs = list(reply.registers)
    if len(regs) != count:
        raise BadReply(f"reply holds {len(regs)} registers, asked for {count}")
    return regs

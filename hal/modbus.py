"""Modbus links (TCP, RTU on a serial port, RTU over TCP) on pymodbus 3.16's synchronous clients.

A :class:`ModbusLink` owns one pymodbus client on its own thread (:class:`hal.link.OwnedLink`).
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

import logging
import select
import socket
import time
from collections.abc import Callable
from typing import Any

from pymodbus.client import ModbusSerialClient, ModbusTcpClient
from pymodbus.exceptions import ConnectionException, ModbusException, ModbusIOException
from pymodbus.framer import FramerType

from hal.config import Transport
from hal.errors import BadReply, DeviceException, HalError
from hal.link import OwnedLink, Retry

# pymodbus logs every failed attempt at ERROR; the link counts and reports them itself.
_PYMODBUS_LOG = logging.getLogger("pymodbus.logging")


class ModbusLink(OwnedLink):
    """One Modbus connection, all its calls on one owner thread (lifecycle, backoff and retries in
    :class:`hal.link.OwnedLink`; here the pymodbus client and the RTU late-reply guard)."""

    # pymodbus wraps some socket failures in ConnectionException and lets others (a reset while it
    # reads, a broken pipe while it writes) escape as the OSError itself: both mean the link is gone
    connection_errors = (ConnectionException, OSError)

    def __init__(self, transport: Transport) -> None:
        if not transport.is_modbus:
            raise HalError(f"transport {transport.kind!r} is not a Modbus transport")
        super().__init__(transport, f"hal-link {transport.describe()}")
        self.unit = transport.unit
        self._client: ModbusTcpClient | ModbusSerialClient | None = None
        self._rx_len = 0  # bytes received during the current attempt (any: a bad frame, not a timeout)
        # RTU framing has no transaction id: late replies must be drained, not parsed (module notes)
        self._rtu = transport.kind in ("modbus-rtu", "modbus-rtu-tcp")
        self._resync = False  # an attempt failed on an RTU link: wait its late reply out first
        # 3.5 character times of 11 bits at the line's rate (the RTU inter-frame gap), at least 2 ms
        baud = transport.baud if transport.kind == "modbus-rtu" else 0
        self._quiet_s = max(0.002, 3.5 * 11 / baud) if baud else 0.002
        #: ``(address, count)`` of input registers the first connection reads before the device
        #: watchdog is armed (:meth:`hal.link.OwnedLink._warm_up`); set by the rig from its map
        self.warm_read: tuple[int, int] | None = None
        if _PYMODBUS_LOG.level == logging.NOTSET:
            _PYMODBUS_LOG.setLevel(logging.CRITICAL)

    # -- requests (each runs on the owner thread) ---------------------------------------------------
    def read_input_registers(self, address: int, count: int) -> list[int]:
        return self._owner.call(lambda: self.read_input_now(address, count))

    def read_holding_registers(self, address: int, count: int) -> list[int]:
        return self._owner.call(
            lambda: self.request(
                f"read holding registers {address}..{address + count - 1}",
                lambda c: c.read_holding_registers(address, count=count, device_id=self.unit),
                lambda r: _registers(r, 3, count),
            )
        )

    def write_registers(self, address: int, values: list[int]) -> None:
        self._owner.call(lambda: self.write_registers_now(address, values))

    def write_registers_now(self, address: int, values: list[int]) -> None:
        """Owner thread only (from :meth:`call` or a hook)."""
        if len(values) == 1:
            self.request(
                f"write holding register {address}",
                lambda c: c.write_register(address, values[0], device_id=self.unit),
                lambda r: _function(r, 6),
            )
        else:
            self.request(
                f"write holding registers {address}..{address + len(values) - 1}",
                lambda c: c.write_registers(address, values, device_id=self.unit),
                lambda r: _function(r, 16),
            )

    def write_coil(self, address: int, value: bool) -> None:
        self._owner.call(lambda: self.write_coil_now(address, value))

    def write_coil_now(self, address: int, value: bool) -> None:
        """Owner thread only (from :meth:`call` or a hook)."""
        self.request(
            f"write coil {address}",
            lambda c: c.write_coil(address, bool(value), device_id=self.unit),
            lambda r: _function(r, 5),
        )

    def read_input_now(self, address: int, count: int) -> list[int]:
        """Owner thread only (from :meth:`call` or a hook)."""
        return self.request(
            f"read input registers {address}..{address + count - 1}",
            lambda c: c.read_input_registers(address, count=count, device_id=self.unit),
            lambda r: _registers(r, 4, count),
        )

    def read_coils(self, address: int, count: int) -> list[bool]:
        return self._owner.call(
            lambda: self.request(
                f"read coils {address}..{address + count - 1}",
                lambda c: c.read_coils(address, count=count, device_id=self.unit),
                lambda r: list(_function(r, 1).bits[:count]),
            )
        )

    # -- the transport (owner thread only) ----------------------------------------------------------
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
        # The link decides when a connection is dead, not pymodbus' no-response counter. pymodbus 3.16's
        # setter changes only the counter's reset value: until a first reply, the counter it starts
        # with (retries + 3 = 3) still closes the connection after 4 timeouts (a slow start looked like
        # a dead device: "No response received ... CLOSING CONNECTION"), so the counter is set too.
        client.set_max_no_responses(1 << 30)
        transaction = getattr(client, "transaction", None)
        if transaction is not None and hasattr(transaction, "count_until_disconnect"):
            transaction.count_until_disconnect = 1 << 30
        return client

    def _open_transport(self) -> None:
        client = self._make_client()
        t = self.transport
        if isinstance(client, ModbusTcpClient):
            # the socket made here, not in client.connect(), which logs the reason and returns False:
            # the fault names it (refused, reset, unreachable)
            try:
                client.socket = socket.create_connection((t.host, t.port), timeout=t.timeout_s)
            except OSError as exc:
                client.close()
                raise ConnectionException(str(exc) or type(exc).__name__) from None
        if not client.connect():
            client.close()
            raise ConnectionException(f"cannot connect to {t.describe()}")
        self._client = client

    def _close_transport(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
        self._resync = False  # a new connection has no late reply in flight (a reopened port's bytes are
        # still dropped before the first request)

    def _is_open(self) -> bool:
        return self._client is not None

    def _warm_up(self) -> None:
        if self.warm_read is not None:
            self.read_input_now(*self.warm_read)

    def _cannot_connect(self, exc: BaseException) -> tuple[str, str]:
        where = self.transport.describe()
        reason = str(exc).removeprefix("Modbus Error: ").removeprefix("[Connection] ")
        return (
            f"cannot connect to {where} ({reason})",
            f"cannot connect to {where} ({reason}): check that the device (or `softhand sim`) "
            "is running and the address in rig.toml",
        )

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

    def request(self, what: str, op: Callable[[Any], Any], check: Callable[[Any], Any]) -> Any:
        """One request with retries and classification; owner thread only. ``op(client)`` sends it,
        ``check(reply)`` validates and converts the reply (raising :class:`BadReply`)."""
        return self.transact(what, lambda: self._attempt(what, op, check))

    def _attempt(self, what: str, op: Callable[[Any], Any], check: Callable[[Any], Any]) -> Any:
        client = self._client
        assert client is not None
        self._rx_len = 0
        if self._rtu:
            self._drop_stale(client, wait=self._resync)
            self._resync = True  # until this attempt has succeeded
        try:
            reply = op(client)
        except ModbusIOException as exc:
            kind = "bad_frame" if self._rx_len else "timeout"
            raise Retry(kind, kind, str(exc)) from None
        except ConnectionException:
            raise
        except (ModbusException, ValueError, IndexError, TypeError) as exc:
            # pymodbus could not make sense of what came back
            raise Retry("bad_frame", str(exc), str(exc)) from None
        if reply.isError():
            self._resync = False  # an exception reply is a whole answer: nothing late to wait for
            code = int(getattr(reply, "exception_code", 0))
            self.stats.record_error("exception", f"{what}: exception code {code}", code=code)
            raise DeviceException(
                f"{self.transport.describe()}: device refused {what} with Modbus exception code {code} "
                f"({_EXCEPTION_NAMES.get(code, 'unknown')}); check the register map in rig.toml",
                code,
            )
        try:
            value = check(reply)
        except BadReply as exc:
            raise Retry("bad_frame", str(exc), str(exc)) from None
        # an RTU frame (address, function, data, CRC) that came with more bytes behind it may be a
        # late answer to an earlier request with the real one following: asked again
        extra = self._rx_len - (4 + len(reply.encode())) if self._rtu else 0
        if extra > 0:
            detail = f"{extra} byte(s) came with the reply, which may answer an earlier request"
            raise Retry("stale", detail, detail)
        self._resync = False
        return value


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

"""pymodbus 3.16 servers in front of a :class:`SimRigDevice`.

The register map comes from the rig file: one ``pymodbus.simulator.SimDevice`` with separate coil,
discrete-input, holding and input blocks holding exactly the declared addresses (anything else earns
an illegal-address exception, as on a real module). Its async ``action`` hook sees every request:
it advances the plant, fills the input registers, hands writes to the device and applies the
exception and late-reply faults. The other link faults act on the outgoing bytes through the
server's ``trace_packet`` hook.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import tty
from collections.abc import Callable

from pymodbus.constants import ExcCodes
from pymodbus.framer import FramerType
from pymodbus.server import ModbusSerialServer, ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice

from hal.errors import HalError
from sim.device import SimRigDevice

logging.getLogger("pymodbus.logging").setLevel(logging.CRITICAL)


def build_simdevice(device: SimRigDevice) -> SimDevice:
    """The pymodbus device serving ``device``'s register map."""
    cfg = device.config
    holding = [SimData(c.setpoint_register, count=c.width, datatype=DataType.REGISTERS) for c in cfg.channels]
    inputs = [SimData(c.pressure_register, count=c.width, datatype=DataType.REGISTERS) for c in cfg.channels]
    if cfg.watchdog.register is not None:
        holding.append(SimData(cfg.watchdog.register, datatype=DataType.REGISTERS))
    if cfg.status.register is not None:
        inputs.append(SimData(cfg.status.register, datatype=DataType.REGISTERS))
    coil_addrs = [cfg.pump_coil, cfg.vent_coil, cfg.watchdog.clear_coil]
    coil_addrs.append(cfg.trigger.coil if cfg.trigger else None)
    coils = [SimData(a, values=False, datatype=DataType.BITS) for a in coil_addrs if a is not None]
    coils = coils or [SimData(0, values=False, datatype=DataType.BITS)]
    discrete = [SimData(0, values=False, datatype=DataType.BITS)]  # none declared; pymodbus needs a block

    async def action(
        function_code: int,
        start_address: int,
        address: int,
        count: int,
        registers: list[int],
        set_values: list[int] | list[bool] | None,
    ) -> ExcCodes | None:
        device.advance()
        if fault := device.faults.take("exception_reply"):
            return (
                ExcCodes(fault.params["code"])
                if fault.params["code"] in set(ExcCodes)
                else ExcCodes.DEVICE_FAILURE
            )
        if fault := device.faults.take("late_reply"):
            await asyncio.sleep(float(fault.params["delay_s"]))
            device.advance()
        if function_code in (3, 4):
            # the server's memory follows the device, which clears its setpoints after a trip
            words = device.input_words() if function_code == 4 else device.holding_words()
            for addr, word in words.items():
                i = addr - start_address
                if 0 <= i < len(registers):
                    registers[i] = word
        elif function_code in (6, 16) and set_values is not None:
            if not device.write_holding(address, [int(v) for v in set_values]):
                return ExcCodes.ILLEGAL_ADDRESS
        elif function_code in (5, 15) and set_values is not None:
            device.write_coils(address, [bool(v) for v in set_values])
        return None

    return SimDevice(
        id=cfg.transport.unit if cfg.transport.is_modbus else 1,
        simdata=(coils, discrete, holding, inputs),
        action=action,
    )


def reply_tamper(device: SimRigDevice, framing: str) -> Callable[[bool, bytes], bytes]:
    """A ``trace_packet`` hook applying the byte-level faults to outgoing replies."""

    def trace(sending: bool, data: bytes) -> bytes:
        if not sending or not data:
            return data
        faults = device.faults
        if faults.take("no_reply"):
            return b""
        if faults.take("truncated_frame"):
            return data[: max(1, len(data) // 2)]
        if faults.take("corrupt_frame"):
            b = bytearray(data)
            if framing == "socket" and len(b) >= 4:
                b[2] ^= 0x5A  # protocol id must be 0: the frame is rejected, not misread
            else:
                b[-1] ^= 0xFF  # the CRC's second byte
            return bytes(b)
        return data

    return trace


async def start_tcp(
    device: SimRigDevice, host: str, port: int, framing: str = "socket"
) -> tuple[ModbusTcpServer, int]:
    """Serve Modbus TCP (``framing="socket"``) or RTU over TCP (``"rtu"``); returns (server, port)."""
    server = ModbusTcpServer(
        build_simdevice(device),
        framer=FramerType.SOCKET if framing == "socket" else FramerType.RTU,
        address=(host, port),
        trace_packet=reply_tamper(device, framing),
    )
    try:
        await server.serve_forever(background=True)
    except RuntimeError:
        raise HalError(
            f"cannot serve Modbus on {host}:{port} (is the port in use? --port 0 picks a free one)"
        ) from None
    bound = server.transport.sockets[0].getsockname()[1]  # type: ignore[union-attr]
    return server, int(bound)


class PtyPair:
    """Two pseudo-terminals whose masters are bridged: what one slave sends, the other receives.

    Like ``socat pty,raw pty,raw``: a server opens one slave, a client the other, both by path. The
    slaves stay open here (raw mode), so a client that closes and reopens finds the line as it left it.
    """

    def __init__(self) -> None:
        self.m1, s1 = os.openpty()
        self.m2, s2 = os.openpty()
        for s in (s1, s2):
            tty.setraw(s)
        self.s1, self.s2 = s1, s2
        self.server_path = os.ttyname(s1)
        self.client_path = os.ttyname(s2)
        for m in (self.m1, self.m2):
            os.set_blocking(m, False)

    def start(self, loop: asyncio.AbstractEventLoop) -> None:
        loop.add_reader(self.m1, self._pump, self.m1, self.m2)
        loop.add_reader(self.m2, self._pump, self.m2, self.m1)

    @staticmethod
    def _pump(src: int, dst: int) -> None:
        try:
            data = os.read(src, 4096)
        except (BlockingIOError, OSError):
            return
        if data:
            # If nobody reads the other side the bytes are lost, as on an open RS-485 line.
            with contextlib.suppress(OSError):
                os.write(dst, data)

    def close(self, loop: asyncio.AbstractEventLoop | None = None) -> None:
        for fd in (self.m1, self.m2):
            if loop is not None:
                loop.remove_reader(fd)
        for fd in (self.m1, self.m2, self.s1, self.s2):
            with contextlib.suppress(OSError):
                os.close(fd)


async def start_rtu_pty(device: SimRigDevice, baud: int = 115200) -> tuple[ModbusSerialServer, PtyPair]:
    """Serve Modbus RTU on a pty pair; clients open ``pair.client_path``."""
    pair = PtyPair()
    pair.start(asyncio.get_running_loop())
    server = ModbusSerialServer(
        build_simdevice(device),
        framer=FramerType.RTU,
        port=pair.server_path,
        baudrate=baud,
        trace_packet=reply_tamper(device, "rtu"),
    )
    await server.serve_forever(background=True)
    return server, pair

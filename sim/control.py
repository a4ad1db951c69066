"""The simulated rig's control channel: JSON lines over TCP on loopback.

One request per line, one reply per line, ``{"ok": true, ...}`` or ``{"ok": false, "error": "..."}``.
Requests (``docs/hal.md`` lists them with examples):

- ``{"cmd": "ping"}``
- ``{"cmd": "fault", "name": "no_reply", "count": 3}``, with ``delay_s``, ``code`` or ``channel`` as the
  fault takes them (:mod:`sim.faults`)
- ``{"cmd": "clear", "name": "leak"}`` (without ``name``: every fault)
- ``{"cmd": "faults"}``: active faults and how often each has acted
- ``{"cmd": "truth"}``: the plant's true state (:class:`sim.plant.TrueState`) now
- ``{"cmd": "device"}``: watchdog, trips, trigger pulses, status word
- ``{"cmd": "endpoints"}``

:class:`SimControl` is the client tests use, from any process.
"""

from __future__ import annotations

import asyncio
import json
import socket
from typing import Any

from hal.errors import HalError


class ControlServer:
    """Serves the control channel for a running :class:`sim.app.SimApp`."""

    def __init__(self, app: Any) -> None:
        self.app = app
        self.server: asyncio.Server | None = None

    async def start(self, host: str, port: int) -> int:
        self.server = await asyncio.start_server(self._client, host, port)
        return int(self.server.sockets[0].getsockname()[1])

    async def close(self) -> None:
        if self.server is not None:
            self.server.close()
            await self.server.wait_closed()

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            while line := await reader.readline():
                try:
                    request = json.loads(line)
                    if not isinstance(request, dict):
                        raise HalError("a request must be a JSON object")
                    reply = {"ok": True, **self.handle(request)}
                except (HalError, ValueError, TypeError, KeyError) as exc:
                    reply = {"ok": False, "error": str(exc)}
                writer.write(json.dumps(reply).encode() + b"\n")
                await writer.drain()
        except (ConnectionError, asyncio.IncompleteReadError):
            pass
        finally:
            writer.close()

    def handle(self, request: dict[str, Any]) -> dict[str, Any]:
        app = self.app
        cmd = request.get("cmd")
        if cmd == "ping":
            return {}
        if cmd == "fault":
            params = {k: v for k, v in request.items() if k not in ("cmd", "name", "count")}
            fault = app.faults.set(str(request.get("name")), request.get("count"), **params)
            app.faults_changed()
            return {"fault": fault.to_dict()}
        if cmd == "clear":
            app.faults.clear(request.get("name"))
            app.faults_changed()
            return {}
        if cmd == "faults":
            return app.faults.snapshot()
        if cmd == "truth":
            return {"truth": app.device.sync().to_dict()}
        if cmd == "device":
            app.device.sync()
            counters = app.device.counters()
            if app.board is not None:
                counters["board_lines"] = app.board.lines
                counters["board_rejected"] = app.board.rejected
            return {"device": counters}
        if cmd == "endpoints":
            return {"endpoints": dict(app.endpoints)}
        raise HalError(
            f"unknown command {cmd!r}; commands are ping, fault, clear, faults, truth, device, endpoints"
        )


class SimControl:
    """A client of the control channel (``host:port`` as ``softhand sim`` prints it after ``control:``)."""

    def __init__(self, address: str, timeout_s: float = 5.0) -> None:
        host, _, port = address.rpartition(":")
        self.sock = socket.create_connection((host, int(port)), timeout=timeout_s)
        self.file = self.sock.makefile("rwb")

    def request(self, cmd: str, **params: Any) -> dict[str, Any]:
        self.file.write(json.dumps({"cmd": cmd, **params}).encode() + b"\n")
        self.file.flush()
        line = self.file.readline()
        if not line:
            raise HalError("the simulated rig closed its control channel")
        reply = json.loads(line)
        if not reply.pop("ok"):
            raise HalError(f"simulated rig refused {cmd}: {reply['error']}")
        return reply

    def fault(self, name: str, count: int | None = None, **params: Any) -> dict[str, Any]:
        return self.request("fault", name=name, count=count, **params)["fault"]

    def clear(self, name: str | None = None) -> None:
        self.request("clear", name=name)

    def faults(self) -> dict[str, Any]:
        return self.request("faults")

    def truth(self) -> dict[str, Any]:
        return self.request("truth")["truth"]

    def device(self) -> dict[str, Any]:
        return self.request("device")["device"]

    def close(self) -> None:
        self.file.close()
        self.sock.close()

    def __enter__(self) -> SimControl:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

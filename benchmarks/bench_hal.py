"""HAL control-cycle rate against a bare pymodbus client, and RTU against its wire-time limit.

One control cycle is what the runner does: ``read_pressures()``, judge the fresh reading, then
``write_setpoints()`` (two calls, two requests). The bare pymodbus client makes the same two requests.
Both talk Modbus TCP to the same ``softhand sim`` in another process, in alternating blocks so drift on a
shared machine hits both alike. Target: the HAL keeps at least 80 % of the bare rate. For RTU the
wire-time limit of the same cycle at 115200 baud (bytes × 11 bits / baud plus a 1.75 ms inter-frame gap
per frame) is printed beside what the HAL reaches over the pty (which has no baud-rate limit of its own).
"""

from __future__ import annotations

import time

import numpy as np
from pymodbus.client import ModbusTcpClient

import hal
from sim.process import SimProcess

BLOCK = 25  # cycles per block; blocks of the two clients alternate
REPEATS = 80
BAUD = 115200
N = 9


def _bare_block(client: ModbusTcpClient, n: int) -> np.ndarray:
    values = [200] * N  # 20.0 kPa, int16 at 0.1 kPa
    lat = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter()
        r = client.read_input_registers(0, count=N, device_id=1)
        w = client.write_registers(0, values, device_id=1)
        lat[i] = time.perf_counter() - t0
        if r.isError() or w.isError() or len(r.registers) != N:
            raise RuntimeError("bare client got an error reply")
    return lat


def _hal_block(rig, n: int) -> np.ndarray:
    """The runner's cycle: read the pressures, then write the setpoints."""
    target = np.full(N, 20.0)
    lat = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter()
        rig.read_pressures()
        rig.write_setpoints(target)
        lat[i] = time.perf_counter() - t0
    return lat


def rtu_cycle_bytes(n: int = N) -> int:
    """Bytes on the wire for one cycle in RTU framing (requests and replies, CRC included)."""
    read_req = 1 + 1 + 2 + 2 + 2
    read_resp = 1 + 1 + 1 + 2 * n + 2
    write_req = 1 + 1 + 2 + 2 + 1 + 2 * n + 2
    write_resp = 1 + 1 + 2 + 2 + 2
    return read_req + read_resp + write_req + write_resp


def rtu_wire_limit_s(baud: int = BAUD, n: int = N) -> float:
    """The shortest possible cycle on an RTU line: 11 bits per byte (start, 8 data, parity/stop, stop)
    and the 1.75 ms silent interval Modbus requires before each of the four frames above 19200 baud."""
    return rtu_cycle_bytes(n) * 11 / baud + 4 * 1.75e-3


def _ms(lat: np.ndarray) -> str:
    p50, p99 = np.percentile(lat * 1e3, [50, 99])
    return f"p50 {p50:.3f} ms, p99 {p99:.3f} ms"


def _tcp(sim: SimProcess) -> list[str]:
    host, port = sim.address()
    # generous timeouts on both: a loaded machine must not turn the measurement into a fault test
    bare = ModbusTcpClient(host, port=port, timeout=0.5, retries=2)
    if not bare.connect():
        raise RuntimeError("bare pymodbus client could not connect")
    rig = hal.open_rig(sim.rig_config(timeout_s=0.5))
    rig.vent(False)
    _bare_block(bare, 100)  # warm up both
    _hal_block(rig, 100)
    runs: dict[str, list[np.ndarray]] = {"bare": [], "hal": []}
    cpu = dict.fromkeys(runs, 0.0)
    blocks = {"bare": lambda: _bare_block(bare, BLOCK), "hal": lambda: _hal_block(rig, BLOCK)}
    for _ in range(REPEATS):
        for name, block in blocks.items():
            c0 = time.process_time()
            runs[name].append(block())
            cpu[name] += time.process_time() - c0
    bare.close()
    # rates per block, and the ratio of neighbouring blocks: other load on a shared machine comes and
    # goes, and the median of paired ratios is what survives it
    rates = {k: np.array([len(b) / b.sum() for b in v]) for k, v in runs.items()}
    ratio = float(np.median(rates["hal"] / rates["bare"]))
    lat = {k: np.concatenate(v) for k, v in runs.items()}
    stats = rig.link_stats()
    rig.close()
    per = {k: cpu[k] / (REPEATS * BLOCK) * 1e6 for k in cpu}
    verdict = "ok" if ratio >= 0.8 else "BELOW TARGET"
    return [
        f"modbus-tcp bare pymodbus client (read + write): {np.median(rates['bare']):.0f} cycles/s "
        f"({_ms(lat['bare'])})",
        f"modbus-tcp HAL read_pressures + write_setpoints: {np.median(rates['hal']):.0f} cycles/s "
        f"({_ms(lat['hal'])})",
        f"client-process CPU per cycle: bare {per['bare']:.0f} us, HAL {per['hal']:.0f} us "
        "(all threads of this process)",
        f"HAL / bare rate, the runner's cycle: {ratio:.2f} (target >= 0.80: {verdict})",
        f"HAL link: {stats['transactions']} transactions, errors {stats['errors'] or 'none'}, "
        f"transaction p50 {stats['latency_ms']['p50']:.3f} ms, p99 {stats['latency_ms']['p99']:.3f} ms",
    ]


def run() -> list[str]:
    with SimProcess(rtu_pty=True) as sim:
        lines = _tcp(sim)
        rtu = hal.open_rig(sim.rig_config("modbus-rtu", timeout_s=0.1))
        rtu.vent(False)
        _hal_block(rtu, 20)
        r = _hal_block(rtu, 300)
        rtu.close()
    limit = rtu_wire_limit_s()
    lines.append(
        f"modbus-rtu wire-time limit at {BAUD} baud: {1 / limit:.1f} cycles/s "
        f"({limit * 1e3:.2f} ms: {rtu_cycle_bytes()} bytes x 11 bits + 4 x 1.75 ms gaps)"
    )
    lines.append(f"modbus-rtu HAL over the pty:  {len(r) / r.sum():.1f} cycles/s ({_ms(r)})")
    return lines


if __name__ == "__main__":  # pragma: no cover
    print("\n".join(run()))

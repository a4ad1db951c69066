"""The pieces of a Modbus rig that need no socket: request planning and the owner thread."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

import hal
from hal.config import parse_rig
from hal.modbus_rig import ModbusRig
from hal.owner import OwnerThread

SIM = (Path(__file__).resolve().parents[2] / "examples" / "rigs" / "sim.toml").read_text()


def test_the_default_map_is_one_request_per_direction() -> None:
    rig = ModbusRig(parse_rig(SIM, "sim.toml"))
    try:
        assert rig.batches == {"read": 1, "write": 1}
    finally:
        rig.link.close()


def test_gaps_and_two_register_types_change_the_plan() -> None:
    text = SIM.replace(
        "[channels.P3]\nsetpoint_register = 8\npressure_register = 8",
        "[channels.P3]\nsetpoint_register = 20\npressure_register = 8",
    )
    text = text.replace("[channels.F1]\n", '[channels.F1]\ndata_type = "float32"\n').replace(
        '[channels.F1]\ndata_type = "float32"\nsetpoint_register = 0         # holding\npressure_register = 0         # input',
        '[channels.F1]\ndata_type = "float32"\nsetpoint_register = 30\npressure_register = 30',
    )
    rig = ModbusRig(parse_rig(text, "gappy.toml"))
    try:
        # reads: F1 at 30..31 apart from F2..P3 at 1..8; writes: F1 30..31 (+ P3 at 20 is separate) and F2..P2
        assert rig.batches == {"read": 2, "write": 3}
    finally:
        rig.link.close()


def test_a_board_rig_file_is_not_a_modbus_rig() -> None:
    board = Path(__file__).resolve().parents[2] / "examples" / "rigs" / "board.toml"
    with pytest.raises(hal.HalError, match="not Modbus"):
        ModbusRig(hal.load_rig(board))


def test_owner_thread_runs_calls_in_order_on_its_own_thread_and_passes_errors_back() -> None:
    owner = OwnerThread("test-owner")
    seen: list[tuple[int, str]] = []
    try:
        results = [
            owner.call(lambda i=i: seen.append((i, threading.current_thread().name)) or i) for i in range(5)
        ]
        assert results == list(range(5))
        assert [s[0] for s in seen] == list(range(5)) and {s[1] for s in seen} == {"test-owner"}
        with pytest.raises(ZeroDivisionError):
            owner.call(lambda: 1 / 0)
        # a call made from the owner thread itself runs inline instead of waiting for itself
        assert owner.call(lambda: owner.call(lambda: 42)) == 42
        assert owner.submit(lambda: 7).result(timeout=5) == 7
    finally:
        owner.close()
    with pytest.raises(hal.HalError, match="closed"):
        owner.call(lambda: None)

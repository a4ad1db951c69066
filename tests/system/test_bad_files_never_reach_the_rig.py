"""The worst input files given to ``softhand run``: exit 2 with one line naming the file, no traceback, and
no setpoint ever reaches the simulated rig (in its own process: its write counter does not move and its
holding registers read 0)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from hal.config import Transport
from hal.modbus import ModbusLink
from tests.system.runhelp import ROOT, rig_file
from tests.system.simrig import SimRig

pytestmark = pytest.mark.system

GOOD_TRIAL = '[trial]\nname = "ok"\n[[steps]]\nkind = "set"\npressures_kpa = { F1 = 40 }\n[[steps]]\nkind = "hold"\nduration_s = 0.2\n'
DEEP = '[trial]\nname = "t"\n' + "".join(
    "[[steps" + ".steps" * i + ']]\nkind = "repeat"\ncount = 2\n' for i in range(500)
)
CALIB = (ROOT / "examples" / "calib" / "sim.toml").read_text(encoding="utf-8")

#: (name, which file is bad, its bytes)
CASES = [
    ("repeats-500-deep", "trial", DEEP.encode()),
    ("arrays-5000-deep", "trial", (GOOD_TRIAL + "x = " + "[" * 5000 + "]" * 5000 + "\n").encode()),
    ("binary-trial", "trial", b"\x89PNG\r\n\x1a\n\x00\x00" + bytes(range(256))),
    ("nan-pressure", "trial", GOOD_TRIAL.replace("F1 = 40", "F1 = nan").encode()),
    ("latin-1-trial", "trial", GOOD_TRIAL.replace('"ok"', '"\xe9t\xe9"').encode("latin-1")),
    ("binary-rig", "rig", bytes(range(256)) * 8),
    ("rig-typo", "rig", None),  # the sim's rig with `unit` misspelt
    ("nan-calib", "calib", CALIB.replace("origin_px = [211.5, 190.0]", "origin_px = [nan, 190.0]").encode()),
    ("calib-typo", "calib", CALIB.replace('flip = "none"', 'flipp = "none"').encode()),
]


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    folder = tmp_path_factory.mktemp("worst")
    with SimRig() as sim:
        yield sim, rig_file(sim, folder), folder


def _holding(sim) -> list[int]:
    host, port = sim.address()
    link = ModbusLink(Transport(kind="modbus-tcp", host=host, port=port))
    link.open()
    try:
        return link.read_holding_registers(0, 9)
    finally:
        link.close()


@pytest.mark.timeout(120)
@pytest.mark.parametrize(("name", "bad", "data"), CASES, ids=[c[0] for c in CASES])
def test_the_worst_files_exit_2_in_one_line_and_never_write(sim, name, bad, data):
    sim, rig, folder = sim
    paths = {"trial": folder / "trial.toml", "rig": rig, "calib": folder / "calib.toml"}
    paths["trial"].write_text(GOOD_TRIAL, encoding="utf-8")
    if bad == "rig":
        paths["rig"] = folder / f"{name}.toml"
        text = rig.read_text(encoding="utf-8").replace("unit = 1", "unt = 1").encode()
        paths["rig"].write_bytes(data if data is not None else text)
    else:
        paths[bad] = folder / f"{name}.toml"
        paths[bad].write_bytes(data)
    before = sim.control.device()
    args = ["run", str(paths["trial"]), "--rig", str(paths["rig"]), "--out", str(folder / "runs")]
    args += ["--calib", str(paths["calib"])] if bad == "calib" else ["--no-vision"]
    proc = subprocess.run(
        [sys.executable, "-m", "softhand", *args], cwd=ROOT, capture_output=True, text=True, timeout=90
    )
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stderr.count("\n") == 1, proc.stderr
    assert proc.stderr.startswith(f"softhand: error: {paths[bad]}"), proc.stderr
    after = sim.control.device()
    assert after["writes"] == before["writes"] and after["last_write_ns"] == before["last_write_ns"]
    assert _holding(sim) == [0] * 9
    assert not (folder / "runs").exists()

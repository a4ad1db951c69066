"""A command loads only what it needs: ``softhand sim`` (started by every simulated-rig test and by
``softhand run --sim``) imports none of the reconstruction's, the batch engine's or the UI's libraries."""

from __future__ import annotations

import subprocess
import sys

import pytest

from sim.process import ROOT

HEAVY = ("numba", "scipy", "dask", "distributed", "onnxruntime", "rerun", "textual", "matplotlib", "cv2")


@pytest.mark.timeout(60)
@pytest.mark.parametrize("argv", [["sim", "--help"], ["schema", "rig"]])
def test_a_light_command_imports_no_heavy_library(argv):
    code = (
        "import sys, contextlib, io\n"
        "from softhand.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
        f"    main({argv!r})\n"
        f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=50)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout

"""Run folders: ``{out_dir}/{YYYYmmdd-HHMMSS}-{trial-slug}``, with ``-2``, ``-3``, ... when the name is taken."""

from __future__ import annotations

import re
import time
from pathlib import Path


def slug(text: str) -> str:
    """``text`` as a lower-case file name part: runs of anything but letters and digits become ``-``."""
    return re.sub(r"[^A-Za-z0-9]+", "-", text).strip("-").lower() or "trial"


def make_run_dir(out_dir: Path, trial_name: str) -> Path:
    """Create and return a new, empty run folder for ``trial_name`` under ``out_dir`` (made if missing)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = f"{stamp}-{slug(trial_name)}"
    k = 1
    while True:
        run_dir = out_dir / (base if k == 1 else f"{base}-{k}")
        try:
            run_dir.mkdir()  # exclusive: two runners starting in the same second get different folders
        except FileExistsError:
            k += 1
            continue
        return run_dir

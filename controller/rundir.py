"""Run folders: ``{out_dir}/{YYYYmmdd-HHMMSS}-{trial-slug}``, with ``-2``, ``-3``, ... when the name is taken."""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Any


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


def open_run(runner: Any, trial: Any) -> tuple[Path | None, Any]:
    """A new run folder for ``trial`` and its open :class:`controller.recorder.Recorder`, from a runner's
    recording settings (``out_dir``, ``config``, ``calib``, ``flush_interval_s``, ``image_every``,
    ``live_url``); (None, None) when the runner records nothing. Both runners start a trial's recording here."""
    if runner.out_dir is None:
        return None, None
    from controller.recorder import Recorder  # lazy: the loop's own process never records

    run_dir = make_run_dir(runner.out_dir, trial.name)
    recorder = Recorder(
        run_dir,
        trial=trial,
        rig=runner.config,
        calib=runner.calib,
        flush_interval_s=runner.flush_interval_s,
        image_every=runner.image_every,
        live_url=runner.live_url,
    ).open()
    return run_dir, recorder

"""Which pressure → angle laws the angle controller runs on (``softhand run``/``tui --actuators``)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

ACTUATORS_NAME = "actuators.toml"


def add_actuators_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--actuators",
        type=Path,
        default=None,
        metavar="FILE",
        help=(
            "actuators.toml of the angle controller's laws (default: actuators.toml beside the rig file, "
            "else the nominal laws, with a warning)"
        ),
    )


def resolve_laws(actuators: Path | None, rig_path: Path) -> tuple[dict[str, Any] | None, str | None]:
    """``(laws, warning)``: ``actuators`` read (raises :class:`actuation.errors.ActuationError`, exit 2),
    else ``actuators.toml`` beside ``rig_path`` if there is one, else ``(None, warning)``: the nominal
    laws, and the warning the runner logs when a trial has angle steps. Laws not in the file (a channel
    not identified) are the nominal ones."""
    from actuation import nominal_laws  # lazy: CLI start-up time

    path = actuators
    if path is None:
        beside = Path(rig_path).parent / ACTUATORS_NAME
        path = beside if beside.is_file() else None
    if path is None:
        return None, (
            f"angle control on the nominal pressure → angle laws: no --actuators and no {ACTUATORS_NAME} "
            f"beside {rig_path}; `softhand identify` measures this hand's"
        )
    from actuation.file import load_actuators  # lazy: CLI start-up time

    return {**nominal_laws(), **load_actuators(path)}, None

"""``softhand schema trial|rig|calib|analysis|actuators [--out FILE]``: the JSON Schema of a file format, for editors.

The schemas are made from the models that check the files (``controller.trial_schema``,
``hal.rig_schema``, ``vision.calib_file``, ``analysis.config_schema``, ``actuation.file_schema``), so they cannot drift from what
softhand accepts; ``docs/schemas/`` ships them (``softhand schema --all docs/schemas`` writes them there).
Editors that read TOML schemas (Taplo / Even Better TOML) take ``#:schema docs/schemas/trial.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from pydantic import BaseModel

# the models are imported when the command runs, not when `softhand --help` builds its parser
FORMATS: dict[str, tuple[str, str, str]] = {
    "trial": ("controller.trial_schema", "TrialFile", "A softhand grasp trial (trial.toml)"),
    "rig": ("hal.rig_schema", "RigFile", "A softhand rig: transport, channels, registers (rig.toml)"),
    "calib": ("vision.calib_file", "CalibFile", "A softhand mirror-rig calibration (calib.toml)"),
    "analysis": ("analysis.config_schema", "AnalysisFile", "A softhand analysis config (analysis TOML)"),
    "actuators": (
        "actuation.file_schema",
        "ActuatorsFile",
        "A softhand actuators file: each channel's identified pressure → angle law (actuators.toml)",
    ),
}


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "schema",
        help="print the JSON Schema of trial.toml, rig.toml, calib.toml, actuators.toml or the analysis config",
        description="Print the JSON Schema of a file format (for an editor's completion and checks).",
    )
    p.add_argument("format", nargs="?", choices=sorted(FORMATS), help="which file format")
    p.add_argument("--all", type=Path, metavar="DIR", help="write every schema to DIR/FORMAT.json instead")
    p.set_defaults(func=run)


def schema(name: str) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of file format ``name`` (a key of :data:`FORMATS`)."""
    import importlib

    module, model_name, title = FORMATS[name]
    model: type[BaseModel] = getattr(importlib.import_module(module), model_name)
    out = {"$schema": "https://json-schema.org/draft/2020-12/schema", **model.model_json_schema()}
    out["title"] = title
    return out


def text(name: str) -> str:
    return json.dumps(schema(name), indent=2, ensure_ascii=False) + "\n"


def run(args: argparse.Namespace) -> int:
    if args.all is not None:
        args.all.mkdir(parents=True, exist_ok=True)
        for name in FORMATS:
            (args.all / f"{name}.json").write_text(text(name), encoding="utf-8")
        return 0
    if args.format is None:
        print(
            "softhand schema: give a format (trial, rig, calib, analysis, actuators) or --all DIR",
            file=sys.stderr,
        )
        return 2
    print(text(args.format), end="")
    return 0

"""Which detector runs: by name, or as a rig's calibration says.

A ``calib.toml`` may carry a ``[detector]`` table (docs/files/calib.md)::

    [detector]
    kind = "learned"                      # "colour" (default) or "learned"
    tips_model = "models/fingertips.onnx" # optional, relative to the calib file; default: the shipped model
    boundary_model = "models/boundary.onnx"
    threshold = 0.2                       # optional: heatmap peak a fingertip needs

Without the table the colour detector runs, as before.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from vision.calib import Calibration
from vision.detect import ColourDetector, Detector
from vision.errors import VisionError

KINDS = ("colour", "learned")


def make_detector(kind: str = "colour", **options: Any) -> Detector:
    """A detector by name: ``colour`` (:class:`~vision.detect.ColourDetector`) or ``learned``
    (:class:`~vision.learned.detector.LearnedDetector`, ``options`` passed on)."""
    if kind == "colour":
        return ColourDetector()
    if kind == "learned":
        from vision.learned.detector import LearnedDetector  # lazy: onnxruntime only for this detector

        return LearnedDetector(**options)
    raise VisionError(f"unknown detector {kind!r}; choose one of {', '.join(KINDS)}")


def detector_from_calib(calib: Calibration) -> Detector:
    """The detector a calibration's ``[detector]`` table chooses (the colour detector without one)."""
    table = calib.extra.get("detector")
    if table is None:
        return ColourDetector()
    where = f"{calib.source}: [detector]"
    if not isinstance(table, dict):
        raise VisionError(f"{where} must be a table")
    unknown = set(table) - {"kind", "tips_model", "boundary_model", "threshold"}
    if unknown:
        raise VisionError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
    kind = table.get("kind", "colour")
    if kind not in KINDS:
        raise VisionError(f"{where}: kind = {kind!r} must be one of {', '.join(KINDS)}")
    if kind == "colour":
        if len(table) > 1:
            raise VisionError(f'{where}: model keys given but kind = "colour"; set kind = "learned"')
        return ColourDetector()
    options: dict[str, Any] = {}
    base = Path(calib.source).parent
    for key in ("tips_model", "boundary_model"):
        if key in table:
            if not isinstance(table[key], str):
                raise VisionError(f"{where}: {key} must be a path string, got {table[key]!r}")
            p = Path(table[key])
            options[key] = p if p.is_absolute() else base / p
    if "threshold" in table:
        t = table["threshold"]
        if isinstance(t, bool) or not isinstance(t, int | float) or not 0.0 < t < 1.0:
            raise VisionError(f"{where}: threshold must be a number between 0 and 1, got {t!r}")
        options["threshold"] = float(t)
    return make_detector("learned", **options)

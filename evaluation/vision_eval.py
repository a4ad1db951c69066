"""``softhand eval-vision``'s harness: render random reachable poses, reconstruct them, score against the truth.

Errors are absolute, in degrees (angles) and millimetres (fingertips, hand frame). The frames depend only on
the seed and the conditions, so two detectors evaluated with the same arguments see the same frames.
"""

from __future__ import annotations

import math
import textwrap
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from evaluation.ball_rates import BallRates
from evaluation.conditions import HARD_REALISM
from evaluation.definitions import RECONSTRUCTED
from evaluation.figures import stats
from evaluation.scoring import MaskScorer
from kinematics import FINGERS, PALM, HandModel
from kinematics.slope import line_angle_diff
from sim.render import Bottle, Realism, Renderer
from vision.calib import (
    Calibration,
    default_calib_path,
    load_calib,
    ortho_calib_path,
    pinhole_calib_path,
    sim_calib,
)
from vision.learned.select import make_detector
from vision.reconstruct import Reconstructor
from vision.store import load_workspace

OUTLIER_DEG = 5.0  # a finger reported ok whose bending is off by more than this: confident and wrong


def failure_kind(failure: str, width: int = 70) -> str:
    """A failure's kind for the summary's counts: its text after the first ``:`` (where it names the
    frame or finger) and before its figures in parentheses, cut at a word within ``width`` characters
    (marked ``…``), never inside a word."""
    if not failure:
        return "unknown"
    return textwrap.shorten(failure.split(":", 1)[-1].split("(")[0].strip(), width, placeholder=" …")


@dataclass
class _Errors:
    """The absolute errors gathered over the frames, per finger (degrees, mm) and per palm actuator."""

    theta: dict[str, list[float]] = field(default_factory=lambda: {f: [] for f in FINGERS})
    phi: dict[str, list[float]] = field(default_factory=lambda: {f: [] for f in FINGERS})
    tip: dict[str, list[float]] = field(default_factory=lambda: {f: [] for f in FINGERS})
    slope: dict[str, list[float]] = field(default_factory=lambda: {f: [] for f in FINGERS[4:]})
    palm: dict[str, list[float]] = field(default_factory=lambda: {p: [] for p in PALM})
    finger_ok: dict[str, int] = field(default_factory=lambda: {f: 0 for f in FINGERS})
    reasons: dict[str, int] = field(default_factory=dict)
    timings: dict[str, list[float]] = field(default_factory=dict)
    n_ok: int = 0

    def add(self, result: Any, config: Any, pose: Any) -> None:
        """One reconstructed frame against its true configuration and pose."""
        self.n_ok += int(result.ok)
        if not result.ok:
            key = failure_kind(result.failure)
            self.reasons[key] = self.reasons.get(key, 0) + 1
        for name, ms in result.timings_ms.items():
            self.timings.setdefault(name, []).append(ms)
        for i, f in enumerate(FINGERS):
            fr = result.fingers[f]
            if np.all(np.isfinite(fr.tip_mm)):
                self.tip[f].append(float(np.linalg.norm(fr.tip_mm - pose.tips[i])))
            if fr.ok:
                self.finger_ok[f] += 1
                self.theta[f].append(abs(math.degrees(fr.theta - config.theta[i])))
                self.phi[f].append(abs(math.degrees(fr.phi - config.phi[i])))
            if f in self.slope and fr.slope_rad is not None:
                d = float(line_angle_diff(fr.slope_rad, pose.thumb_slopes[i - 4]))
                self.slope[f].append(abs(math.degrees(d)))
        for j, p in enumerate(PALM):
            if result.palm_ok[j]:
                self.palm[p].append(abs(math.degrees(result.config.palm[j] - config.palm[j])))

    def report(self, frames: int) -> dict[str, Any]:
        """The figures of ``eval-vision --json`` (without the run's conditions)."""
        all_theta = [v for f in FINGERS for v in self.theta[f]]
        outliers = sum(v > OUTLIER_DEG for v in all_theta)
        return {
            "reconstruction_rate": self.n_ok / frames if frames else 0.0,
            "definition": RECONSTRUCTED,
            "bending_error_deg": stats(all_theta),
            "bending_outliers": {
                "over_deg": OUTLIER_DEG,
                "count": outliers,
                "share": (outliers / len(all_theta)) if all_theta else None,
            },
            "deflection_error_deg": stats([v for f in FINGERS for v in self.phi[f]]),
            "palm_error_deg": stats([v for p in PALM for v in self.palm[p]]),
            "tip_error_mm": stats([v for f in FINGERS for v in self.tip[f]]),
            "thumb_slope_error_deg": stats([v for f in self.slope for v in self.slope[f]]),
            "per_finger": {
                f: {
                    "ok_rate": self.finger_ok[f] / frames if frames else 0.0,
                    "bending_error_deg": stats(self.theta[f]),
                    "deflection_error_deg": stats(self.phi[f]),
                    "tip_error_mm": stats(self.tip[f]),
                }
                for f in FINGERS
            },
            "per_palm": {p: stats(self.palm[p]) for p in PALM},
            "failures": dict(sorted(self.reasons.items(), key=lambda kv: -kv[1])),
            "timings_ms": {k: float(np.mean(v)) for k, v in self.timings.items()},
        }


#: the simulated rig's calibration of each camera model (``--camera``)
CAMERAS = ("pinhole", "ortho")


def camera_calib_path(camera: str) -> Path:
    """The simulated rig's calibration of a camera model: ``pinhole`` (its true optics) or ``ortho`` (the
    paper's pixel/length calibration of the same rig)."""
    if camera not in CAMERAS:
        raise ValueError(f"camera model {camera!r}: expected one of {', '.join(CAMERAS)}")
    return pinhole_calib_path() if camera == "pinhole" else ortho_calib_path()


def evaluate(
    frames: int,
    seed: int = 0,
    occlusion: bool = False,
    noise: bool = False,
    calib_path: Path | None = None,
    detector: str = "colour",
    hard: bool = False,
    on_frame: Callable[[int], None] | None = None,
    also: dict[str, Path] | None = None,
    refraction: bool = False,
) -> dict[str, Any]:
    """Render ``frames`` random poses, reconstruct them and return the accuracy figures (degrees, mm).

    The frames are drawn through ``calib_path`` (default: the simulated rig's orthographic calibration) and
    reconstructed with it; ``also`` names further calibrations (label → path) that reconstruct the same
    frames, their figures under ``report["also"][label]`` (the orthographic model on pinhole frames).
    ``hard`` implies ``occlusion`` (:mod:`evaluation.conditions`); ``on_frame(k)`` is called after each
    frame (a progress bar). ``refraction``: the frames are drawn through a flat tank wall
    (:mod:`evaluation.through_wall`) and reconstructed with the pinhole calibration fitted through it; the
    plain calibration (the wall ignored) reconstructs them too, under ``report["also"]``; the fit's
    figures under ``report["wall"]``.
    """
    calib = load_calib(calib_path) if calib_path else sim_calib()
    drawn, extra, wall = _through_wall(calib, seed) if refraction else (calib, {}, None)
    model = HandModel()
    database, _, _ = load_workspace(model)
    occlusion = occlusion or hard
    realism = HARD_REALISM if hard else (Realism.noisy() if noise else Realism())
    renderer = Renderer(drawn, model, realism, seed=seed)
    learned = detector == "learned"
    det = make_detector(detector, finger_labels=True) if learned else make_detector(detector)
    # "" first: the calibration whose detections are scored (the one drawn through, or fitted through the wall)
    calibs = {"": calib, **{k: load_calib(p) for k, p in (also or {}).items()}, **extra}
    recons = {label: Reconstructor(c, model, database, detector=det) for label, c in calibs.items()}
    scorer = MaskScorer(renderer) if learned else None
    balls = BallRates(drawn)
    rng = np.random.default_rng(seed)
    errors = {label: _Errors() for label in recons}
    started = time.perf_counter()
    for k in range(frames):
        config = model.random_config(rng)
        bottle = Bottle.random(rng) if occlusion else None
        truth = renderer.render(config, bottle=bottle, frame_index=k, labels=learned)
        _score(truth, k, recons, errors, balls, scorer)
        if on_frame is not None:
            on_frame(k)
    conditions = {"frames": frames, "seed": seed, "occlusion": occlusion, "noise": noise, "hard": hard}
    conditions["refraction"] = refraction
    report = {
        **conditions,
        "detector": detector,
        # behind a wall the frames are drawn through the file's optics and the wall, and reconstructed with
        # the calibration fitted through both
        "calib": str(calib_path or default_calib_path()) + (WALL_FITTED if wall is not None else ""),
        "camera_models": sorted(calib.models),
        **errors[""].report(frames),
        "segmentation_iou": scorer.report() if scorer is not None else None,
        "ball_detection_by_visible_share": balls.report(),
        "seconds": time.perf_counter() - started,  # the whole run: rendering and every reconstruction
    }
    if wall is not None:
        report["wall"] = wall
    return _with_also(report, conditions, errors, also, extra)


def _with_also(
    report: dict[str, Any], conditions: dict, errors: dict, also: dict[str, Path] | None, extra: dict
) -> dict[str, Any]:
    """``report`` with the further calibrations' figures under ``also``, each named by its file (the one
    fitted through a wall by the rig's)."""
    drawn = report["calib"].removesuffix(WALL_FITTED)
    paths = {k: str(p) for k, p in (also or {}).items()} | {k: drawn for k in extra if k}
    if paths:
        report["also"] = {
            label: {
                **conditions,
                "detector": report["detector"],
                "calib": path,
                **errors[label].report(conditions["frames"]),
            }
            for label, path in paths.items()
        }
    return report


def _score(
    truth: Any, k: int, recons: dict, errors: dict, balls: BallRates, scorer: MaskScorer | None
) -> None:
    """Frame ``k`` (its render ``truth``) reconstructed by each of ``recons`` and scored into ``errors``; the
    detections of the first (label "") also into the ball rates and the masks' scorer."""
    for label, recon in recons.items():
        result = recon.reconstruct(truth.image, k)
        if not label:
            if scorer is not None:
                scorer.add(truth, result.detections)
            balls.add(truth, result.detections)
        errors[label].add(result, truth.config, truth.pose)


#: what ``report["calib"]`` adds to the file's name behind a wall
WALL_FITTED = " behind a flat tank wall, reconstructed with the calibration fitted through it"
#: ``report["also"]``'s label of the plain pinhole calibration on frames drawn through the wall
WALL_IGNORED = "pinhole model, the wall ignored"


def _through_wall(
    calib: Calibration, seed: int
) -> tuple[Calibration, dict[str, Calibration], dict[str, Any]]:
    """For ``--refraction``: the calibration the frames are drawn through (``calib`` behind the wall), the
    calibrations that reconstruct them ("": the one fitted through the wall; :data:`WALL_IGNORED`:
    ``calib`` itself) and the fit's figures."""
    from evaluation.through_wall import calibrate_through  # the calibration's modules only when asked

    if calib.models != {"pinhole"}:
        raise ValueError(
            f"{calib.source}: refraction needs a pinhole calibration (its views have camera centres)"
        )
    wet, fitted, figures = calibrate_through(calib, seed=seed)
    return wet, {"": fitted, WALL_IGNORED: calib}, figures

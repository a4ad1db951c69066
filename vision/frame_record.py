"""One camera frame, reconstructed: the record every reader of a frame shares, and its ``frames.csv`` row.

The :class:`~vision.reconstruct.Reconstructor` makes a :class:`FrameRecord`; the controller's online
reconstruction pairs it with the trial's time and pressures and hands it to the recorder; the offline
``softhand reconstruct`` writes it as it comes. Angles are radians inside (``config``, the
:class:`FingerResult` fields) and degrees for files and people (``theta_deg``, ``phi_deg``, ``palm_deg``),
converted once, here. :func:`frame_row` is the one writer of a ``frames.csv`` row (DESIGN.md "Files"):
empty cell = no value, never a made-up number; :func:`frames_table` the one header and dialect.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from typing import Any, TextIO

import numpy as np

from kinematics.model import HandConfig
from kinematics.names import CHANNELS, FINGERS, PALM, frame_columns

#: Decimals of the frames.csv cells: time in s to the µs (as samples.csv and events.csv), angles in degrees
#: to the µ° (far below what the camera resolves, so that two reconstructions of the same frame, online and
#: again from the run folder, can be shown equal within 1e-6°), tips in mm and pressures in kPa to the
#: thousandth.
TIME_DECIMALS = 6
ANGLE_DECIMALS = 6
MM_DECIMALS = 3
KPA_DECIMALS = 3


#: The failure of a frame the reconstruction never took (busy, or the trial ended first) starts with this:
#: it is *dropped*, where a frame it took and found no pose for has *failed*.
DROPPED_PREFIX = "dropped:"


def frame_outcome(ok: bool, failure: str) -> str:
    """``"reconstructed"`` (a pose), ``"dropped"`` (never reconstructed: the reconstruction was busy) or
    ``"failed"`` (reconstructed with no pose, or no usable image)."""
    if ok:
        return "reconstructed"
    return "dropped" if failure.startswith(DROPPED_PREFIX) else "failed"


@dataclass(frozen=True)
class FingerResult:
    """One finger of one frame. Angles in rad (NaN when not ok); ``tip_mm`` (3,) the measured tip (NaN when
    not found), ``fit_tip_mm`` (3,) the mapped one; ``direction`` (3,) unit or None; ``slope_rad`` (thumbs)
    or None; ``confidence`` 0..1; ``views`` that saw the tip; ``reason`` empty when ok."""

    name: str
    ok: bool
    theta: float
    phi: float
    tip_mm: np.ndarray
    fit_tip_mm: np.ndarray
    direction: np.ndarray | None
    slope_rad: float | None
    residual_mm: float
    disagreement_mm: float
    confidence: float
    views: tuple[str, ...]
    reason: str = ""

    @classmethod
    def missing(cls, name: str, reason: str) -> FingerResult:
        """A finger with nothing measured: every value NaN or empty, ``reason`` why."""
        nan3 = np.full(3, np.nan)
        return cls(
            name,
            False,
            math.nan,
            math.nan,
            nan3,
            nan3.copy(),
            None,
            None,
            math.nan,
            math.nan,
            0.0,
            (),
            reason,
        )


def _nan(n: int) -> np.ndarray:
    return np.full(n, np.nan)


@dataclass
class FrameRecord:
    """One camera frame and its reconstruction.

    From the reconstruction: ``frame`` index, ``ok`` (all six fingers and the palm angles known),
    ``failure`` (empty when ok), ``config`` the pose in rad (NaN where unknown), ``fingers`` per finger,
    ``palm_ok`` (3,) bool, ``timings_ms`` per stage, ``detections`` and the labelled 3D ``tips`` (a
    :class:`vision.transmit.Tip3D` per finger found; both None/empty for a frame that never reached the
    detector). Paired by whoever holds the frame: ``time_s`` since the trial's (or video's) start,
    ``exposure_s`` the frame's exposure on the same clock where the camera stamped it (hal.jpeg_stamp), else NaN,
    ``setpoints_kpa``/``pressures_kpa`` (9,) at the frame's arrival (NaN when unknown, e.g. offline),
    ``code`` the frame-index code read from the image (simulated camera) or None, ``latency_ms`` arrival to
    result, ``source`` the image file it came from (an image folder, offline; else empty). Derived once: ``theta_deg``, ``phi_deg`` (6,) and ``palm_deg`` (3,), NaN where not ok.
    """

    frame: int | None
    ok: bool
    failure: str
    config: HandConfig
    fingers: dict[str, FingerResult]
    palm_ok: np.ndarray
    timings_ms: dict[str, float] = field(default_factory=dict)
    detections: Any = None
    tips: dict[str, Any] = field(default_factory=dict)
    time_s: float = math.nan
    exposure_s: float = math.nan
    setpoints_kpa: np.ndarray = field(default_factory=lambda: _nan(len(CHANNELS)))
    pressures_kpa: np.ndarray = field(default_factory=lambda: _nan(len(CHANNELS)))
    code: int | None = None
    latency_ms: float = math.nan
    source: str = ""
    theta_deg: np.ndarray = field(init=False, repr=False)
    phi_deg: np.ndarray = field(init=False, repr=False)
    palm_deg: np.ndarray = field(init=False, repr=False)

    @property
    def capture_s(self) -> float:
        """When the frame was taken (s, ``time_s``'s clock): its exposure where the camera stamped it, else
        its arrival."""
        return self.exposure_s if self.capture_exact else self.time_s

    @property
    def capture_exact(self) -> bool:
        """Whether :attr:`capture_s` is the camera's stamped exposure (else the arrival, some time later)."""
        return math.isfinite(self.exposure_s)

    def __post_init__(self) -> None:
        ok = self.finger_ok
        self.theta_deg = np.where(ok, np.degrees(np.asarray(self.config.theta, dtype=float)), np.nan)
        self.phi_deg = np.where(ok, np.degrees(np.asarray(self.config.phi, dtype=float)), np.nan)
        self.palm_deg = np.where(self.palm_ok, np.degrees(np.asarray(self.config.palm, dtype=float)), np.nan)

    @classmethod
    def failed(
        cls, frame: int | None, reason: str, timings_ms: dict[str, float] | None = None
    ) -> FrameRecord:
        """A frame with no pose (unusable image, dropped, reconstruction off): ``reason`` is its failure."""
        fingers = {f: FingerResult.missing(f, reason) for f in FINGERS}
        config = HandConfig(_nan(len(PALM)), _nan(len(FINGERS)), _nan(len(FINGERS)))
        return cls(frame, False, reason, config, fingers, np.zeros(len(PALM), bool), dict(timings_ms or {}))

    @property
    def finger_ok(self) -> np.ndarray:
        """(6,) bool, F1..F6."""
        return np.array([self.fingers[f].ok for f in FINGERS])

    @property
    def tips_mm(self) -> np.ndarray:
        """Measured fingertips (6, 3) mm, NaN where not found."""
        return np.array([self.fingers[f].tip_mm for f in FINGERS])


def _cell(x: float | None, digits: int) -> str:
    return "" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def frame_row(record: FrameRecord) -> list[Any]:
    """The ``frames.csv`` row of one frame, in :func:`kinematics.names.frame_columns` order.

    Angles only where the finger (palm actuator) is ok; a fingertip, its residual (mm) and the number of
    views that saw it wherever it was measured, also for a finger that is not ok (its ``{F}_ok`` 0 says
    not to trust it); pressures where known; the source file where there is one; else empty.
    """
    row: list[Any] = [
        "" if record.frame is None else int(record.frame),
        _cell(record.time_s, TIME_DECIMALS),
        _cell(record.exposure_s, TIME_DECIMALS),
        int(record.ok),
        record.failure,
    ]
    for i in range(len(CHANNELS)):
        row += [_cell(record.pressures_kpa[i], KPA_DECIMALS), _cell(record.setpoints_kpa[i], KPA_DECIMALS)]
    for i, f in enumerate(FINGERS):
        fr = record.fingers[f]
        row += [_cell(record.theta_deg[i], ANGLE_DECIMALS), _cell(record.phi_deg[i], ANGLE_DECIMALS)]
        row += [_cell(float(v), MM_DECIMALS) for v in fr.tip_mm]
        row.append(int(fr.ok))
        # the finger's quality, like DeepLabCut's likelihood or Anipose's error and camera count
        row += [_cell(fr.residual_mm, MM_DECIMALS), len(fr.views) if fr.views else ""]
    row += [_cell(v, ANGLE_DECIMALS) for v in record.palm_deg]
    row.append(record.source)
    return row


def frames_table(fh: TextIO) -> Any:
    """A ``csv.writer`` on ``fh`` (opened with ``newline=""``) with the ``frames.csv`` header written: the
    one dialect of the table, ``,`` and ``\\n``, for the recorder, ``softhand reconstruct`` and test runs."""
    writer = csv.writer(fh, lineterminator="\n")
    writer.writerow(frame_columns())
    return writer

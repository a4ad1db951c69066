"""Logging reconstructions to rerun (rerun-sdk 0.41): frames, detections, the 3D pose and the angles.

Entities (all in the hand frame, mm, where 3D):

* ``camera/image`` the composite frame (JPEG); ``camera/tips`` every tip detection (composite pixels),
  ``camera/labelled`` the labelled tips projected into each view that saw them;
* ``hand/frame`` the hand frame's axes (static), ``hand/pose/tips`` the measured 3D tips,
  ``hand/pose/fingers`` the reconstructed centrelines, ``hand/pose/directions`` the measured tip directions;
* ``hand/{F}/theta_deg``, ``hand/{F}/phi_deg``, ``hand/{P}/phi_deg`` angle scalars (only when known),
  ``vision/ok`` (1/0) and ``vision/failure`` text.

Timelines: ``frame`` (sequence) and ``time`` (duration since the trial's start, s).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from kinematics.model import HandConfig, HandModel
from kinematics.names import FINGERS, PALM
from vision.calib import Calibration
from vision.reconstruct import Reconstruction

_FINGER_COLOURS = np.array(
    [[230, 60, 60], [240, 160, 40], [220, 220, 60], [80, 200, 80], [60, 140, 240], [180, 90, 220]], np.uint8
)


def blueprint() -> rrb.Blueprint:
    """The default layout: the camera frame, the 3D hand, and the angles over time."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(origin="camera", name="camera"),
            rrb.Vertical(
                rrb.Spatial3DView(
                    origin="hand", contents=["hand/frame/**", "hand/pose/**"], name="hand (mm)"
                ),
                rrb.TimeSeriesView(origin="hand", contents=[f"hand/{f}/**" for f in FINGERS], name="fingers"),
                rrb.TimeSeriesView(origin="hand", contents=[f"hand/{p}/**" for p in PALM], name="palm"),
            ),
        ),
        collapse_panels=True,
    )


def open_recording(path: str | Path, application_id: str = "softhand", recording_id: str | None = None):
    """A recording stream saving to ``path``, with the blueprint and the static hand frame logged."""
    rec = rr.RecordingStream(application_id, recording_id=recording_id)
    rec.save(str(path))
    rec.send_blueprint(blueprint())
    log_hand_frame(rec)
    return rec


def log_hand_frame(rec: rr.RecordingStream, length_mm: float = 40.0) -> None:
    """The hand frame's axes (x red, y green, z blue) as static arrows at the origin."""
    rec.log(
        "hand/frame",
        rr.Arrows3D(
            vectors=np.eye(3) * length_mm,
            colors=[[255, 0, 0], [0, 255, 0], [0, 0, 255]],
            labels=["x (grasp side)", "y (toward F1)", "z (fingers)"],
        ),
        static=True,
    )


class ReconstructionLogger:
    """Logs one reconstruction per frame; ``image_every`` logs every n-th camera image (0: none)."""

    def __init__(
        self,
        rec: rr.RecordingStream,
        calib: Calibration,
        model: HandModel | None = None,
        image_every: int = 1,
        jpeg_quality: int = 80,
    ) -> None:
        self.rec = rec
        self.calib = calib
        self.model = model or HandModel()
        self.image_every = image_every
        self.jpeg_quality = jpeg_quality

    def log(self, index: int, time_s: float | None, image: np.ndarray | None, result: Reconstruction) -> None:
        rec = self.rec
        rec.set_time("frame", sequence=index)
        if time_s is not None and np.isfinite(time_s):
            rec.set_time("time", duration=float(time_s))
        if image is not None and self.image_every and index % self.image_every == 0:
            ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
            if ok:
                rec.log("camera/image", rr.EncodedImage(contents=buf.tobytes(), media_type="image/jpeg"))
        rec.log("vision/ok", rr.Scalars(1.0 if result.ok else 0.0))
        if result.failure:
            rec.log("vision/failure", rr.TextLog(result.failure, level="WARN"))
        self._log_detections(result)
        self._log_pose(result)

    def _log_detections(self, result: Reconstruction) -> None:
        det = result.detections
        if det is None:
            return
        pts = []
        for name, vd in det.views.items():
            view = self.calib.views[name]
            pts.extend(view.to_composite(t.uv) for t in vd.tips)
        if pts:
            self.rec.log("camera/tips", rr.Points2D(np.array(pts), radii=3.0, colors=[255, 255, 255]))
        lab_pts, lab_names, lab_cols = [], [], []
        for f, tip in result.tips.items():
            i = FINGERS.index(f)
            for name in tip.views:
                view = self.calib.views[name]
                lab_pts.append(view.to_composite(view.project(tip.position)))
                lab_names.append(f)
                lab_cols.append(_FINGER_COLOURS[i])
        if lab_pts:
            self.rec.log(
                "camera/labelled",
                rr.Points2D(np.array(lab_pts), radii=6.0, colors=np.array(lab_cols), labels=lab_names),
            )

    def _log_pose(self, result: Reconstruction) -> None:
        rec = self.rec
        tips = result.tips_mm
        found = np.all(np.isfinite(tips), axis=1)
        if found.any():
            rec.log(
                "hand/pose/tips",
                rr.Points3D(
                    tips[found],
                    radii=4.0,
                    colors=_FINGER_COLOURS[found],
                    labels=[f for f, k in zip(FINGERS, found, strict=True) if k],
                ),
            )
        dirs = [(result.fingers[f].tip_mm, result.fingers[f].direction) for f in FINGERS]
        dirs = [(p, d) for p, d in dirs if d is not None and np.all(np.isfinite(p))]
        if dirs:
            rec.log(
                "hand/pose/directions",
                rr.Arrows3D(origins=[p for p, _ in dirs], vectors=[20.0 * d for _, d in dirs]),
            )
        cfg = result.config
        if np.all(np.isfinite(cfg.palm)):
            filled = HandConfig(cfg.palm, np.nan_to_num(cfg.phi), np.nan_to_num(cfg.theta))
            pose = self.model.forward(filled)
            ok = np.array([result.fingers[f].ok for f in FINGERS])
            if ok.any():
                rec.log(
                    "hand/pose/fingers",
                    rr.LineStrips3D(
                        [pose.centrelines[i] for i in range(6) if ok[i]],
                        radii=3.0,
                        colors=_FINGER_COLOURS[ok],
                        labels=[f for f, k in zip(FINGERS, ok, strict=True) if k],
                    ),
                )
            rec.log(
                "hand/pose/palm",
                rr.LineStrips3D(list(pose.palm_centrelines), radii=5.0, colors=[160, 160, 160]),
            )
        for i, f in enumerate(FINGERS):
            if result.fingers[f].ok:
                rec.log(f"hand/{f}/theta_deg", rr.Scalars(float(np.degrees(cfg.theta[i]))))
                rec.log(f"hand/{f}/phi_deg", rr.Scalars(float(np.degrees(cfg.phi[i]))))
        for j, p in enumerate(PALM):
            if result.palm_ok[j]:
                rec.log(f"hand/{p}/phi_deg", rr.Scalars(float(np.degrees(cfg.palm[j]))))

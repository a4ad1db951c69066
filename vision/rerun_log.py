"""The rerun layout of a frame, online and offline (rerun-sdk 0.41): one owner, one blueprint.

Entities (all in the hand frame, mm, where 3D):

* ``camera/image`` the composite frame (JPEG); ``camera/tips`` every tip detection (composite pixels),
  ``camera/labelled`` the labelled tips projected into each view that saw them,
  ``camera/views/{view}/region`` where each mirror view lies in the frame (static) and
  ``camera/views/{view}/tips`` that view's detections;
* ``hand/frame`` the hand frame's axes (static), ``hand/pose/tips`` the measured 3D tips,
  ``hand/pose/fingers`` the reconstructed centrelines, ``hand/pose/directions`` the measured tip directions;
* ``hand/{F}/theta_deg``, ``hand/{F}/phi_deg``, ``hand/{P}/phi_deg`` angle scalars (only when known),
  ``vision/ok`` (1/0), ``vision/failure`` text, ``vision/residual_mm/{F}`` (ok fingers) and
  ``vision/latency_ms`` (online: camera arrival to result).

Timelines: ``frame`` (sequence) and ``time`` (duration since the trial's start, s). The recorder adds the
rig's and the runner's entities (``rig/...``, ``runner/...``) on the same timelines; :func:`blueprint` lays
out both.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from kinematics.model import HandConfig, HandModel
from kinematics.names import FINGERS, PALM
from vision.calib import Calibration
from vision.frame_record import FrameRecord

_FINGER_COLOURS = np.array(
    [[230, 60, 60], [240, 160, 40], [220, 220, 60], [80, 200, 80], [60, 140, 240], [180, 90, 220]], np.uint8
)


def blueprint() -> rrb.Blueprint:
    """The one layout of a recording: camera and 3D hand on the left; pressures, setpoints, finger and palm
    angles, the reconstruction's figures and the runner's log over time on the right. Offline (no rig)
    the pressure panels stay empty, as frames.csv's pressure columns do."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(origin="camera", name="camera"),
                rrb.Spatial3DView(
                    origin="hand", contents=["hand/frame/**", "hand/pose/**"], name="hand (mm)"
                ),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="rig/pressure_kpa", name="measured pressure (kPa)"),
                rrb.TimeSeriesView(origin="rig/setpoint_kpa", name="setpoint (kPa)"),
                rrb.TimeSeriesView(
                    origin="hand", contents=[f"hand/{f}/**" for f in FINGERS], name="fingers (deg)"
                ),
                rrb.TimeSeriesView(origin="hand", contents=[f"hand/{p}/**" for p in PALM], name="palm (deg)"),
                rrb.TimeSeriesView(origin="vision", name="reconstruction (ok, residual mm, latency ms)"),
                rrb.TextLogView(origin="runner", name="runner"),
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline="time"),
        collapse_panels=True,
    )


def open_recording(
    path: str | Path,
    application_id: str = "softhand",
    recording_id: str | None = None,
    calib: Calibration | None = None,
    live_url: str | None = None,
) -> rr.RecordingStream:
    """A recording stream saving to ``path`` with the blueprint and the static entities logged: the hand
    frame and, with ``calib``, where each mirror view lies in the composite frame. ``live_url`` (a
    ``rerun+http://HOST:PORT/proxy`` address, :class:`vision.rerun_viewer.LiveViewer`) streams the same
    data to a viewer as it is logged, beside the file."""
    rec = rr.RecordingStream(application_id, recording_id=recording_id)
    if live_url is None:
        rec.save(str(path))
    else:
        rec.set_sinks(rr.FileSink(str(path)), rr.GrpcSink(live_url))
    rec.send_blueprint(blueprint())
    log_hand_frame(rec)
    if calib is not None:
        for name, view in calib.views.items():
            x, y, w, h = view.region
            rec.log(
                f"camera/views/{name}/region",
                rr.Boxes2D(array=[x, y, w, h], array_format=rr.Box2DFormat.XYWH, labels=[name]),
                static=True,
            )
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


class FrameLogger:
    """Logs one :class:`~vision.frame_record.FrameRecord` per frame. ``calib`` places the detections in
    the composite frame (without it they are not logged); ``image_every`` logs every n-th camera image
    (0: none)."""

    def __init__(
        self,
        rec: rr.RecordingStream,
        calib: Calibration | None = None,
        model: HandModel | None = None,
        image_every: int = 1,
        jpeg_quality: int = 80,
    ) -> None:
        self.rec = rec
        self.calib = calib
        self.model = model or HandModel()
        self.image_every = image_every
        self.jpeg_quality = jpeg_quality

    def log(self, record: FrameRecord, image: np.ndarray | bytes | None = None) -> None:
        """Everything of one frame, at its ``frame`` and ``time``; ``image`` (H, W, 3) BGR (encoded here at
        ``jpeg_quality``), the camera's own JPEG bytes (logged as they are: no decoding, no encoding), or
        None."""
        self._log_frame(record, image)
        # one call per scalar: send_columns per entity costs more per call, and pays off only for batches
        # of ten frames or more (measured), more than the recorder's 0.1 s drains hold at 30 fps
        for entity, value in self._figures(record):
            self.rec.log(entity, rr.Scalars(value))

    def _log_frame(self, record: FrameRecord, image: np.ndarray | bytes | None) -> None:
        """The frame's image, failure, detections, tips and centrelines at its time."""
        rec = self.rec
        rec.reset_time()
        index = record.frame if record.frame is not None else 0
        rec.set_time("frame", sequence=index)
        if math.isfinite(record.time_s):
            rec.set_time("time", duration=float(record.time_s))
        if image is not None and self.image_every and index % self.image_every == 0:
            jpeg = image if isinstance(image, bytes) else self._encode(image)
            if jpeg is not None:
                rec.log("camera/image", rr.EncodedImage(contents=jpeg, media_type="image/jpeg"))
        if record.failure:
            rec.log("vision/failure", rr.TextLog(record.failure, level="WARN"))
        if self.calib is not None and record.detections is not None:
            self._log_detections(record, self.calib)
        self._log_tips(record)
        self._log_centrelines(record)

    def _encode(self, image: np.ndarray) -> bytes | None:
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        return buf.tobytes() if ok else None

    def _log_detections(self, record: FrameRecord, calib: Calibration) -> None:
        # one transform and one projection per view, not per tip: per tip, they were some 3.5 of the
        # 9.5 ms a frame's logging took (pinhole views, six fingers in four or five views each)
        pts = []
        for name, vd in record.detections.views.items():
            view = calib.views.get(name)
            if view is None:
                continue
            if vd.tips:
                view_pts = view.to_composite(np.array([t.uv for t in vd.tips], dtype=float).reshape(-1, 2))
                pts.append(view_pts)
                self.rec.log(f"camera/views/{name}/tips", rr.Points2D(view_pts, radii=4.0))
            else:
                self.rec.log(f"camera/views/{name}/tips", rr.Clear(recursive=False))
        if pts:
            self.rec.log("camera/tips", rr.Points2D(np.vstack(pts), radii=3.0, colors=[255, 255, 255]))
        # each labelled tip projected into every view that saw it, in the order tip by tip, view by view
        seen = [(f, name, tip.position) for f, tip in record.tips.items() for name in tip.views]
        if not seen:
            return
        lab_pts = np.empty((len(seen), 2))
        for name in {v for _, v, _ in seen}:
            rows = [k for k, (_, v, _) in enumerate(seen) if v == name]
            view = calib.views[name]
            lab_pts[rows] = view.to_composite(view.project(np.array([seen[k][2] for k in rows], dtype=float)))
        self.rec.log(
            "camera/labelled",
            rr.Points2D(
                lab_pts,
                radii=6.0,
                colors=_FINGER_COLOURS[[FINGERS.index(f) for f, _, _ in seen]],
                labels=[f for f, _, _ in seen],
            ),
        )

    def _log_tips(self, record: FrameRecord) -> None:
        """The measured 3D tips and their directions."""
        tips = record.tips_mm
        found = np.all(np.isfinite(tips), axis=1)
        if found.any():
            self.rec.log(
                "hand/pose/tips",
                rr.Points3D(
                    tips[found],
                    radii=4.0,
                    colors=_FINGER_COLOURS[found],
                    labels=[f for f, k in zip(FINGERS, found, strict=True) if k],
                ),
            )
        dirs = [(record.fingers[f].tip_mm, record.fingers[f].direction) for f in FINGERS]
        dirs = [(p, d) for p, d in dirs if d is not None and np.all(np.isfinite(p))]
        if dirs:
            self.rec.log(
                "hand/pose/directions",
                rr.Arrows3D(origins=[p for p, _ in dirs], vectors=[20.0 * d for _, d in dirs]),
            )

    def _log_centrelines(self, record: FrameRecord) -> None:
        """The reconstructed fingers and palm, when the palm angles are known."""
        cfg = record.config
        if not np.all(np.isfinite(cfg.palm)):
            return
        pose = self.model.forward(HandConfig(cfg.palm, np.nan_to_num(cfg.phi), np.nan_to_num(cfg.theta)))
        ok = record.finger_ok
        if ok.any():
            self.rec.log(
                "hand/pose/fingers",
                rr.LineStrips3D(
                    [pose.centrelines[i] for i in range(len(FINGERS)) if ok[i]],
                    radii=3.0,
                    colors=_FINGER_COLOURS[ok],
                    labels=[f for f, k in zip(FINGERS, ok, strict=True) if k],
                ),
            )
        self.rec.log(
            "hand/pose/palm", rr.LineStrips3D(list(pose.palm_centrelines), radii=5.0, colors=[160, 160, 160])
        )

    @staticmethod
    def _figures(record: FrameRecord) -> list[tuple[str, float]]:
        """``(entity, value)`` of the frame's scalars: ``vision/ok``, the angles (degrees) and residuals of
        the ok fingers and palm actuators, and the latency."""
        out = [("vision/ok", 1.0 if record.ok else 0.0)]
        for i, f in enumerate(FINGERS):
            fr = record.fingers[f]
            if not fr.ok:
                continue
            out.append((f"hand/{f}/theta_deg", float(record.theta_deg[i])))
            out.append((f"hand/{f}/phi_deg", float(record.phi_deg[i])))
            if math.isfinite(fr.residual_mm):
                out.append((f"vision/residual_mm/{f}", float(fr.residual_mm)))
        for j, p in enumerate(PALM):
            if record.palm_ok[j]:
                out.append((f"hand/{p}/phi_deg", float(record.palm_deg[j])))
        if math.isfinite(record.latency_ms):
            out.append(("vision/latency_ms", float(record.latency_ms)))
        return out

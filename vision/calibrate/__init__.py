"""``softhand calibrate``: the rig's pinhole calibration from a ChArUco board filmed through the mirrors.

One physical camera sees the board in several views (each a virtual camera behind its mirror). The stages,
one module each:

- :mod:`vision.calibrate.observe`: the board's chessboard corners found in every view of every frame
  (flipped-view pixels);
- :mod:`vision.calibrate.initial`: a first camera matrix and every view's and frame's pose by PnP, chained
  through the frames that two views share;
- :mod:`vision.calibrate.bundle`: one bundle adjustment of the shared intrinsics and distortion, every view's
  pose and every frame's board pose (gauge: the first frame's board pose);
- :mod:`vision.calibrate.register`: the hand frame from a frame of the hand at rest (its fingertips
  triangulated and fitted rigidly to the model's rest tips);
- :mod:`vision.calibrate.report`: reprojection error and board coverage per view, with warnings;
- :mod:`vision.calibrate.toml_out`: the result as calib.toml text (docs/files/calib.md).
"""

from __future__ import annotations

from vision.calibrate.errors import CalibrateError

__all__ = ["CalibrateError"]

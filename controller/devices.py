"""What the controller asks of a camera and of a reconstructor: exactly the calls the runner and its online
reconstruction (:mod:`controller.online`) make. The rig's roles are :mod:`hal.roles`.

A :class:`hal.camera.FrameSource` is a :class:`Camera`; :class:`vision.reconstruct.Reconstructor` and
:class:`controller.reconstruct_proc.ProcessReconstructor` are :class:`Reconstructor` s.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:  # annotations only: hal.camera and vision import OpenCV, which a run without a camera skips
    from hal.camera import Frame
    from vision.calib import Calibration
    from vision.reconstruct import Reconstruction


@runtime_checkable
class Camera(Protocol):
    def read(self, timeout_s: float | None = None) -> Frame:
        """The next frame, stamped on arrival; raises :class:`hal.camera.CameraStalled` when none arrives
        within ``timeout_s`` and :class:`hal.camera.CameraEnded` when the source is finished."""
        ...


@runtime_checkable
class Reconstructor(Protocol):
    #: the calibration its views and frame codes come from
    calib: Calibration

    def reconstruct(self, frame: np.ndarray, index: int | None = None, /) -> Reconstruction:
        """The hand's pose in one (H, W, 3) uint8 BGR frame; ``index`` names the frame in its logs."""
        ...

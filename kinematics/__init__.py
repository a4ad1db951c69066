"""Kinematics of the soft hand: constant-curvature segments, the hand model, the workspace database
and the mapping from measured fingertips back to angles. Pure numpy/scipy: no I/O, nothing of ours
imported. Units: mm and rad, in the hand frame of :mod:`kinematics.frame`.
"""

from kinematics.errors import KinematicsError
from kinematics.geometry import FingerGeometry, HandGeometry, Mount, PalmActuator
from kinematics.model import HandConfig, HandModel, HandPose
from kinematics.names import CHANNELS, FINGERS, LONG_FINGERS, PALM, THUMBS
from kinematics.pcc import segment_centreline, segment_transform

__all__ = [
    "CHANNELS",
    "FINGERS",
    "LONG_FINGERS",
    "PALM",
    "THUMBS",
    "FingerGeometry",
    "HandConfig",
    "HandGeometry",
    "HandModel",
    "HandPose",
    "KinematicsError",
    "Mount",
    "PalmActuator",
    "segment_centreline",
    "segment_transform",
]

"""Forward kinematics of the whole hand.

A configuration is the paper's (φ_P1..3, φ_Fi, θ_Fi): three palm angles and, per finger, its deflection φ
and bending θ, all in radians. Each palm actuator is a constant-curvature segment bent in its mount's
x–z plane (the paper's "similar, simplified transmission"); each finger is a segment on the tip frame of
the palm actuator that carries it::

    T_tip,i = M_Pj · T(φ_Pj, 0, L_Pj) · M_Fi · T(θ_i, φ_i, L_i)

with ``T`` from :func:`kinematics.pcc.segment_transform` and ``M`` the mounts of
:mod:`kinematics.geometry`. Results are in mm in the hand frame (:mod:`kinematics.frame`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from kinematics.errors import KinematicsError
from kinematics.geometry import HandGeometry
from kinematics.names import FINGERS, PALM
from kinematics.pcc import segment_centreline, segment_rotation, segment_transform, segment_translation
from kinematics.slope import SLOPE_SAMPLES, line_angle


@dataclass(frozen=True)
class HandConfig:
    """A hand configuration in radians: ``palm`` (3,) φ_P1..P3, ``phi`` (6,) and ``theta`` (6,) for F1..F6."""

    palm: np.ndarray
    phi: np.ndarray
    theta: np.ndarray

    def __post_init__(self) -> None:
        for name, n in (("palm", 3), ("phi", 6), ("theta", 6)):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (n,):
                raise KinematicsError(f"HandConfig.{name} must have shape ({n},), got {value.shape}")
            object.__setattr__(self, name, value)

    @classmethod
    def zeros(cls) -> HandConfig:
        return cls(np.zeros(3), np.zeros(6), np.zeros(6))

    @classmethod
    def from_degrees(
        cls, palm: ArrayLike = (0, 0, 0), phi: ArrayLike = (0,) * 6, theta: ArrayLike = (0,) * 6
    ) -> HandConfig:
        return cls(np.radians(palm), np.radians(phi), np.radians(theta))

    def as_degrees(self) -> dict[str, float]:
        """A flat table keyed as the run tables name them: ``F1_theta_deg``, ``F1_phi_deg``, ``P1_phi_deg``."""
        out: dict[str, float] = {}
        for i, f in enumerate(FINGERS):
            out[f"{f}_theta_deg"] = float(np.degrees(self.theta[i]))
            out[f"{f}_phi_deg"] = float(np.degrees(self.phi[i]))
        for j, p in enumerate(PALM):
            out[f"{p}_phi_deg"] = float(np.degrees(self.palm[j]))
        return out

    def finger_params(self, index: int, palm_index: int) -> np.ndarray:
        """The workspace parameters (3,) of one finger: (φ_P of its palm actuator, φ_F, θ_F)."""
        return np.array([self.palm[palm_index], self.phi[index], self.theta[index]])


@dataclass(frozen=True)
class HandPose:
    """The hand's shape in the hand frame (mm).

    ``tips`` (6, 3) fingertip positions; ``tip_rotations`` (6, 3, 3) tip frames (column 2 is the tip's
    pointing direction, ``tip_directions`` (6, 3)); ``bases`` (6, 3) finger base points; ``centrelines``
    (6, n, 3) from base to tip; ``palm_centrelines`` (3, n, 3); ``thumb_slopes`` (2,) the slope angles α
    (rad) of F5 and F6 in the y–z plane.
    """

    config: HandConfig
    tips: np.ndarray
    tip_rotations: np.ndarray
    bases: np.ndarray
    centrelines: np.ndarray
    palm_centrelines: np.ndarray
    thumb_slopes: np.ndarray

    @property
    def tip_directions(self) -> np.ndarray:
        return self.tip_rotations[..., :, 2]


class HandModel:
    """Forward kinematics for one :class:`HandGeometry`, vectorised over batches of configurations."""

    def __init__(self, geometry: HandGeometry | None = None) -> None:
        self.geometry = geometry or HandGeometry()
        g = self.geometry
        self.palm_mounts = np.stack([p.mount.matrix() for p in g.palm])  # (3, 4, 4)
        self.palm_lengths = np.array([p.length_mm for p in g.palm])  # (3,)
        self.finger_mounts = np.stack([f.mount.matrix() for f in g.fingers])  # (6, 4, 4)
        self.finger_lengths = np.array([f.length_mm for f in g.fingers])  # (6,)
        self.palm_index = np.array([PALM.index(f.palm) for f in g.fingers])  # (6,)
        self.finger_bounds = np.stack(
            [f.ranges_rad(g.palm[self.palm_index[i]]) for i, f in enumerate(g.fingers)]
        )  # (6, 3, 2): (phi_P, phi, theta) × (lo, hi)

    # -- whole hand -------------------------------------------------------------------------------

    def palm_transforms(self, palm: ArrayLike) -> np.ndarray:
        """Tip frames (..., 3, 4, 4) of the palm actuators for palm angles (..., 3) rad."""
        palm = np.asarray(palm, dtype=float)
        return self.palm_mounts @ segment_transform(palm, 0.0, self.palm_lengths)

    def finger_base_transforms(self, palm: ArrayLike) -> np.ndarray:
        """Base frames (..., 6, 4, 4) of the fingers for palm angles (..., 3) rad."""
        carried = self.palm_transforms(palm)[..., self.palm_index, :, :]
        return carried @ self.finger_mounts

    def forward(self, config: HandConfig, samples: int = 16) -> HandPose:
        """The hand's pose for one configuration, with centrelines of ``samples`` points."""
        base = self.finger_base_transforms(config.palm)  # (6, 4, 4)
        tip = base @ segment_transform(config.theta, config.phi, self.finger_lengths)
        local = segment_centreline(config.theta, config.phi, self.finger_lengths, samples)  # (6, n, 3)
        centre = np.einsum("fij,fnj->fni", base[:, :3, :3], local) + base[:, None, :3, 3]
        palm_local = segment_centreline(config.palm, 0.0, self.palm_lengths, samples)
        palm_centre = (
            np.einsum("pij,pnj->pni", self.palm_mounts[:, :3, :3], palm_local)
            + self.palm_mounts[:, None, :3, 3]
        )
        thumbs = segment_centreline(config.theta[4:], config.phi[4:], self.finger_lengths[4:], SLOPE_SAMPLES)
        thumbs = np.einsum("fij,fnj->fni", base[4:, :3, :3], thumbs) + base[4:, None, :3, 3]
        slopes = line_angle(thumbs[..., 1:3])
        return HandPose(
            config=config,
            tips=tip[:, :3, 3],
            tip_rotations=tip[:, :3, :3],
            bases=base[:, :3, 3],
            centrelines=centre,
            palm_centrelines=palm_centre,
            thumb_slopes=slopes,
        )

    # -- one finger, batched: the workspace's view -----------------------------------------------

    def finger_tips(self, finger: int | str, params: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Tip positions (B, 3) mm and unit directions (B, 3) of one finger for params (B, 3).

        ``params`` columns are the finger's workspace parameters (φ_P of its palm actuator, φ_F, θ_F), rad.
        """
        i = self._finger_index(finger)
        params = np.atleast_2d(np.asarray(params, dtype=float))
        j = self.palm_index[i]
        palm_t = self.palm_mounts[j] @ segment_transform(params[:, 0], 0.0, self.palm_lengths[j])
        base = palm_t @ self.finger_mounts[i]  # (B, 4, 4)
        local_p = segment_translation(params[:, 2], params[:, 1], self.finger_lengths[i])  # (B, 3)
        local_r = segment_rotation(params[:, 2], params[:, 1])  # (B, 3, 3)
        tips = np.einsum("bij,bj->bi", base[:, :3, :3], local_p) + base[:, :3, 3]
        dirs = np.einsum("bij,bj->bi", base[:, :3, :3], local_r[:, :, 2])
        return tips, dirs

    def finger_centrelines(self, finger: int | str, params: ArrayLike, samples: int = 16) -> np.ndarray:
        """Centrelines (B, n, 3) mm of one finger for params (B, 3) as in :meth:`finger_tips`."""
        i = self._finger_index(finger)
        params = np.atleast_2d(np.asarray(params, dtype=float))
        j = self.palm_index[i]
        palm_t = self.palm_mounts[j] @ segment_transform(params[:, 0], 0.0, self.palm_lengths[j])
        base = palm_t @ self.finger_mounts[i]
        local = segment_centreline(params[:, 2], params[:, 1], self.finger_lengths[i], samples)
        return np.einsum("bij,bnj->bni", base[:, :3, :3], local) + base[:, None, :3, 3]

    def finger_slopes(self, finger: int | str, params: ArrayLike, samples: int = SLOPE_SAMPLES) -> np.ndarray:
        """Slope angles α (B,) rad of one finger's centreline projected onto the y–z plane."""
        return line_angle(self.finger_centrelines(finger, params, samples)[..., 1:3])

    # -- sampling ---------------------------------------------------------------------------------

    def random_config(self, rng: np.random.Generator, margin: float = 0.0) -> HandConfig:
        """A configuration drawn uniformly within every range, ``margin`` (0..0.5) of each range kept clear."""
        g = self.geometry
        palm = np.array([_uniform(rng, p.range_deg, margin) for p in g.palm])
        phi = np.array([_uniform(rng, f.phi_range_deg, margin) for f in g.fingers])
        theta = np.array([_uniform(rng, f.theta_range_deg, margin) for f in g.fingers])
        return HandConfig(np.radians(palm), np.radians(phi), np.radians(theta))

    def _finger_index(self, finger: int | str) -> int:
        if isinstance(finger, str):
            if finger not in FINGERS:
                raise KinematicsError(f"unknown finger {finger!r}; expected one of {', '.join(FINGERS)}")
            return FINGERS.index(finger)
        return int(finger)


def _uniform(rng: np.random.Generator, bounds: tuple[float, float], margin: float) -> float:
    lo, hi = bounds
    span = hi - lo
    return float(rng.uniform(lo + margin * span, hi - margin * span))

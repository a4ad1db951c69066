"""Piecewise-constant-curvature segments: the paper's Eq. 1.

A segment of constant length ``L`` (mm) bends by ``theta`` (rad, about its local y axis) in the plane
turned by ``phi`` (rad, about its local z axis)::

    T = Rz(phi) · Trans(p) · Ry(theta) · Rz(-phi),   p = [r(1 - cos θ), 0, r sin θ]ᵀ,   r = L / θ

``r`` is infinite for a straight segment, so ``p`` is written without it:
``r(1 - cos θ) = L · (θ/2) · sinc²(θ/2)`` and ``r sin θ = L · sinc(θ)`` (unnormalised sinc), which
are exact at θ = 0 (``p = [0, 0, L]``) and smooth through it, with no small-angle branch.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def _sinc(x: np.ndarray) -> np.ndarray:
    """sin(x)/x, exactly 1 at 0 (numpy's sinc is the normalised one)."""
    return np.sinc(x / np.pi)


def arc_offset(theta: ArrayLike, length: ArrayLike) -> np.ndarray:
    """The tip offset ``p`` (..., 3) in mm of a segment bent by ``theta`` in its own x–z plane."""
    theta = np.asarray(theta, dtype=float)
    length = np.asarray(length, dtype=float)
    half = _sinc(theta / 2.0)
    px = length * (theta / 2.0) * half * half
    pz = length * _sinc(theta)
    shape = np.broadcast_shapes(theta.shape, length.shape)
    out = np.zeros((*shape, 3))
    out[..., 0] = px
    out[..., 2] = pz
    return out


def segment_rotation(theta: ArrayLike, phi: ArrayLike) -> np.ndarray:
    """``Rz(phi) · Ry(theta) · Rz(-phi)`` as (..., 3, 3)."""
    theta = np.asarray(theta, dtype=float)
    phi = np.asarray(phi, dtype=float)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(phi), np.sin(phi)
    shape = np.broadcast_shapes(theta.shape, phi.shape)
    ct, st, cp, sp = (np.broadcast_to(a, shape) for a in (ct, st, cp, sp))
    vt = 1.0 - ct
    rot = np.empty((*shape, 3, 3))
    # Closed form of the product: a rotation by theta about the axis (-sin phi, cos phi, 0).
    rot[..., 0, 0] = 1.0 - vt * cp * cp
    rot[..., 0, 1] = -vt * cp * sp
    rot[..., 0, 2] = st * cp
    rot[..., 1, 0] = -vt * cp * sp
    rot[..., 1, 1] = 1.0 - vt * sp * sp
    rot[..., 1, 2] = st * sp
    rot[..., 2, 0] = -st * cp
    rot[..., 2, 1] = -st * sp
    rot[..., 2, 2] = ct
    return rot


def segment_translation(theta: ArrayLike, phi: ArrayLike, length: ArrayLike) -> np.ndarray:
    """``Rz(phi) · p``: the tip position (..., 3) in mm in the segment's base frame."""
    p = arc_offset(theta, length)
    phi = np.asarray(phi, dtype=float)
    shape = np.broadcast_shapes(p.shape[:-1], phi.shape)
    p = np.broadcast_to(p, (*shape, 3))
    cp, sp = np.cos(phi), np.sin(phi)
    out = np.empty((*shape, 3))
    out[..., 0] = cp * p[..., 0]
    out[..., 1] = sp * p[..., 0]
    out[..., 2] = p[..., 2]
    return out


def segment_transform(theta: ArrayLike, phi: ArrayLike, length: ArrayLike) -> np.ndarray:
    """The homogeneous transform (4, 4) of a segment, or (..., 4, 4) for arrays of angles.

    ``theta`` and ``phi`` in radians, ``length`` in mm; they broadcast against each other.
    The translation column is in mm, in the segment's base frame.
    """
    rot = segment_rotation(theta, phi)
    trans = segment_translation(theta, phi, length)
    shape = np.broadcast_shapes(rot.shape[:-2], trans.shape[:-1])
    out = np.zeros((*shape, 4, 4))
    out[..., :3, :3] = rot
    out[..., :3, 3] = trans
    out[..., 3, 3] = 1.0
    return out


def segment_centreline(theta: ArrayLike, phi: ArrayLike, length: ArrayLike, n: int = 16) -> np.ndarray:
    """``n`` points (..., n, 3) in mm along the arc from base to tip, evenly spaced in arc length.

    A point at arc length ``s`` is the tip of the same segment cut to length ``s``: its bending
    angle is ``theta · s / L`` at the same curvature.
    """
    if n < 2:
        raise ValueError(f"a centreline needs at least 2 points, not {n}")
    theta = np.asarray(theta, dtype=float)[..., None]
    phi = np.asarray(phi, dtype=float)[..., None]
    length = np.asarray(length, dtype=float)[..., None]
    frac = np.linspace(0.0, 1.0, n)
    return segment_translation(theta * frac, phi, length * frac)


def rot_y(angle: float) -> np.ndarray:
    """Rotation matrix (3, 3) about y by ``angle`` rad."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> np.ndarray:
    """Rotation matrix (3, 3) about z by ``angle`` rad."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

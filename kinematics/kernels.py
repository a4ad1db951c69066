"""Compiled residuals of the hand's joint refinement (numba, cached on disk after the first compilation).

The least-squares refinement (:class:`kinematics.mapping._HandProblem`) evaluates its residual a dozen
times per frame, for a handful of fingers: as numpy array calls each evaluation cost ~150 µs of call
overhead for microseconds of arithmetic. The kernel is the same forward kinematics (paper Eq. 1, the
palm actuator's bend Ry(a), the mounts) written as loops; the problem class documents the residual.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _sin_over(x: float) -> float:
    """sin(x)/x, exactly 1 at x = 0."""
    return 1.0 if x == 0.0 else math.sin(x) / x


@njit(cache=True, nogil=True)
def _one_minus_cos_over(x: float) -> float:
    """(1 − cos x)/x, exactly 0 at x = 0, without the cancellation of 1 − cos x for small x."""
    if x == 0.0:
        return 0.0
    half = math.sin(0.5 * x)
    return 2.0 * half * half / x


@njit(cache=True, nogil=True)
def hand_residuals(
    xs: np.ndarray,
    n_palm: int,
    palm_col: np.ndarray,
    lengths: np.ndarray,
    mount_t: np.ndarray,
    mount_r: np.ndarray,
    palm_r: np.ndarray,
    palm_t: np.ndarray,
    palm_len: np.ndarray,
    target: np.ndarray,
    dir_fingers: np.ndarray,
    dir_target: np.ndarray,
    dir_scale: np.ndarray,
    slope_fingers: np.ndarray,
    slope_target: np.ndarray,
    slope_scale: float,
    arc_theta: np.ndarray,
    arc_suu: np.ndarray,
    arc_sww: np.ndarray,
    arc_suw: np.ndarray,
) -> np.ndarray:
    """Residual vectors (B, 3k + 3d + s) for parameter vectors ``xs`` (B, n_palm + 2k) (rad).

    Fingers ``f`` = 0..k−1 have their palm angle in column ``palm_col[f]`` and (φ, θ) in columns
    n_palm + 2f, n_palm + 2f + 1; ``lengths`` (k,) mm, ``mount_t`` (k, 3) mm and ``mount_r`` (k, 3, 3) the
    finger's mount in its palm actuator's tip frame, ``palm_r`` (k, 3, 3), ``palm_t`` (k, 3), ``palm_len``
    (k,) the actuator's mount in the hand frame and length. Residuals: tip − ``target`` (k, 3) mm; for the
    fingers ``dir_fingers`` (d,) (direction − ``dir_target`` (d, 3)) · ``dir_scale`` (d,); for the thumbs
    ``slope_fingers`` (s,) the slope difference to ``slope_target`` (s,) rad · ``slope_scale``, the slope
    from the arc's scatter tabulated against θ (``arc_*``, per unit length², see ``_ArcScatter``).
    """
    b = xs.shape[0]
    k = len(lengths)
    d_n, s_n = len(dir_fingers), len(slope_fingers)
    out = np.empty((b, 3 * k + 3 * d_n + s_n))
    rot = np.empty((k, 3, 3))
    ry = np.zeros((3, 3))
    tmp = np.empty((3, 3))
    v = np.empty(3)
    c3 = np.empty((3, 3))
    s2 = np.empty((2, 2))
    for i in range(b):
        x = xs[i]
        for f in range(k):
            a = x[palm_col[f]]
            phi, theta = x[n_palm + 2 * f], x[n_palm + 2 * f + 1]
            ca, sa, cp, sp = math.cos(a), math.sin(a), math.cos(phi), math.sin(phi)
            # tip in the finger's base frame (Eq. 1), then in the actuator's tip frame (mount)
            u = lengths[f] * _one_minus_cos_over(theta)
            w = lengths[f] * _sin_over(theta)
            for c in range(3):
                v[c] = (
                    mount_t[f, c]
                    + cp * u * mount_r[f, c, 0]
                    + sp * u * mount_r[f, c, 1]
                    + w * mount_r[f, c, 2]
                )
            # bent by the actuator, Ry(a) about its base, then into the hand frame
            bent0 = palm_len[f] * _one_minus_cos_over(a) + ca * v[0] + sa * v[2]
            bent2 = palm_len[f] * _sin_over(a) - sa * v[0] + ca * v[2]
            for c in range(3):
                tip = (
                    palm_r[f, c, 0] * bent0 + palm_r[f, c, 1] * v[1] + palm_r[f, c, 2] * bent2 + palm_t[f, c]
                )
                out[i, 3 * f + c] = tip - target[f, c]
            if d_n or s_n:
                # finger frame → hand frame: R_P · Ry(a) · R_M
                ry[0, 0], ry[0, 2], ry[1, 1], ry[2, 0], ry[2, 2] = ca, sa, 1.0, -sa, ca
                for r in range(3):
                    for c in range(3):
                        tmp[r, c] = (
                            palm_r[f, r, 0] * ry[0, c]
                            + palm_r[f, r, 1] * ry[1, c]
                            + palm_r[f, r, 2] * ry[2, c]
                        )
                for r in range(3):
                    for c in range(3):
                        rot[f, r, c] = (
                            tmp[r, 0] * mount_r[f, 0, c]
                            + tmp[r, 1] * mount_r[f, 1, c]
                            + tmp[r, 2] * mount_r[f, 2, c]
                        )
        col = 3 * k
        for j in range(d_n):
            f = dir_fingers[j]
            phi, theta = x[n_palm + 2 * f], x[n_palm + 2 * f + 1]
            st = math.sin(theta)
            ld0, ld1, ld2 = st * math.cos(phi), st * math.sin(phi), math.cos(theta)
            for c in range(3):
                dc = rot[f, c, 0] * ld0 + rot[f, c, 1] * ld1 + rot[f, c, 2] * ld2
                out[i, col + 3 * j + c] = (dc - dir_target[j, c]) * dir_scale[j]
        col += 3 * d_n
        for j in range(s_n):
            f = slope_fingers[j]
            phi, theta = x[n_palm + 2 * f], x[n_palm + 2 * f + 1]
            l2 = lengths[f] * lengths[f]
            suu = np.interp(theta, arc_theta, arc_suu) * l2
            sww = np.interp(theta, arc_theta, arc_sww) * l2
            suw = np.interp(theta, arc_theta, arc_suw) * l2
            cp, sp = math.cos(phi), math.sin(phi)
            # the local points (cos φ · u, sin φ · u, w): their 3×3 scatter from the arc's 2×2 one,
            # turned into the hand frame and projected onto y–z (rows 1, 2 of the rotation)
            c3[0, 0], c3[1, 1], c3[2, 2] = cp * cp * suu, sp * sp * suu, sww
            c3[0, 1] = c3[1, 0] = cp * sp * suu
            c3[0, 2] = c3[2, 0] = cp * suw
            c3[1, 2] = c3[2, 1] = sp * suw
            for r in range(2):
                for c in range(2):
                    acc = 0.0
                    for p in range(3):
                        for q in range(3):
                            acc += rot[f, 1 + r, p] * c3[p, q] * rot[f, 1 + c, q]
                    s2[r, c] = acc
            slope = 0.5 * math.atan2(2.0 * s2[0, 1], s2[0, 0] - s2[1, 1])
            diff = (slope - slope_target[j] + 0.5 * math.pi) % math.pi - 0.5 * math.pi
            out[i, col + j] = diff * slope_scale
    return out


def warm_up() -> None:
    """Compile (or load from the cache) the residual now, on a one-finger problem, not on the first frame."""
    one, eye = np.ones(1), np.eye(3)[None]
    hand_residuals(
        np.zeros((1, 3)), 1, np.zeros(1, np.intp), one, np.zeros((1, 3)), eye, eye.copy(), np.zeros((1, 3)),
        one.copy(), np.zeros((1, 3)), np.zeros(1, np.intp), np.zeros((1, 3)), np.ones(1), np.zeros(1, np.intp),
        np.zeros(1), 1.0, np.linspace(-1.0, 1.0, 3), np.zeros(3), np.zeros(3), np.zeros(3),
    )  # fmt: skip

"""The efficacy coefficient method of the paper (Eqs. 3–7 and the two equations in the strip).

For evaluation index ``k`` at frame ``i`` with impermissible (worst) value ``x_k^(s)`` and satisfactory (best)
value ``x_k^(h)``:

* single coefficient (Eq. 3): ``q_ki = (x_ki − x_k^(s)) / (x_k^(h) − x_k^(s)) + 1``;
* weights (Eq. 5): ``w_k = (x_k^(h) − x_k^(s)) / Σ_k (x_k^(h) − x_k^(s))``;
* total coefficient (Eq. 4): ``Q_i = (Π_k q_ki^w_k)^(1 / (2 Σ_k w_k))``;
* bidirectional grasp (strip and Eq. 6), front indexes ``m`` and reverse indexes ``n``,
  ``W = Σ w_Fm + Σ w_Rn`` and ``s`` = 0 (single-direction status) or 1 (bidirectional status)::

      Q_Si = (Π_m q_Si,Fm^w_Fm · Π_n (q_Si,Rn − s(q_Si,Rn − 1))^w_Rn)^(1/W) − 1
      Q_Bi = (Π_m (q_Bi,Fm − s(q_Bi,Fm − 1))^w_Fm · Π_n q_Bi,Rn^w_Rn)^(1/W) − 1
      Q_i  = Q_Si + Q_Bi

Documented behaviour at the edges (the paper is silent on them):

* **Out of range.** The paper states ``x^(s) ≤ x ≤ x^(h)``. By default :func:`single_coefficient` clips ``x``
  into that range, so ``q`` lies in [1, 2]: an index worse than impermissible counts as impermissible, one
  better than satisfactory as satisfactory. ``clip=False`` returns the raw linear value; a ``q ≤ 0`` then
  makes the power undefined, and :func:`total_coefficient` / :func:`grasp_coefficients` raise
  :class:`AnalysisError`.
* **Direction.** An index where smaller is better (a thumb-to-fingertip distance, an outward bending) has
  ``x^(h) < x^(s)``; Eq. 3 handles it as written. For the weights the paper's signed differences would turn
  negative, so :func:`index_weights` uses the magnitude ``|x^(h) − x^(s)|``, which is the paper's formula
  whenever every index increases toward its satisfactory value.
* **Units.** Eq. 5 adds ranges of different indexes, so the weights depend on their units; the analysis
  passes bending angles in degrees and distances in mm, as the paper does.
* **Zero ranges.** ``x^(h) == x^(s)`` has no coefficient: :class:`AnalysisError` naming the index.
* **NaN.** A NaN input (a frame without a value) gives NaN for that element of ``q``, and NaN for that frame's
  ``Q`` (a product with a missing factor is unknown). Callers report such frames explicitly (the report counts
  them and leaves gaps in the plots); nothing here invents a value.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from analysis.errors import AnalysisError


def single_coefficient(
    x: ArrayLike, worst: ArrayLike, best: ArrayLike, *, clip: bool = True, names: Sequence[str] | None = None
) -> np.ndarray:
    """Single efficacy coefficients ``q`` (Eq. 3), elementwise with broadcasting.

    ``x`` (frames, K) or any shape broadcastable with ``worst`` and ``best`` (K,) — the impermissible and
    satisfactory values in the units of ``x``. Returns ``q`` of the broadcast shape, in [1, 2] when ``clip``.
    ``names`` (K,) only improves the error message for a zero range.
    """
    x = np.asarray(x, dtype=float)
    worst = np.asarray(worst, dtype=float)
    best = np.asarray(best, dtype=float)
    span = best - worst
    if np.any(span == 0) or not np.all(np.isfinite(span)):
        bad = np.flatnonzero(
            np.broadcast_to(~(np.isfinite(span) & (span != 0)), np.broadcast(worst, best).shape)
        )
        label = ", ".join(names[i] for i in bad) if names is not None else f"position(s) {bad.tolist()}"
        raise AnalysisError(
            f"efficacy index {label}: satisfactory and impermissible values must be finite and differ "
            "(a zero range has no efficacy coefficient); fix them in the analysis config"
        )
    if clip:
        lo = np.minimum(worst, best)
        hi = np.maximum(worst, best)
        x = np.where(np.isnan(x), np.nan, np.clip(x, lo, hi))
    return (x - worst) / span + 1.0


def index_weights(worst: ArrayLike, best: ArrayLike) -> np.ndarray:
    """Index weights ``w`` (K,) from Eq. 5, using the magnitude of each range (see the module notes)."""
    worst = np.atleast_1d(np.asarray(worst, dtype=float))
    best = np.atleast_1d(np.asarray(best, dtype=float))
    if worst.shape != best.shape or worst.ndim != 1:
        raise AnalysisError(
            f"index_weights: worst {worst.shape} and best {best.shape} must be equal 1-D shapes"
        )
    span = np.abs(best - worst)
    if not np.all(np.isfinite(span)):
        raise AnalysisError("index_weights: satisfactory and impermissible values must be finite")
    total = span.sum()
    if total == 0:
        raise AnalysisError("index_weights: every index has a zero range; nothing to weight")
    return span / total


def _weighted_log(q: np.ndarray, w: np.ndarray, what: str) -> np.ndarray:
    """Σ_k w_k log q_k per frame for q (frames, K); NaN where any q is NaN; raises on q ≤ 0."""
    if np.any(q[np.isfinite(q)] <= 0):
        raise AnalysisError(
            f"{what}: a single coefficient is ≤ 0 (an index far beyond its impermissible value with "
            "clip=False); the power in Eq. 4 is undefined — clip the inputs or widen the range"
        )
    with np.errstate(invalid="ignore"):
        return np.log(q) @ w if q.shape[1] else np.zeros(q.shape[0])


def _frames_by_k(q: ArrayLike, k: int, what: str) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.ndim == 1 and k == 1:
        q = q[:, None]
    if q.ndim != 2 or q.shape[1] != k:
        raise AnalysisError(f"{what}: expected q of shape (frames, {k}), got {q.shape}")
    return q


def total_coefficient(q: ArrayLike, w: ArrayLike) -> np.ndarray:
    """Total efficacy coefficient ``Q`` (frames,) from Eq. 4 for ``q`` (frames, K) and weights ``w`` (K,)."""
    w = np.atleast_1d(np.asarray(w, dtype=float))
    q = _frames_by_k(q, w.size, "total_coefficient")
    total = w.sum()
    if not total > 0:
        raise AnalysisError(f"total_coefficient: the weights must sum to a positive value, got {total}")
    return np.exp(_weighted_log(q, w, "total_coefficient") / (2.0 * total))


def grasp_coefficients(
    q_single_front: ArrayLike,
    q_single_reverse: ArrayLike,
    q_bi_front: ArrayLike,
    q_bi_reverse: ArrayLike,
    w_front: ArrayLike,
    w_reverse: ArrayLike,
    s: ArrayLike,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(Q_S, Q_B, Q)`` per frame for the bidirectional grasp (the strip's equations and Eq. 6).

    ``q_single_front`` and ``q_bi_front`` (frames, M); ``q_single_reverse`` and ``q_bi_reverse`` (frames, N);
    ``w_front`` (M,), ``w_reverse`` (N,) (either group may be empty); ``s`` 0 or 1, or (frames,) of 0/1.
    With ``s = 1`` the reverse terms of ``Q_S`` and the front terms of ``Q_B`` become 1 (they drop out).
    """
    w_front = np.atleast_1d(np.asarray(w_front, dtype=float)).reshape(-1)
    w_reverse = np.atleast_1d(np.asarray(w_reverse, dtype=float)).reshape(-1)
    qsf = _frames_by_k(q_single_front, w_front.size, "grasp_coefficients: q_single_front")
    qsr = _frames_by_k(q_single_reverse, w_reverse.size, "grasp_coefficients: q_single_reverse")
    qbf = _frames_by_k(q_bi_front, w_front.size, "grasp_coefficients: q_bi_front")
    qbr = _frames_by_k(q_bi_reverse, w_reverse.size, "grasp_coefficients: q_bi_reverse")
    frames = {a.shape[0] for a in (qsf, qsr, qbf, qbr) if a.shape[1]}
    if len(frames) > 1:
        raise AnalysisError(
            f"grasp_coefficients: the q arrays disagree on the number of frames: {sorted(frames)}"
        )
    n = frames.pop() if frames else 0
    s_arr = np.asarray(s, dtype=float)
    if s_arr.ndim == 0:
        s_arr = np.full(n, float(s_arr))
    if s_arr.shape != (n,):
        raise AnalysisError(
            f"grasp_coefficients: s must be 0, 1 or an array of {n} values, got shape {s_arr.shape}"
        )
    if not np.all((s_arr == 0) | (s_arr == 1)):
        raise AnalysisError(
            "grasp_coefficients: s must be 0 (single-direction) or 1 (bidirectional) per frame"
        )
    big_w = w_front.sum() + w_reverse.sum()
    if not big_w > 0:
        raise AnalysisError(f"grasp_coefficients: the weights must sum to a positive value, got {big_w}")
    sc = s_arr[:, None]
    qsr_eff = qsr - sc * (qsr - 1.0)
    qbf_eff = qbf - sc * (qbf - 1.0)
    # Where s = 1 the term is exactly 1 even if q was NaN: that index is not part of this status.
    qsr_eff = np.where(sc == 1, 1.0, qsr_eff)
    qbf_eff = np.where(sc == 1, 1.0, qbf_eff)
    log_s = _weighted_log(qsf, w_front, "Q_S") + _weighted_log(qsr_eff, w_reverse, "Q_S")
    log_b = _weighted_log(qbf_eff, w_front, "Q_B") + _weighted_log(qbr, w_reverse, "Q_B")
    q_s = np.exp(log_s / big_w) - 1.0
    q_b = np.exp(log_b / big_w) - 1.0
    return q_s, q_b, q_s + q_b

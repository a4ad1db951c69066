"""Evaluation indexes per frame and the grasp efficacy built from them (config → x → q → Q_S, Q_B, Q).

How the paper's coefficients are fed (the paper leaves this open; the report repeats it):

* every index's single coefficient ``q`` comes from :func:`analysis.efficacy.single_coefficient` (clipped);
* the weights ``w`` come from all indexes of the hand together (:func:`analysis.efficacy.index_weights`);
* ``q_S`` (single-direction status) is each index's ``q`` in every frame; ``q_B`` (bidirectional status) is
  the same ``q`` in frames whose stage is a bidirectional stage and 1 (no contribution) elsewhere, so that
  ``Q_B``, "the extra efficacy coefficient for the bidirectional grasping", is 0 outside it;
* ``s`` is 1 in bidirectional stages and 0 elsewhere; a human hand is always in single-direction status.

The human hand is evaluated on the indexes whose fingers all have a human counterpart
(:data:`analysis.human.ROBOT_TO_HUMAN`); indexes of the vice thumb F6 are left out and the weights are
renormalised over the rest.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from analysis.config import IndexSpec
from analysis.efficacy import grasp_coefficients, index_weights, single_coefficient, total_coefficient
from analysis.human import ROBOT_TO_HUMAN


def index_values(
    specs: Sequence[IndexSpec], bending_deg: Mapping[str, np.ndarray], tips_mm: Mapping[str, np.ndarray]
) -> np.ndarray:
    """Index values x (N, K) in deg or mm for ``specs``; ``bending_deg`` (N,) and ``tips_mm`` (N, 3) are keyed
    by the spec's finger names (soft finger names, or their human counterparts via :func:`human_specs`)."""
    cols = []
    for spec in specs:
        if spec.kind == "bending":
            cols.append(np.asarray(bending_deg[spec.fingers[0]], dtype=float))
        else:
            a, b = (np.asarray(tips_mm[f], dtype=float) for f in spec.fingers)
            cols.append(np.linalg.norm(a - b, axis=1))
    return np.column_stack(cols) if cols else np.zeros((0, 0))


def human_specs(specs: Sequence[IndexSpec]) -> tuple[list[IndexSpec], list[str]]:
    """The specs with their fingers renamed to human fingers, and the names of the specs left out (no
    counterpart)."""
    out, dropped = [], []
    for spec in specs:
        names = [ROBOT_TO_HUMAN.get(f) for f in spec.fingers]
        if any(n is None for n in names):
            dropped.append(spec.name)
        else:
            human = tuple(str(n) for n in names)
            out.append(IndexSpec(spec.name, spec.kind, human, spec.group, spec.worst, spec.best))
    return out, dropped


@dataclass(frozen=True)
class GraspEfficacy:
    """Per frame (N,): ``Q_S``, ``Q_B``, ``Q`` (the strip's equations) and ``Q_total`` (Eq. 4 over every
    index); ``x`` and ``q`` (N, K) with ``names``/``groups`` (K,), ``w`` (K,), ``s`` (N,); ``missing``
    counts the frames without Q."""

    names: tuple[str, ...]
    groups: tuple[str, ...]
    x: np.ndarray
    q: np.ndarray
    w: np.ndarray
    s: np.ndarray
    Q_S: np.ndarray
    Q_B: np.ndarray
    Q: np.ndarray
    Q_total: np.ndarray

    @property
    def missing(self) -> int:
        return int(np.sum(~np.isfinite(self.Q)))


def grasp_efficacy(specs: Sequence[IndexSpec], x: np.ndarray, s: np.ndarray) -> GraspEfficacy:
    """Evaluate ``x`` (N, K) of ``specs`` (K,) with status ``s`` (N,) of 0/1 as the module notes describe."""
    worst = np.array([i.worst for i in specs])
    best = np.array([i.best for i in specs])
    q = single_coefficient(x, worst, best, names=[i.name for i in specs])
    w = index_weights(worst, best)
    front = np.array([i.group == "front" for i in specs])
    q_bi = np.where(np.asarray(s)[:, None] == 1, q, 1.0)
    q_s, q_b, q_all = grasp_coefficients(
        q[:, front], q[:, ~front], q_bi[:, front], q_bi[:, ~front], w[front], w[~front], s
    )
    return GraspEfficacy(
        names=tuple(i.name for i in specs),
        groups=tuple(i.group for i in specs),
        x=x,
        q=q,
        w=w,
        s=np.asarray(s, dtype=float),
        Q_S=q_s,
        Q_B=q_b,
        Q=q_all,
        Q_total=total_coefficient(q, w),
    )

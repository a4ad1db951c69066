"""The summary figures of an error distribution, as every evaluation report gives them."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np


def stats(values: Iterable[float] | np.ndarray) -> dict[str, float | int | None]:
    """Median, 95th percentile, maximum and count of the finite ``values``; ``None`` where there are none."""
    a = np.asarray(list(values) if not isinstance(values, np.ndarray) else values, float).ravel()
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"median": None, "p95": None, "max": None, "n": 0}
    return {
        "median": float(np.median(a)),
        "p95": float(np.percentile(a, 95)),
        "max": float(a.max()),
        "n": int(a.size),
    }

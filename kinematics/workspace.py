"""The workspace database of the paper: per finger, an even grid over (φ_P, φ_F, θ_F) and its fingertips.

For each finger the three workspace parameters — the bending angle φ_P of the palm actuator that carries
it, its deflection φ_F and its bending θ_F — are sampled on a grid with the same step in every parameter
(the paper: "the sampled data points for each parameter were spaced by the same value"), and each grid
point stores the fingertip position (mm, hand frame), the tip's pointing direction and, for the thumbs,
the slope angle α of the centreline in the y–z plane (the left/right views).

The database is plain arrays (:meth:`WorkspaceDatabase.to_arrays` / :meth:`from_arrays`), with the
geometry fingerprint and the requested size, so a stored copy can tell when it is stale. Reading and
writing files is the application's job (``vision.store``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

from kinematics.errors import KinematicsError
from kinematics.model import HandModel
from kinematics.names import FINGERS, THUMBS
from kinematics.slope import SLOPE_SAMPLES

#: Bumped when the content or layout of a database changes, so stored copies are rebuilt.
FORMAT_VERSION = 1
DEFAULT_POINTS = 4000


@dataclass(frozen=True)
class GridSpec:
    """An even grid: ``shape`` (3,) points per parameter between ``lo`` and ``hi`` (3,) rad, ``step`` (3,) rad."""

    lo: np.ndarray
    hi: np.ndarray
    shape: tuple[int, int, int]

    @property
    def step(self) -> np.ndarray:
        n = np.maximum(np.asarray(self.shape) - 1, 1)
        return (self.hi - self.lo) / n

    @property
    def size(self) -> int:
        return math.prod(self.shape)

    def points(self) -> np.ndarray:
        """All grid points (size, 3) rad, the last parameter varying fastest."""
        axes = [np.linspace(lo, hi, n) for lo, hi, n in zip(self.lo, self.hi, self.shape, strict=True)]
        mesh = np.meshgrid(*axes, indexing="ij")
        return np.stack([m.ravel() for m in mesh], axis=1)


def even_grid(bounds: np.ndarray, points: int) -> GridSpec:
    """The grid over ``bounds`` (3, 2) rad with one common step whose size is closest to ``points``.

    A parameter whose range is empty gets a single value.
    """
    if points < 1:
        raise KinematicsError(f"a workspace needs at least 1 point per finger, not {points}")
    bounds = np.asarray(bounds, dtype=float)
    spans = bounds[:, 1] - bounds[:, 0]

    def shape_for(step: float) -> tuple[int, int, int]:
        return tuple(round(s / step) + 1 if s > 0 else 1 for s in spans)  # type: ignore[return-value]

    if not np.any(spans > 0):
        return GridSpec(bounds[:, 0], bounds[:, 1], (1, 1, 1))
    # Bisection on the common step (in log space): the point count falls as the step grows.
    lo, hi = 1e-9, float(spans.max()) * 2.0
    for _ in range(200):
        mid = math.sqrt(lo * hi)
        if math.prod(shape_for(mid)) > points:
            lo = mid
        else:
            hi = mid
    candidates = {shape_for(hi), shape_for(lo)}
    best = min(candidates, key=lambda s: (abs(math.prod(s) - points), math.prod(s)))
    return GridSpec(bounds[:, 0].copy(), bounds[:, 1].copy(), best)


@dataclass(frozen=True)
class FingerTable:
    """One finger's database: ``params`` (N, 3) rad (φ_P, φ_F, θ_F), ``tips`` (N, 3) mm, ``directions``
    (N, 3) unit vectors, ``slopes`` (N,) rad (NaN for the long fingers), on ``grid``."""

    name: str
    params: np.ndarray
    tips: np.ndarray
    directions: np.ndarray
    slopes: np.ndarray
    grid: GridSpec

    def __len__(self) -> int:
        return len(self.params)


@dataclass(frozen=True)
class WorkspaceDatabase:
    """Workspace tables for all six fingers, built for one geometry."""

    fingers: dict[str, FingerTable]
    fingerprint: str
    points: int

    @classmethod
    def build(
        cls, model: HandModel, points: int = DEFAULT_POINTS, slope_samples: int = SLOPE_SAMPLES
    ) -> WorkspaceDatabase:
        """Sample every finger's workspace on an even grid of about ``points`` points."""
        tables: dict[str, FingerTable] = {}
        for i, name in enumerate(FINGERS):
            grid = even_grid(model.finger_bounds[i], points)
            params = grid.points()
            tips, dirs = model.finger_tips(i, params)
            if name in THUMBS:
                slopes = model.finger_slopes(i, params, slope_samples)
            else:
                slopes = np.full(len(params), np.nan)
            tables[name] = FingerTable(name, params, tips, dirs, slopes, grid)
        return cls(tables, model.geometry.fingerprint(), int(points))

    def __getitem__(self, finger: str) -> FingerTable:
        return self.fingers[finger]

    @property
    def total_points(self) -> int:
        return sum(len(t) for t in self.fingers.values())

    def matches(self, model: HandModel, points: int) -> bool:
        """Whether this database was built for ``model``'s geometry at ``points`` points per finger."""
        return self.fingerprint == model.geometry.fingerprint() and self.points == int(points)

    # -- plain arrays, for storage ---------------------------------------------------------------

    def to_arrays(self) -> dict[str, np.ndarray]:
        meta = {"format": FORMAT_VERSION, "fingerprint": self.fingerprint, "points": self.points, "grids": {}}
        out: dict[str, np.ndarray] = {}
        for name, t in self.fingers.items():
            meta["grids"][name] = {
                "lo": t.grid.lo.tolist(),
                "hi": t.grid.hi.tolist(),
                "shape": list(t.grid.shape),
            }
            out[f"{name}_params"] = t.params
            out[f"{name}_tips"] = t.tips
            out[f"{name}_directions"] = t.directions
            out[f"{name}_slopes"] = t.slopes
        out["meta"] = np.array(json.dumps(meta))
        return out

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], where: str = "workspace") -> WorkspaceDatabase:
        """The inverse of :meth:`to_arrays`; raises :class:`KinematicsError` on a damaged or old layout."""
        try:
            meta = json.loads(str(arrays["meta"]))
            if meta.get("format") != FORMAT_VERSION:
                raise KinematicsError(
                    f"{where}: format {meta.get('format')} is not {FORMAT_VERSION}; rebuild it "
                    "(softhand workspace build)"
                )
            tables = {}
            for name in FINGERS:
                g = meta["grids"][name]
                grid = GridSpec(np.asarray(g["lo"], float), np.asarray(g["hi"], float), tuple(g["shape"]))
                t = FingerTable(
                    name,
                    np.asarray(arrays[f"{name}_params"], float),
                    np.asarray(arrays[f"{name}_tips"], float),
                    np.asarray(arrays[f"{name}_directions"], float),
                    np.asarray(arrays[f"{name}_slopes"], float),
                    grid,
                )
                n = grid.size
                shapes = [t.params.shape, t.tips.shape, t.directions.shape, t.slopes.shape]
                if shapes != [(n, 3), (n, 3), (n, 3), (n,)]:
                    raise KinematicsError(
                        f"{where}: finger {name} arrays have shapes {shapes}, grid says {n} points"
                    )
                tables[name] = t
            return cls(tables, str(meta["fingerprint"]), int(meta["points"]))
        except KinematicsError:
            raise
        except (KeyError, ValueError, TypeError) as exc:
            raise KinematicsError(f"{where}: not a workspace database ({exc}); rebuild it") from exc

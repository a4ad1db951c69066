"""``softhand compare A B``: two reconstructions of the same frames, side by side.

A and B are folders holding a ``frames.csv`` (a run folder, a ``softhand reconstruct`` output) or the files
themselves. Frames are matched by their ``frame`` number. Per finger: the θ differences (B − A, degrees) over
the frames both reconstructed, the φ differences where also both bend by at least ``phi_min_theta_deg`` (φ, the
bending plane's direction, is undefined for a straight finger and jumps freely near θ = 0), wrapped to ±180°;
the frames that changed from ok to failed and back; the largest changes.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from batch.errors import BatchError
from kinematics.names import FINGERS

#: below this bending (degrees) φ is not compared (see the module docstring)
PHI_MIN_THETA_DEG = 5.0


def frames_csv(path: Path) -> Path:
    """The frames.csv of ``path`` (a folder or the file)."""
    f = path / "frames.csv" if path.is_dir() else path
    if not f.is_file():
        raise BatchError(f"{path}: no frames.csv here (give a run folder, a reconstruction or a frames.csv)")
    return f


def load(path: Path) -> dict[int, dict[str, str]]:
    """The rows of a frames.csv by frame number."""
    f = frames_csv(path)
    try:
        with f.open(newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            missing = {"frame", "ok"} - set(reader.fieldnames or [])
            if missing:
                raise BatchError(f"{f}: not a frames.csv (no {', '.join(sorted(missing))} column)")
            return {int(r["frame"]): r for r in reader if r.get("frame", "").strip().isdigit()}
    except UnicodeDecodeError:
        raise BatchError(f"{f}: not a text file") from None


def _num(row: dict[str, str], key: str) -> float:
    v = row.get(key, "")
    try:
        return float(v) if v else math.nan
    except ValueError:
        return math.nan


def _stats(d: np.ndarray) -> dict[str, Any]:
    a = np.abs(d[np.isfinite(d)])
    if len(a) == 0:
        return {"n": 0, "median": None, "p95": None, "max": None}
    return {
        "n": len(a),
        "median": float(np.median(a)),
        "p95": float(np.percentile(a, 95)),
        "max": float(a.max()),
    }


@dataclass
class Comparison:
    """What :func:`compare` found; ``frames`` the common frame numbers (sorted), ``theta_a``/``theta_b``
    (n, 6) degrees (NaN where not ok), ``d_theta``/``d_phi`` (n, 6) B − A."""

    a: Path
    b: Path
    frames: np.ndarray
    theta_a: np.ndarray
    theta_b: np.ndarray
    d_theta: np.ndarray
    d_phi: np.ndarray
    tips_a: np.ndarray
    tips_b: np.ndarray
    only_a: list[int] = field(default_factory=list)
    only_b: list[int] = field(default_factory=list)
    ok_to_failed: list[int] = field(default_factory=list)
    failed_to_ok: list[int] = field(default_factory=list)
    phi_min_theta_deg: float = PHI_MIN_THETA_DEG

    def per_finger(self) -> dict[str, dict[str, Any]]:
        return {
            f: {"theta_deg": _stats(self.d_theta[:, i]), "phi_deg": _stats(self.d_phi[:, i])}
            for i, f in enumerate(FINGERS)
        }

    def largest(self, n: int = 10) -> list[dict[str, Any]]:
        """The ``n`` largest |Δθ| (frame, finger, θ in A and B)."""
        d = np.nan_to_num(np.abs(self.d_theta), nan=-1.0)
        order = np.argsort(-d, axis=None, kind="stable")[:n]
        out = []
        for k in order:
            i, j = divmod(int(k), len(FINGERS))
            if d[i, j] < 0:
                break
            out.append(
                {
                    "frame": int(self.frames[i]),
                    "finger": FINGERS[j],
                    "theta_a_deg": float(self.theta_a[i, j]),
                    "theta_b_deg": float(self.theta_b[i, j]),
                    "d_theta_deg": float(self.d_theta[i, j]),
                }
            )
        return out

    def summary(self) -> dict[str, Any]:
        return {
            "a": str(self.a),
            "b": str(self.b),
            "frames_compared": len(self.frames),
            "only_in_a": len(self.only_a),
            "only_in_b": len(self.only_b),
            "ok_to_failed": self.ok_to_failed,
            "failed_to_ok": self.failed_to_ok,
            "phi_min_theta_deg": self.phi_min_theta_deg,
            "per_finger": self.per_finger(),
            "largest_changes": self.largest(),
        }


def compare(a: Path, b: Path, phi_min_theta_deg: float = PHI_MIN_THETA_DEG) -> Comparison:
    """Compare the reconstructions in ``a`` and ``b`` (see the module docstring)."""
    rows_a, rows_b = load(a), load(b)
    common = sorted(set(rows_a) & set(rows_b))
    if not common:
        raise BatchError(
            f"{a} and {b} have no frame numbers in common: not reconstructions of the same frames"
        )
    n = len(common)
    th = np.full((2, n, 6), np.nan)
    ph = np.full((2, n, 6), np.nan)
    tips = np.full((2, n, 6, 3), np.nan)
    for s, rows in enumerate((rows_a, rows_b)):
        for i, k in enumerate(common):
            r = rows[k]
            for j, f in enumerate(FINGERS):
                if r.get(f"{f}_ok") == "1":
                    th[s, i, j] = _num(r, f"{f}_theta_deg")
                    ph[s, i, j] = _num(r, f"{f}_phi_deg")
                tips[s, i, j] = [_num(r, f"{f}_tip_{c}_mm") for c in "xyz"]
    d_phi = (ph[1] - ph[0] + 180.0) % 360.0 - 180.0
    bent = (th[0] >= phi_min_theta_deg) & (th[1] >= phi_min_theta_deg)
    ok_a = np.array([rows_a[k]["ok"] == "1" for k in common])
    ok_b = np.array([rows_b[k]["ok"] == "1" for k in common])
    frames = np.array(common)
    return Comparison(
        a,
        b,
        frames,
        th[0],
        th[1],
        th[1] - th[0],
        np.where(bent, d_phi, np.nan),
        tips[0],
        tips[1],
        sorted(set(rows_a) - set(rows_b)),
        sorted(set(rows_b) - set(rows_a)),
        frames[ok_a & ~ok_b].tolist(),
        frames[~ok_a & ok_b].tolist(),
        phi_min_theta_deg,
    )


__all__ = ["PHI_MIN_THETA_DEG", "Comparison", "compare", "load"]

"""Ground truth from the simulated camera, and the online reconstruction's error against it.

The simulated camera (:mod:`sim.camera`) draws each frame's index in the frame-code strip and
serves that frame's true pose at ``GET /truth/<index>``. Frames are matched by that code, so the
comparison does not depend on which frames the controller received or dropped.
"""

from __future__ import annotations

import json
import urllib.error
import urllib.request
from typing import Any

import numpy as np

from analysis.deflection import PHI_MIN_THETA_DEG, defined_phi
from evaluation.figures import stats
from kinematics.names import FINGERS
from vision.frame_record import FrameRecord


def truth_base(camera_url: str, timeout_s: float = 2.0) -> str | None:
    """``http://HOST:PORT`` of a simulated camera (one that serves ``/truth/latest``), else None."""
    if not camera_url.startswith("http://") or not camera_url.endswith("/stream.mjpg"):
        return None
    base = camera_url[: -len("/stream.mjpg")]
    try:
        with urllib.request.urlopen(f"{base}/truth/latest", timeout=timeout_s) as resp:
            json.loads(resp.read())
    except (urllib.error.URLError, OSError, ValueError):
        return None
    return base


def fetch_truth(base: str, codes: list[int], timeout_s: float = 2.0) -> dict[int, dict[str, Any]]:
    """The truth of each frame code still kept by the camera (missing codes are left out)."""
    out: dict[int, dict[str, Any]] = {}
    for code in sorted(set(codes)):
        try:
            with urllib.request.urlopen(f"{base}/truth/{code}", timeout=timeout_s) as resp:
                out[code] = json.loads(resp.read())
        except (urllib.error.URLError, OSError, ValueError):
            continue
    return out


def compare(
    outcomes: list[FrameRecord],
    truth: dict[int, dict[str, Any]],
    phi_min_theta_deg: float = PHI_MIN_THETA_DEG,
) -> dict[str, Any]:
    """Bending (θ) and deflection (φ) errors, degrees, over the fingers each frame reconstructed.

    Returns ``frames_compared``, ``bending_error_deg`` {median, p95, max, n}, ``deflection_error_deg``
    (over the fingers whose true |θ| is at least ``phi_min_theta_deg``, reported as
    ``deflection_min_theta_deg``: φ is undefined near θ = 0)
    and ``bending_error_by_finger_deg`` {F: median}.
    """
    theta_err: list[np.ndarray] = []
    phi_err: list[np.ndarray] = []
    compared = 0
    for o in outcomes:
        t = truth.get(o.code) if o.code is not None else None
        if t is None or not o.ok:
            continue
        angles = t["angles_deg"]
        true_theta = np.array([angles[f"{f}_theta_deg"] for f in FINGERS])
        true_phi = np.array([angles[f"{f}_phi_deg"] for f in FINGERS])
        theta_err.append(np.abs(o.theta_deg - true_theta))
        # φ only where the true bending makes it defined (analysis.deflection): undefined near θ = 0
        phi_err.append(np.abs(o.phi_deg - defined_phi(true_theta, true_phi, phi_min_theta_deg)))
        compared += 1

    def pooled(rows: list[np.ndarray]) -> dict[str, Any]:
        return stats(np.concatenate(rows) if rows else np.empty(0))

    by_finger: dict[str, float | None] = {}
    if theta_err:
        m = np.vstack(theta_err)
        for i, f in enumerate(FINGERS):
            col = m[:, i][np.isfinite(m[:, i])]
            by_finger[f] = float(np.median(col)) if col.size else None
    return {
        "source": "simulated camera /truth, matched by frame-index code",
        "frames_with_truth": sum(1 for o in outcomes if o.code is not None and o.code in truth),
        "frames_compared": compared,
        "bending_error_deg": pooled(theta_err),
        "deflection_error_deg": pooled(phi_err),
        "deflection_min_theta_deg": phi_min_theta_deg,
        "bending_error_by_finger_deg": by_finger,
    }

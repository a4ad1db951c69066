"""Where a finger's deflection φ means something: φ is the direction of bending, undefined at θ = 0.

Near zero bending the fingertip moves by about L·θ/2 for the whole turn of φ (L ≈ 100 mm: 8.7 mm at
θ = 10°), so a millimetre of tip noise turns φ by several degrees at small θ and by anything at rest
(±20° jumps in the plots of a finger at rest). φ is therefore used only where |θ| ≥ a threshold: the
analysis config's ``[deflection] min_theta_deg`` (default :data:`PHI_MIN_THETA_DEG`), in the report's
plots and figures and the demo's deflection error alike.
"""

from __future__ import annotations

import numpy as np

#: The least bending |θ| (degrees) at which a finger's deflection φ is shown and counted, by default.
PHI_MIN_THETA_DEG = 10.0


def defined_phi(theta_deg: np.ndarray, phi_deg: np.ndarray, min_theta_deg: float = PHI_MIN_THETA_DEG):
    """``phi_deg`` with NaN wherever |``theta_deg``| < ``min_theta_deg`` (or θ unknown); same shape."""
    theta = np.asarray(theta_deg, dtype=float)
    phi = np.asarray(phi_deg, dtype=float)
    with np.errstate(invalid="ignore"):
        keep = np.abs(theta) >= min_theta_deg
    return np.where(keep, phi, np.nan)

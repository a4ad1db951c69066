"""The hand frame, stated once for the whole project.

* Origin: the base of the hand, where the palm meets its mount.
* ``+z``: along the straight fingers, from the palm toward the fingertips.
* ``+x``: toward the grasp side, the side the long fingers bend to under positive pressure.
* ``+y``: across the palm, from the little finger (F4) toward the index finger (F1).
* Right-handed: ``x × y = z``.

All lengths are millimetres and all angles radians inside the code. Views of the mirror rig
(calib.toml, docs/files/calib.md) name which of these axes their image axes show:

* ``top`` looks down ``-z`` onto the x–y plane (all fingertips seen from above);
* ``left`` looks at the grasp side (along ``-x``) and shows the y–z plane, with the main thumb F5;
* ``right`` looks at the back (along ``+x``) and shows the y–z plane, with the vice thumb F6;
* ``front`` and ``back`` look along ``-y`` and ``+y`` and show the x–z plane, the bending of F1–F4 in profile.
"""

from __future__ import annotations

import numpy as np

#: Unit vectors of the hand frame, by signed axis name as calib.toml writes them.
AXES: dict[str, np.ndarray] = {
    "+x": np.array([1.0, 0.0, 0.0]),
    "-x": np.array([-1.0, 0.0, 0.0]),
    "+y": np.array([0.0, 1.0, 0.0]),
    "-y": np.array([0.0, -1.0, 0.0]),
    "+z": np.array([0.0, 0.0, 1.0]),
    "-z": np.array([0.0, 0.0, -1.0]),
}

"""A SimCamera in its own process, for the camera system tests.

Prints the stream URL on its first line, then reads commands from stdin: ``fault NAME`` / ``fault none``,
``quit``. The pose sweeps the fingers' bending slowly so consecutive frames differ.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from kinematics.model import HandConfig
from sim.camera import SimCamera

T0 = time.monotonic_ns()


def pose() -> tuple[int, HandConfig]:
    t = time.monotonic_ns()
    s = (t - T0) / 1e9
    theta = 30.0 + 20.0 * np.sin(s + np.arange(6))
    return t, HandConfig.from_degrees(theta=theta)


def main() -> int:
    fps = float(sys.argv[1]) if len(sys.argv) > 1 else 10.0
    cam = SimCamera(pose, fps=fps, port=0, seed=3)
    print(cam.start(), flush=True)
    for line in sys.stdin:
        words = line.split()
        if not words:
            continue
        if words[0] == "quit":
            break
        if words[0] == "fault":
            cam.set_fault(None if words[1] == "none" else words[1])
            print(f"fault {words[1]}", flush=True)
    cam.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())

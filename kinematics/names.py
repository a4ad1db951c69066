"""The nine actuator channels of the hand, named exactly so everywhere (configs, logs, tables, UI)."""

from __future__ import annotations

#: Soft fingers: F1 index, F2 middle, F3 ring, F4 little, F5 main thumb, F6 vice thumb.
FINGERS: tuple[str, ...] = ("F1", "F2", "F3", "F4", "F5", "F6")
#: Palm actuators.
PALM: tuple[str, ...] = ("P1", "P2", "P3")
#: All actuator channels, fingers first.
CHANNELS: tuple[str, ...] = FINGERS + PALM
#: Fingers mapped by the nearest fingertip in 3D (the paper's strategy for F1–F4).
LONG_FINGERS: tuple[str, ...] = FINGERS[:4]
#: Thumbs, mapped by the y–z position of the tip and the slope angle of the centreline (F5, F6).
THUMBS: tuple[str, ...] = FINGERS[4:]

FINGER_LABELS: dict[str, str] = {
    "F1": "index",
    "F2": "middle",
    "F3": "ring",
    "F4": "little",
    "F5": "main thumb",
    "F6": "vice thumb",
    "P1": "palm 1",
    "P2": "palm 2",
    "P3": "palm 3",
}


def frame_columns() -> list[str]:
    """The columns of ``frames.csv`` in docs/run-folder.md's order: the contract between the controller, the
    offline reconstruction and the analysis (pressures and setpoints in kPa, angles in degrees, tips and
    residuals in mm; per finger its quality: residual and number of views; ``source`` the image file)."""
    cols = ["frame", "time_s", "exposure_s", "ok", "failure"]
    for c in CHANNELS:
        cols += [f"{c}_pressure_kpa", f"{c}_setpoint_kpa"]
    for f in FINGERS:
        cols += [
            f"{f}_theta_deg",
            f"{f}_phi_deg",
            f"{f}_tip_x_mm",
            f"{f}_tip_y_mm",
            f"{f}_tip_z_mm",
            f"{f}_ok",
            f"{f}_residual_mm",
            f"{f}_views",
        ]
    cols += [f"{p}_phi_deg" for p in PALM]
    cols.append("source")
    return cols

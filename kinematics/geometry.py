"""The hand's geometry: where each palm actuator and finger sits, how long it is, how far it bends.

Defaults describe the paper's six-finger hand (four long fingers on an arching palm, a main thumb on
the grasp side and a vice thumb on the back, each thumb on its own palm actuator). Everything can be
overridden from a geometry table (the ``[hand]`` TOML a lab writes for its own hand), parsed here from
a plain ``dict`` so that this package stays free of file I/O.

Frames (see :mod:`kinematics.frame`): a palm actuator's ``mount`` is given in the hand frame; a finger's
``mount`` is given in the tip frame of the palm actuator that carries it. In a mount, ``axis`` is the
segment's straight direction (its local ``+z``) and ``bend_toward`` the direction it bends to under
positive pressure (its local ``+x``, made orthogonal to ``axis``).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from kinematics.errors import KinematicsError
from kinematics.names import FINGERS, PALM


@dataclass(frozen=True)
class Mount:
    """A segment's base frame in its parent frame: origin (mm), straight axis and bending direction."""

    origin_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    bend_toward: tuple[float, float, float] = (1.0, 0.0, 0.0)

    def rotation(self) -> np.ndarray:
        """Columns (3, 3): local x (bending direction), local y, local z (straight axis), parent frame."""
        z = np.asarray(self.axis, dtype=float)
        nz = np.linalg.norm(z)
        if nz == 0.0:
            raise KinematicsError("mount axis must not be the zero vector")
        z = z / nz
        x = np.asarray(self.bend_toward, dtype=float)
        x = x - z * float(x @ z)
        nx = np.linalg.norm(x)
        if nx < 1e-9:
            raise KinematicsError(f"mount bend_toward {self.bend_toward} is parallel to axis {self.axis}")
        x = x / nx
        y = np.cross(z, x)
        return np.column_stack([x, y, z])

    def matrix(self) -> np.ndarray:
        """The homogeneous transform (4, 4) from the segment's base frame to its parent frame."""
        out = np.eye(4)
        out[:3, :3] = self.rotation()
        out[:3, 3] = self.origin_mm
        return out


@dataclass(frozen=True)
class PalmActuator:
    """One palm actuator: a constant-curvature segment bent by ``phi_P`` in its mount's x–z plane."""

    name: str
    mount: Mount
    length_mm: float
    range_deg: tuple[float, float]


@dataclass(frozen=True)
class FingerGeometry:
    """One soft finger: a constant-curvature segment on the tip of its palm actuator."""

    name: str
    palm: str
    mount: Mount
    length_mm: float
    theta_range_deg: tuple[float, float]
    phi_range_deg: tuple[float, float]
    radius_mm: float = 7.0

    def ranges_rad(self, palm: PalmActuator) -> np.ndarray:
        """Bounds (3, 2) of the finger's workspace parameters (phi_P, phi_F, theta_F) in rad."""
        return np.radians(np.array([palm.range_deg, self.phi_range_deg, self.theta_range_deg], dtype=float))


def _tilted(
    angle_deg: float, outward: float
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Axis and bending direction of a thumb tilted ``angle_deg`` from +z toward ``outward``·y."""
    a = math.radians(angle_deg)
    axis = (0.0, outward * math.sin(a), math.cos(a))
    bend = (0.0, -outward * math.cos(a), math.sin(a))
    return axis, bend


def _default_palm() -> tuple[PalmActuator, ...]:
    axis1, bend1 = _tilted(30.0, +1.0)
    axis3, bend3 = _tilted(30.0, -1.0)
    return (
        PalmActuator("P1", Mount((22.0, 30.0, 12.0), axis1, bend1), 25.0, (-15.0, 45.0)),
        PalmActuator("P2", Mount((0.0, 0.0, 35.0)), 60.0, (-10.0, 30.0)),
        PalmActuator("P3", Mount((-22.0, -30.0, 12.0), axis3, bend3), 25.0, (-15.0, 45.0)),
    )


def _default_fingers() -> tuple[FingerGeometry, ...]:
    # The long fingers stand on the palm's back layer, 12 mm behind the arch's centreline: that lever
    # is why arching the palm moves the fingertips along z while bending a finger does not.
    long = [
        FingerGeometry(name, "P2", Mount((-12.0, y, 0.0)), length, (-60.0, 110.0), (-15.0, 15.0))
        for name, y, length in (
            ("F1", 27.0, 70.0),
            ("F2", 9.0, 76.0),
            ("F3", -9.0, 70.0),
            ("F4", -27.0, 60.0),
        )
    ]
    thumbs = [
        FingerGeometry("F5", "P1", Mount(), 55.0, (-30.0, 100.0), (-20.0, 20.0), radius_mm=7.5),
        FingerGeometry("F6", "P3", Mount(), 55.0, (-30.0, 100.0), (-20.0, 20.0), radius_mm=7.5),
    ]
    return (*long, *thumbs)


@dataclass(frozen=True)
class PalmBody:
    """The palm's rigid body, for drawing only: a box from z = 0 up to the arch (mm)."""

    width_mm: float = 84.0
    thickness_mm: float = 30.0
    height_mm: float = 35.0


@dataclass(frozen=True)
class HandGeometry:
    """The whole hand: three palm actuators and six fingers, in the canonical channel order."""

    palm: tuple[PalmActuator, ...] = field(default_factory=_default_palm)
    fingers: tuple[FingerGeometry, ...] = field(default_factory=_default_fingers)
    body: PalmBody = field(default_factory=PalmBody)

    def __post_init__(self) -> None:
        names = tuple(p.name for p in self.palm)
        if names != PALM:
            raise KinematicsError(f"palm actuators must be {', '.join(PALM)} in that order, got {names}")
        names = tuple(f.name for f in self.fingers)
        if names != FINGERS:
            raise KinematicsError(f"fingers must be {', '.join(FINGERS)} in that order, got {names}")
        for f in self.fingers:
            if f.palm not in PALM:
                raise KinematicsError(f"finger {f.name}: palm = {f.palm!r} is not one of {', '.join(PALM)}")
            if not f.length_mm > 0:
                raise KinematicsError(f"finger {f.name}: length_mm must be positive, got {f.length_mm}")
            for key, (lo, hi) in (("theta_range_deg", f.theta_range_deg), ("phi_range_deg", f.phi_range_deg)):
                if not lo <= hi:
                    raise KinematicsError(f"finger {f.name}: {key} = [{lo}, {hi}] is out of order")
                if not lo > -180.0 and hi < 180.0:
                    raise KinematicsError(f"finger {f.name}: {key} = [{lo}, {hi}] must lie within ±180°")
        for p in self.palm:
            lo, hi = p.range_deg
            if not p.length_mm > 0:
                raise KinematicsError(
                    f"palm actuator {p.name}: length_mm must be positive, got {p.length_mm}"
                )
            if not lo <= hi:
                raise KinematicsError(f"palm actuator {p.name}: range_deg = [{lo}, {hi}] is out of order")
            p.mount.rotation()  # raises on a degenerate mount
        for f in self.fingers:
            f.mount.rotation()

    def finger(self, name: str) -> FingerGeometry:
        return self.fingers[FINGERS.index(name)]

    def palm_of(self, finger: str) -> PalmActuator:
        return self.palm[PALM.index(self.finger(finger).palm)]

    def fingers_on(self, palm: str) -> tuple[str, ...]:
        """The fingers carried by palm actuator ``palm``, in channel order."""
        return tuple(f.name for f in self.fingers if f.palm == palm)

    def to_dict(self) -> dict[str, Any]:
        """A plain, JSON- and TOML-friendly description (the inverse of :meth:`from_dict`)."""
        return {
            "palm": {p.name: _strip_name(asdict(p)) for p in self.palm},
            "fingers": {f.name: _strip_name(asdict(f)) for f in self.fingers},
            "body": asdict(self.body),
        }

    def fingerprint(self) -> str:
        """A short hash of the geometry, so a stored workspace knows what it was built from."""
        text = json.dumps(self.to_dict(), sort_keys=True, default=list)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "geometry") -> HandGeometry:
        """Defaults overridden by ``data`` (the shape :meth:`to_dict` gives; any key may be left out).

        ``where`` names the source in error messages (a file name, usually).
        """
        known = {"palm", "fingers", "body"}
        for key in data:
            if key not in known:
                raise KinematicsError(f"{where}: unknown key {key!r} (expected one of {sorted(known)})")
        base = cls()
        palm = list(base.palm)
        for name, over in _table(data, "palm", where).items():
            if name not in PALM:
                raise KinematicsError(f"{where}: [palm.{name}] is not a palm actuator ({', '.join(PALM)})")
            i = PALM.index(name)
            palm[i] = _override(palm[i], over, f"{where}: [palm.{name}]")
        fingers = list(base.fingers)
        for name, over in _table(data, "fingers", where).items():
            if name not in FINGERS:
                raise KinematicsError(f"{where}: [fingers.{name}] is not a finger ({', '.join(FINGERS)})")
            i = FINGERS.index(name)
            fingers[i] = _override(fingers[i], over, f"{where}: [fingers.{name}]")
        body = _override(base.body, _table(data, "body", where), f"{where}: [body]")
        try:
            return cls(tuple(palm), tuple(fingers), body)
        except KinematicsError as exc:
            raise KinematicsError(f"{where}: {exc}") from None


def _strip_name(d: dict[str, Any]) -> dict[str, Any]:
    d.pop("name", None)
    return d


def _table(data: dict[str, Any], key: str, where: str) -> dict[str, Any]:
    value = data.get(key, {})
    if not isinstance(value, dict):
        raise KinematicsError(f"{where}: [{key}] must be a table, got {type(value).__name__}")
    return value


def _override(obj: Any, over: Any, where: str) -> Any:
    """``obj`` (a frozen dataclass) with the fields named in ``over`` replaced, types checked."""
    if not isinstance(over, dict):
        raise KinematicsError(f"{where} must be a table, got {type(over).__name__}")
    fields = {k: v for k, v in asdict(obj).items() if k != "name"}
    changes: dict[str, Any] = {}
    for key, value in over.items():
        if key not in fields:
            raise KinematicsError(f"{where}: unknown key {key!r} (expected one of {sorted(fields)})")
        current = getattr(obj, key)
        if isinstance(current, Mount):
            changes[key] = _override(current, value, f"{where}.{key}")
        elif isinstance(current, tuple):
            if not (isinstance(value, list | tuple) and len(value) == len(current)):
                raise KinematicsError(
                    f"{where}: {key} must be a list of {len(current)} numbers, got {value!r}"
                )
            changes[key] = tuple(_number(v, f"{where}: {key}") for v in value)
        elif isinstance(current, float):
            changes[key] = _number(value, f"{where}: {key}")
        else:
            if not isinstance(value, type(current)):
                raise KinematicsError(f"{where}: {key} must be {type(current).__name__}, got {value!r}")
            changes[key] = value
    return replace(obj, **changes)


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise KinematicsError(f"{where} must be a finite number, got {value!r}")
    return float(value)

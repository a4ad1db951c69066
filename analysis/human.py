"""Human-hand keypoint sequences: import, bending angles, and a generator of plausible grasps.

A sequence holds 21 keypoints per frame in the MediaPipe / FreiHAND order: the wrist, then four points per
finger from its base to its tip, thumb first (thumb CMC, MCP, IP, tip; index MCP, PIP, DIP, tip; middle;
ring; little). Coordinates are in mm internally.

Files (:func:`load_human`):

* CSV: one row per frame; columns ``{point}_x_mm``, ``{point}_y_mm``, ``{point}_z_mm`` (or ``_m`` for metres)
  for the 21 :data:`KEYPOINT_NAMES` (``pinky`` is accepted for ``little``); optional ``time_s`` and ``stage``.
* JSON: ``{"keypoints": [[[x, y, z] × 21] × N], "time_s": [...], "stage": [...], "units": "mm" | "m"}``
  (``time_s``, ``stage`` and ``units`` optional), or a list of per-frame objects
  ``[{"keypoints": [[x, y, z] × 21], "time_s": t, "stage": name}, …]``.
* NumPy ``.npy``: an array (N, 21, 3) or (N, 63).

Without ``time_s`` frames are spaced at the config's ``fps``; without ``units`` the config's units apply.
Every file is checked for the order: each finger's second point must lie farther from the wrist than its
base, and the thumb's base must be the base nearest the wrist (a little-finger-first or wrist-last file
fails).
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from analysis.errors import AnalysisError
from analysis.runfolder import Stage, read_run
from checked import FileProblems, read_text

HUMAN_FINGERS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "little")
_JOINTS = {
    "thumb": ("cmc", "mcp", "ip", "tip"),
    "index": ("mcp", "pip", "dip", "tip"),
    "middle": ("mcp", "pip", "dip", "tip"),
    "ring": ("mcp", "pip", "dip", "tip"),
    "little": ("mcp", "pip", "dip", "tip"),
}
#: The 21 keypoints in MediaPipe / FreiHAND order.
KEYPOINT_NAMES: tuple[str, ...] = ("wrist", *tuple(f"{f}_{j}" for f in HUMAN_FINGERS for j in _JOINTS[f]))
#: Soft finger → human finger. F6 (the vice thumb) has no human counterpart.
ROBOT_TO_HUMAN: dict[str, str | None] = {
    "F1": "index",
    "F2": "middle",
    "F3": "ring",
    "F4": "little",
    "F5": "thumb",
    "F6": None,
}


def chain_indices(finger: str) -> list[int]:
    """Keypoint indices (4,) of a human finger's chain, base to tip."""
    k = HUMAN_FINGERS.index(finger)
    return [1 + 4 * k + j for j in range(4)]


@dataclass(frozen=True)
class HumanSequence:
    """``keypoints`` (N, 21, 3) mm; ``time_s`` (N,) s; ``stage`` (N,) names or None; ``source`` for
    reports."""

    keypoints: np.ndarray
    time_s: np.ndarray
    stage: np.ndarray | None = None
    source: str = "human sequence"

    @property
    def n_frames(self) -> int:
        return int(self.keypoints.shape[0])

    def bending_deg(self, include_base_joint: bool = False) -> dict[str, np.ndarray]:
        """Bending angle (N,) deg per human finger (see :func:`chain_bending_deg`)."""
        return {f: chain_bending_deg(self.keypoints, f, include_base_joint) for f in HUMAN_FINGERS}

    def tips_mm(self) -> dict[str, np.ndarray]:
        """Fingertip positions (N, 3) mm per human finger."""
        return {f: self.keypoints[:, chain_indices(f)[-1], :] for f in HUMAN_FINGERS}

    def stages(self, initial: str = "rest") -> list[Stage]:
        """Stages from the per-frame labels: each change of label starts a stage (empty without labels)."""
        if self.stage is None or not self.n_frames:
            return []
        out: list[Stage] = []
        start = 0
        for i in range(1, self.n_frames + 1):
            if i == self.n_frames or self.stage[i] != self.stage[start]:
                end = self.time_s[i] if i < self.n_frames else self.time_s[-1]
                name = str(self.stage[start]) or initial
                out.append(Stage(name, float(self.time_s[start]), float(end)))
                start = i
        return out


def _angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (…,) rad between vectors a and b (…, 3); NaN where either has zero length."""
    na = np.linalg.norm(a, axis=-1)
    nb = np.linalg.norm(b, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.einsum("...i,...i->...", a, b) / (na * nb)
    cos = np.where((na > 0) & (nb > 0), np.clip(cos, -1.0, 1.0), np.nan)
    return np.arccos(cos)


def chain_bending_deg(keypoints: np.ndarray, finger: str, include_base_joint: bool = False) -> np.ndarray:
    """A finger's bending angle (N,) deg from the included angles of its four-point chain.

    At each interior point the included angle α is the angle between the two segments meeting there
    (180° for a straight finger); the finger's bending is Σ (180° − α) over its two interior points, the total
    turning of the chain from base segment to tip segment. With ``include_base_joint`` the joint at the base
    (wrist → base → second point) is added. ``keypoints`` (N, 21, 3).
    """
    idx = chain_indices(finger)
    p = keypoints[:, idx, :]
    seg = np.diff(p, axis=1)  # (N, 3, 3)
    bend = _angle_between(seg[:, 0], seg[:, 1]) + _angle_between(seg[:, 1], seg[:, 2])
    if include_base_joint:
        bend = bend + _angle_between(p[:, 0] - keypoints[:, 0], seg[:, 0])
    return np.degrees(bend)


def check_order(keypoints: np.ndarray, where: str) -> None:
    """Raise :class:`AnalysisError` if ``keypoints`` (N, 21, 3) do not look like the MediaPipe order."""
    order_help = (
        "expected MediaPipe/FreiHAND order: wrist, then thumb, index, middle, ring, little, 4 points each "
        "from "
        "base to tip"
    )
    finite = np.all(np.isfinite(keypoints), axis=(1, 2))
    if not finite.any():
        raise AnalysisError(f"{where}: no frame has all 21 keypoints")
    kp = keypoints[finite]
    wrist = kp[:, :1, :]
    dist = np.linalg.norm(kp - wrist, axis=-1)  # (n, 21)
    for f in HUMAN_FINGERS:
        base, second = chain_indices(f)[:2]
        if np.mean(dist[:, second] > dist[:, base]) < 0.8:
            raise AnalysisError(
                f"{where}: the {f}'s second point ({KEYPOINT_NAMES[second]}) is not farther from the wrist "
                "than "
                f"its base ({KEYPOINT_NAMES[base]}) in most frames; {order_help}"
            )
    bases = np.array([chain_indices(f)[0] for f in HUMAN_FINGERS])
    nearest = np.argmin(np.median(dist[:, bases], axis=0))
    if nearest != 0:
        raise AnalysisError(
            f"{where}: the base nearest the wrist is point {bases[nearest]} "
            f"({KEYPOINT_NAMES[bases[nearest]]} in "
            f"the expected order), not the thumb's base (point 1); {order_help}"
        )


def _as_frames(array: np.ndarray, where: str) -> np.ndarray:
    array = np.asarray(array, dtype=float)
    if array.ndim == 2 and array.shape[1] == 63:
        array = array.reshape(-1, 21, 3)
    if array.ndim != 3 or array.shape[1:] != (21, 3):
        hint = (
            " (2-D keypoints cannot give 3-D bending angles)"
            if array.ndim == 3 and array.shape[2] == 2
            else ""
        )
        raise AnalysisError(
            f"{where}: expected keypoints of shape (frames, 21, 3) or (frames, 63), got {array.shape}{hint}"
        )
    if array.shape[0] < 2:
        raise AnalysisError(f"{where}: needs at least 2 frames, got {array.shape[0]}")
    return array


def _scale(units: str, where: str) -> float:
    if units not in ("mm", "m"):
        raise AnalysisError(f'{where}: units must be "mm" or "m", got {units!r}')
    return 1000.0 if units == "m" else 1.0


def _read_csv(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    """Header and rows of a CSV through the guarded read ("pinky" read as "little"); a binary file, a
    field over the csv module's limit or a broken quote is an :class:`AnalysisError` naming the line."""
    try:
        text = read_text(path, "human-hand CSV")
    except FileProblems as exc:
        raise AnalysisError(str(exc)) from None
    reader = csv.DictReader(io.StringIO(text, newline=""))
    try:
        header = [h.replace("pinky", "little") for h in (reader.fieldnames or [])]
        rows = [{k.replace("pinky", "little"): v for k, v in r.items() if k is not None} for r in reader]
    except csv.Error as exc:
        raise AnalysisError(f"{path} line {reader.line_num}: not a readable CSV row ({exc})") from None
    return header, rows


def _cell(row: dict[str, str], column: str, path: Path, line: int) -> float:
    cell = row.get(column)
    cell = cell.strip() if isinstance(cell, str) else ""
    if not cell:
        return np.nan
    try:
        return float(cell)
    except ValueError:
        raise AnalysisError(f"{path} line {line}, column {column}: {cell[:40]!r} is not a number") from None


def _load_csv(path: Path) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None, str]:
    header, rows = _read_csv(path)
    units = "m" if "wrist_x_m" in header else "mm"
    cols = [f"{name}_{axis}_{units}" for name in KEYPOINT_NAMES for axis in "xyz"]
    missing = [c for c in cols if c not in header]
    if missing:
        raise AnalysisError(
            f"{path}: missing keypoint column(s) {', '.join(missing[:6])}{' …' if len(missing) > 6 else ''}; "
            "a human CSV has {point}_x_mm/_y_mm/_z_mm columns for the 21 points " + ", ".join(KEYPOINT_NAMES)
        )
    values = np.array([[_cell(row, c, path, n + 2) for c in cols] for n, row in enumerate(rows)]).reshape(
        -1, 63
    )
    time = None
    if "time_s" in header:
        time = np.array([_cell(row, "time_s", path, n + 2) for n, row in enumerate(rows)])
        if not np.all(np.isfinite(time)):
            raise AnalysisError(f"{path}: column time_s must hold a number in every row")
    stage = np.array([r["stage"] for r in rows], dtype=object) if "stage" in header else None
    return values, time, stage, units


def _read_json(path: Path) -> Any:
    """The JSON document in ``path`` through the guarded read; bad bytes, syntax or nesting are an
    :class:`AnalysisError`."""
    try:
        return json.loads(read_text(path, "human-hand JSON"))
    except FileProblems as exc:
        raise AnalysisError(str(exc)) from None
    except json.JSONDecodeError as exc:
        raise AnalysisError(f"{path}: not valid JSON ({exc})") from None
    except RecursionError:
        raise AnalysisError(f"{path}: arrays nested too deeply; expected frames × 21 × [x, y, z]") from None


def _load_json(path: Path, units: str) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None, str]:
    data = _read_json(path)
    if isinstance(data, list) and data and all(isinstance(f, dict) and "keypoints" in f for f in data):
        # One object per frame, as per-frame exporters write them.
        frames = data
        data = {"keypoints": [f["keypoints"] for f in frames]}
        if all("time_s" in f for f in frames):
            data["time_s"] = [f["time_s"] for f in frames]
        if all("stage" in f for f in frames):
            data["stage"] = [f["stage"] for f in frames]
        units = str(frames[0].get("units", units))
    if not isinstance(data, dict) or "keypoints" not in data:
        raise AnalysisError(
            f'{path}: expected an object with "keypoints" (frames × 21 × [x, y, z]) or a list of per-frame '
            'objects each with "keypoints" (21 × [x, y, z])'
        )
    try:
        keypoints = np.asarray(data["keypoints"], dtype=float)
    except (TypeError, ValueError):
        raise AnalysisError(
            f'{path}: "keypoints" must be a regular frames × 21 × 3 array of numbers'
        ) from None
    time = np.asarray(data["time_s"], dtype=float) if "time_s" in data else None
    stage = np.asarray(data["stage"], dtype=object) if "stage" in data else None
    return keypoints, time, stage, str(data.get("units", units))


def load_human(path: str | Path, units: str = "mm", fps: float = 30.0, check: bool = True) -> HumanSequence:
    """Load a human keypoint sequence from CSV, JSON or ``.npy`` (see the module notes)."""
    path = Path(path)
    if not path.is_file():
        raise AnalysisError(f"human-hand file {path} does not exist")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        raw, time, stage, units = _load_csv(path)
    elif suffix == ".json":
        raw, time, stage, units = _load_json(path, units)
    elif suffix == ".npy":
        try:
            raw = np.load(path, allow_pickle=False)
        except ValueError as exc:
            raise AnalysisError(f"{path}: not a plain NumPy array file ({exc})") from None
        time, stage = None, None
    else:
        raise AnalysisError(f"{path}: unknown human-hand file type {suffix!r}; use .csv, .json or .npy")
    keypoints = _as_frames(raw, str(path)) * _scale(units, str(path))
    n = keypoints.shape[0]
    if time is None:
        time = np.arange(n) / fps
    if time.shape != (n,) or not np.all(np.isfinite(time)) or np.any(np.diff(time) <= 0):
        raise AnalysisError(f"{path}: time_s must hold {n} increasing numbers, one per frame")
    if stage is not None and stage.shape != (n,):
        raise AnalysisError(f"{path}: stage must hold {n} names, one per frame")
    if check:
        check_order(keypoints, str(path))
    return HumanSequence(keypoints, time - time[0], stage, source=path.name)


def save_human(seq: HumanSequence, path: str | Path) -> Path:
    """Write ``seq`` as CSV, JSON or ``.npy`` (by suffix) in the format :func:`load_human` reads (mm)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        header = ["time_s"] + (["stage"] if seq.stage is not None else [])
        header += [f"{name}_{axis}_mm" for name in KEYPOINT_NAMES for axis in "xyz"]
        with path.open("w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh)
            writer.writerow(header)
            for i in range(seq.n_frames):
                row: list[object] = [f"{seq.time_s[i]:.6f}"]
                if seq.stage is not None:
                    row.append(seq.stage[i])
                row += [f"{v:.3f}" for v in seq.keypoints[i].reshape(-1)]
                writer.writerow(row)
    elif suffix == ".json":
        data: dict[str, object] = {
            "units": "mm",
            "time_s": np.round(seq.time_s, 6).tolist(),
            "keypoints": np.round(seq.keypoints, 3).tolist(),
        }
        if seq.stage is not None:
            data["stage"] = [str(s) for s in seq.stage]
        path.write_text(json.dumps(data), encoding="utf-8")
    elif suffix == ".npy":
        np.save(path, seq.keypoints)
    else:
        raise AnalysisError(f"{path}: unknown human-hand file type {suffix!r}; use .csv, .json or .npy")
    return path


# -- generator -------------------------------------------------------------------------------------

#: Closure level (0 open .. 1 closed) a human reaches by the end of each named stage; unknown stages hold.
STAGE_CLOSURE: dict[str, float] = {
    "rest": 0.0,
    "grasp": 1.0,
    "hold": 1.0,
    "bidirectional": 1.0,
    "release": 0.0,
}

# Per finger: base position (mm, wrist frame: z toward the fingers, x palm-ward, y toward the thumb),
# straight direction, phalanx lengths (mm), joint flexion at full closure (deg) and resting flexion (deg).
_FINGER_MODEL = {
    "thumb": ((8.0, 22.0, 28.0), (0.55, 0.55, 0.63), (42.0, 32.0, 26.0), (22.0, 30.0, 25.0), (5.0, 8.0, 5.0)),
    "index": ((0.0, 30.0, 90.0), (0.0, 0.08, 1.0), (44.0, 26.0, 22.0), (70.0, 85.0, 55.0), (8.0, 12.0, 6.0)),
    "middle": ((0.0, 9.0, 93.0), (0.0, 0.0, 1.0), (48.0, 29.0, 24.0), (72.0, 88.0, 58.0), (8.0, 12.0, 6.0)),
    "ring": ((0.0, -10.0, 88.0), (0.0, -0.06, 1.0), (45.0, 28.0, 23.0), (60.0, 78.0, 50.0), (8.0, 14.0, 7.0)),
    "little": (
        (0.0, -28.0, 80.0),
        (0.0, -0.14, 1.0),
        (36.0, 21.0, 20.0),
        (45.0, 60.0, 40.0),
        (8.0, 14.0, 7.0),
    ),
}


def _closure(time_s: np.ndarray, stages: list[Stage], lag_s: float) -> np.ndarray:
    """Closure (N,) 0..1 following the stages: within a stage it moves to the stage's level over the first
    60 % of the stage (cosine ramp), starting ``lag_s`` late."""
    out = np.zeros(time_s.size)
    level = 0.0
    for st in stages:
        target = STAGE_CLOSURE.get(st.name, level)
        t0 = st.start_s + lag_s
        ramp = max(0.6 * (st.end_s - st.start_s), 1e-6)
        u = np.clip((time_s - t0) / ramp, 0.0, 1.0)
        value = level + (target - level) * (0.5 - 0.5 * np.cos(np.pi * u))
        out = np.where(time_s >= st.start_s, value, out)
        level = target
    return out


def _chain(base: np.ndarray, direction: np.ndarray, bend_axis: np.ndarray, lengths, flex_rad) -> np.ndarray:
    """Four chain points (N, 4, 3): base and the ends of three phalanges, each rotated by its cumulative
    flexion about ``bend_axis`` (Rodrigues)."""
    n = flex_rad.shape[0]
    pts = np.zeros((n, 4, 3))
    pts[:, 0] = base
    cum = np.zeros(n)
    k = bend_axis / np.linalg.norm(bend_axis)
    d = direction / np.linalg.norm(direction)
    for j in range(3):
        cum = cum + flex_rad[:, j]
        c, s = np.cos(cum)[:, None], np.sin(cum)[:, None]
        rotated = d * c + np.cross(k, d) * s + k * float(k @ d) * (1 - c)
        pts[:, j + 1] = pts[:, j] + lengths[j] * rotated
    return pts


def generate_human_grasp(
    stages: list[Stage] | None = None, fps: float = 30.0, seed: int = 0, noise_mm: float = 1.0
) -> HumanSequence:
    """A plausible human grasp sequence (N, 21, 3) mm for the given stages (default: rest, grasp, hold,
    bidirectional, release over 10 s). A human cannot grasp backwards, so it holds through a
    ``bidirectional`` stage. Each finger flexes its three joints with its own amplitude and a small lag; the
    ring finger follows the middle finger (their coupling); Gaussian noise of ``noise_mm`` is added."""
    if stages is None:
        stages = [
            Stage("rest", 0.0, 1.0),
            Stage("grasp", 1.0, 4.0),
            Stage("hold", 4.0, 5.0),
            Stage("bidirectional", 5.0, 8.0),
            Stage("release", 8.0, 10.0),
        ]
    if not stages:
        raise AnalysisError("generate_human_grasp: needs at least one stage")
    rng = np.random.default_rng(seed)
    t0, t1 = stages[0].start_s, stages[-1].end_s
    time = np.arange(t0, t1 + 0.5 / fps, 1.0 / fps)
    keypoints = np.zeros((time.size, 21, 3))
    lags = {"thumb": 0.05, "index": 0.0, "middle": 0.08, "ring": 0.15, "little": 0.22}
    for f in HUMAN_FINGERS:
        base, direction, lengths, full, rest = (np.asarray(v, dtype=float) for v in _FINGER_MODEL[f])
        closure = _closure(time, stages, lags[f] + rng.uniform(0.0, 0.05))
        flex = np.radians(rest[None, :] + closure[:, None] * (full - rest)[None, :])
        # Fingers flex toward the palm (+x); the thumb flexes across the palm toward the fingers.
        bend_toward = np.array([0.3, -1.0, 0.0]) if f == "thumb" else np.array([1.0, 0.0, 0.0])
        axis = np.cross(direction, bend_toward)
        keypoints[:, chain_indices(f), :] = _chain(base, direction, axis, lengths, flex)
    keypoints += rng.normal(0.0, noise_mm, keypoints.shape)
    labels = np.full(time.size, stages[0].name, dtype=object)
    for st in stages:
        labels[time >= st.start_s] = st.name
    return HumanSequence(keypoints, time - t0, labels, source=f"generated (seed {seed})")


def generate_human_for_run(
    run_dir: str | Path, fps: float = 30.0, seed: int = 0, noise_mm: float = 1.0, initial: str = "rest"
) -> HumanSequence:
    """A generated human grasp that follows the stage marks of the run folder ``run_dir`` (events.csv), for
    demos: the same stages over the same durations, labelled so that the analysis aligns them."""
    stages = read_run(run_dir).stages(initial)
    if not stages:
        raise AnalysisError(f"{run_dir}: the run has no frames to take stages from")
    return generate_human_grasp(stages, fps=fps, seed=seed, noise_mm=noise_mm)

"""Reading a run folder written by the controller's Recorder (docs/run-folder.md).

``frames.csv`` (one row per camera frame) is required; ``events.csv``, ``samples.csv`` and ``summary.json``
are read when present. An empty cell is "no value" and becomes NaN; a finger whose ``{F}_ok`` is 0 has no
values in that frame even if cells are filled (the reconstruction said not to trust them). Frame numbers that
are missing from the table (dropped frames) are inserted as failed frames so that the frame axis is even;
their time is interpolated between neighbours and their failure reads ``missing row``.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from analysis.errors import AnalysisError
from checked import FileProblems, read_text
from kinematics.names import CHANNELS, FINGERS, PALM, frame_columns

EVENT_KINDS = ("state", "step", "mark", "fault", "info", "angle")


#: The failure of a frame inserted for a row frames.csv does not have (a frame number it skipped).
MISSING_ROW = "missing row"
#: frames.csv's columns of text (the others are numbers or 1/0 flags)
TEXT_COLUMNS = ("failure", "source")
#: frames.csv's failure of a frame the reconstruction never took (busy): the frame was *dropped*.
DROPPED_PREFIX = "dropped:"


@dataclass(frozen=True)
class Event:
    time_s: float
    kind: str
    name: str
    detail: str


@dataclass(frozen=True)
class Stage:
    """A stage of the trial: from its mark (or the first frame) to the next mark (or the last frame), s."""

    name: str
    start_s: float
    end_s: float


@dataclass
class RunData:
    """One run's tables as arrays over N frames (rows sorted by frame, missing frames inserted).

    ``pressure_kpa`` / ``setpoint_kpa`` per channel (N,); ``theta_deg`` per finger (N,); ``phi_deg`` per
    finger and palm actuator (N,); ``tips_mm`` per finger (N, 3) hand frame; ``finger_ok`` per finger (N,)
    bool; ``views`` per finger (N,) how many views saw its tip (NaN where not measured).
    """

    path: Path
    frame: np.ndarray
    time_s: np.ndarray
    ok: np.ndarray
    failure: list[str]
    pressure_kpa: dict[str, np.ndarray]
    setpoint_kpa: dict[str, np.ndarray]
    theta_deg: dict[str, np.ndarray]
    phi_deg: dict[str, np.ndarray]
    tips_mm: dict[str, np.ndarray]
    finger_ok: dict[str, np.ndarray]
    events: list[Event] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)
    samples: dict[str, np.ndarray] | None = None
    views: dict[str, np.ndarray] = field(default_factory=dict)
    #: (N,) s each frame's exposure on time_s's clock where the camera stamped it, NaN elsewhere
    exposure_s: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        return int(self.frame.size)

    @property
    def cut_off(self) -> bool:
        """Whether the run was cut off: summary.json still says ``complete: false`` (its controller ended
        without closing the folder, e.g. killed)."""
        return self.summary.get("complete") is False

    @property
    def marks(self) -> list[Event]:
        return sorted((e for e in self.events if e.kind == "mark"), key=lambda e: e.time_s)

    def stages(self, initial: str = "rest") -> list[Stage]:
        """Stages from the marks; the part before the first mark is named ``initial`` (dropped if empty)."""
        if not self.n_frames:
            return []
        t0, t1 = float(np.nanmin(self.time_s)), float(np.nanmax(self.time_s))
        return stages_from_marks([(e.time_s, e.name) for e in self.marks], t0, t1, initial)


def stages_from_marks(marks: list[tuple[float, str]], t0: float, t1: float, initial: str) -> list[Stage]:
    """Stages for marks ``(time_s, name)`` over the span ``t0..t1``: each mark starts a stage. The stage in
    progress at ``t0`` is named by the last mark at or before ``t0`` (``initial`` when there is none)."""
    ordered = sorted(marks)
    before = [n for t, n in ordered if t <= t0]
    marks = [(t, n) for t, n in ordered if t0 < t <= t1]
    starts = [(t0, before[-1] if before else initial), *marks]
    out = []
    for k, (t, name) in enumerate(starts):
        end = starts[k + 1][0] if k + 1 < len(starts) else t1
        if end > t:
            out.append(Stage(name, t, end))
    return out


def stage_labels(time_s: np.ndarray, stages: list[Stage]) -> np.ndarray:
    """The stage name (N,) of each time; times outside every stage get ``""``."""
    labels = np.full(time_s.shape, "", dtype=object)
    for k, st in enumerate(stages):
        last = k == len(stages) - 1
        inside = (time_s >= st.start_s) & ((time_s <= st.end_s) if last else (time_s < st.end_s))
        labels[inside] = st.name
    return labels


def _float(cell: str, where: str) -> float:
    cell = cell.strip()
    if cell == "":
        return math.nan
    try:
        return float(cell)
    except ValueError:
        raise AnalysisError(
            f"{where}: {cell!r} is not a number (leave the cell empty for no value)"
        ) from None


def _flag(cell: str, where: str) -> bool:
    value = cell.strip().lower()
    if value in ("1", "true"):
        return True
    if value in ("0", "false", ""):
        return False
    raise AnalysisError(f"{where}: {cell!r} is not a flag; use 1/0 or true/false")


def _read_csv(path: Path, required: list[str]) -> tuple[list[str], list[dict[str, str]]]:
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            header = list(reader.fieldnames or [])
            missing = [c for c in required if c not in header]
            if missing:
                shown = ", ".join(missing[:8]) + (f" and {len(missing) - 8} more" if len(missing) > 8 else "")
                raise AnalysisError(
                    f"{path}: missing column(s) {shown}; see docs/run-folder.md for the columns"
                )
            rows = list(reader)
    except FileNotFoundError:
        raise AnalysisError(f"{path} does not exist; is this a softhand run folder?") from None
    except UnicodeDecodeError as exc:
        raise AnalysisError(f"{path}: not a UTF-8 text table ({exc.reason} at byte {exc.start})") from None
    except csv.Error as exc:  # a NUL byte (binary data), a field over the csv module's limit, ...
        raise AnalysisError(f"{path} line {reader.line_num}: not a CSV table of ours ({exc})") from None
    return header, rows


def _is_flag(column: str) -> bool:
    """Whether a frames.csv column holds a 1/0 flag (``ok``, ``{F}_ok``)."""
    return column == "ok" or column.endswith("_ok")


def _parse_rows(path: Path, rows: list[dict[str, str]]) -> dict[str, list[Any]]:
    """frames.csv's cells by column, in file order: ``failure`` and ``source`` as text, the flags as bool, the rest as
    float (NaN for an empty cell)."""
    data: dict[str, list[Any]] = {c: [] for c in frame_columns()}
    for n, row in enumerate(rows, start=2):
        where = f"{path} line {n}"
        for c in frame_columns():
            cell = row.get(c) or ""
            if c in TEXT_COLUMNS:
                data[c].append(cell)
            elif _is_flag(c):
                data[c].append(_flag(cell, f"{where}, column {c}"))
            else:
                data[c].append(_float(cell, f"{where}, column {c}"))
    return data


def _frame_order(path: Path, frames: list[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """From the frame numbers in file order: the order that sorts the rows, the full frame axis
    ``first..last`` (M,) with the missing frames, and each sorted row's position on it."""
    frame = np.asarray(frames, dtype=float)
    if not np.all(np.isfinite(frame)) or np.any(frame != np.round(frame)):
        raise AnalysisError(f"{path}: column frame must hold an integer in every row")
    order = np.argsort(frame, kind="stable")
    frame = frame[order].astype(np.int64)
    if np.any(np.diff(frame) == 0):
        dup = int(frame[np.flatnonzero(np.diff(frame) == 0)[0]])
        raise AnalysisError(f"{path}: frame {dup} appears twice; each camera frame has one row")
    full = np.arange(frame[0], frame[-1] + 1)
    return order, full, np.searchsorted(full, frame)


def _spread(column: str, values: list[Any], order: np.ndarray, size: int, pos: np.ndarray) -> Any:
    """One column sorted onto the full frame axis (``size`` frames); a missing frame's cell reads
    ``missing row`` (failure), False (flags) or NaN."""
    sorted_values = [values[i] for i in order]
    if column in TEXT_COLUMNS:
        col = [MISSING_ROW if column == "failure" else ""] * size
        for p, v in zip(pos, sorted_values, strict=True):
            col[p] = v
        return col
    col = np.zeros(size, dtype=bool) if _is_flag(column) else np.full(size, np.nan)
    col[pos] = sorted_values
    return col


def _even_time(path: Path, t: np.ndarray, full: np.ndarray) -> np.ndarray:
    """time_s (M,) s with the missing frames' times interpolated between their neighbours; it must
    increase with the frame."""
    known = np.isfinite(t)
    if known.sum() < 1:
        raise AnalysisError(f"{path}: column time_s is empty in every row")
    steps = np.diff(t[known])
    if np.any(steps <= 0):
        k = int(np.flatnonzero(steps <= 0)[0])
        a, b = full[known][k], full[known][k + 1]
        raise AnalysisError(
            f"{path}: time_s must increase with frame, but frame {b} has time_s {t[known][k + 1]} "
            f"after frame {a} "
            f"with {t[known][k]}; the recorder's clock or frame numbering is wrong"
        )
    if known.sum() >= 2:
        return np.interp(full, full[known], t[known])
    return np.where(known, t, t[known][0])


#: frames.csv columns a run folder may lack (written by an older softhand): read as empty
OPTIONAL_COLUMNS = ("exposure_s",)


def read_frames(path: Path) -> dict[str, Any]:
    """The raw columns of a ``frames.csv`` as arrays, rows sorted by frame and missing frames inserted."""
    _, rows = _read_csv(path, [c for c in frame_columns() if c not in OPTIONAL_COLUMNS])
    if not rows:
        raise AnalysisError(f"{path}: has no frames; nothing to analyse")
    data = _parse_rows(path, rows)
    order, full, pos = _frame_order(path, data["frame"])
    out: dict[str, Any] = {"frame": full}
    for c, values in data.items():
        if c != "frame":
            out[c] = _spread(c, values, order, full.size, pos)
    out["time_s"] = _even_time(path, out["time_s"], full)
    return out


def read_events(path: Path) -> list[Event]:
    if not path.exists():
        return []
    _, rows = _read_csv(path, ["time_s", "kind", "name", "detail"])
    events = []
    for n, row in enumerate(rows, start=2):
        kind = (row["kind"] or "").strip()
        if kind not in EVENT_KINDS:
            raise AnalysisError(f"{path} line {n}: kind {kind!r} is not one of {', '.join(EVENT_KINDS)}")
        t = _float(row["time_s"] or "", f"{path} line {n}, column time_s")
        if math.isnan(t):
            raise AnalysisError(f"{path} line {n}: an event needs a time_s")
        events.append(Event(t, kind, (row["name"] or "").strip(), row["detail"] or ""))
    return events


def read_samples(path: Path) -> dict[str, np.ndarray] | None:
    if not path.exists():
        return None
    required = ["cycle", "time_s", "state"]
    for c in CHANNELS:
        required += [f"{c}_setpoint_kpa", f"{c}_pressure_kpa", f"{c}_output"]
    _, rows = _read_csv(path, required)
    out: dict[str, np.ndarray] = {}
    for c in required:
        if c == "state":
            out[c] = np.asarray([r[c] for r in rows], dtype=object)
        else:
            out[c] = np.asarray(
                [_float(r[c] or "", f"{path} line {n}, column {c}") for n, r in enumerate(rows, start=2)]
            )
    return out


def read_summary(path: Path) -> dict[str, Any]:
    """summary.json through the guarded read ({} when absent); bad bytes, syntax, nesting or a top level
    that is not an object are an :class:`AnalysisError` naming the file."""
    if not path.exists():
        return {}
    try:
        summary = json.loads(read_text(path, "summary.json of a run"))
    except FileProblems as exc:
        raise AnalysisError(str(exc)) from None
    except json.JSONDecodeError as exc:
        raise AnalysisError(f"{path}: not valid JSON ({exc})") from None
    except RecursionError:
        raise AnalysisError(f"{path}: nested too deeply to be a summary of ours") from None
    if not isinstance(summary, dict):
        raise AnalysisError(f"{path}: expected a JSON object at the top level")
    return summary


def read_run(path: str | Path, frames: str | Path | None = None) -> RunData:
    """Read the run folder at ``path`` (frames.csv required; events, samples and summary when present).
    ``frames``: another frames table of the same run to read instead of its frames.csv (``softhand
    identify``'s, with the frames dropped online reconstructed afterwards)."""
    path = Path(path)
    if not path.is_dir():
        raise AnalysisError(f"run folder {path} does not exist or is not a folder")
    cols = read_frames(Path(frames) if frames is not None else path / "frames.csv")
    finger_ok = {f: cols[f"{f}_ok"] for f in FINGERS}

    def masked(f: str, key: str) -> np.ndarray:
        return np.where(finger_ok[f], cols[key], np.nan)

    summary = read_summary(path / "summary.json")
    phi = {f: masked(f, f"{f}_phi_deg") for f in FINGERS}
    phi.update({p: cols[f"{p}_phi_deg"] for p in PALM})
    return RunData(
        path=path,
        frame=cols["frame"],
        time_s=cols["time_s"],
        ok=cols["ok"],
        failure=cols["failure"],
        pressure_kpa={c: cols[f"{c}_pressure_kpa"] for c in CHANNELS},
        setpoint_kpa={c: cols[f"{c}_setpoint_kpa"] for c in CHANNELS},
        theta_deg={f: masked(f, f"{f}_theta_deg") for f in FINGERS},
        phi_deg=phi,
        tips_mm={
            f: np.where(
                finger_ok[f][:, None],
                np.column_stack([cols[f"{f}_tip_{a}_mm"] for a in "xyz"]),
                np.nan,
            )
            for f in FINGERS
        },
        views={f: cols[f"{f}_views"] for f in FINGERS},
        exposure_s=cols["exposure_s"],
        finger_ok=finger_ok,
        events=read_events(path / "events.csv"),
        summary=summary,
        samples=read_samples(path / "samples.csv"),
    )

"""``actuators.toml``: each channel's identified pressure → angle law, its range, fit quality and origin.

:func:`load_actuators` reads the laws (by channel) through the guarded path of :mod:`checked` (size,
encoding, syntax, then every problem of the file at once, each naming file, line and key);
:func:`read_actuators` also gives each channel's :class:`FitStats`, date and run; :func:`write_actuators`
writes a file that reads back to the same laws. The format is described in ``docs/files/actuators.md``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from actuation.errors import ActuationError
from actuation.file_schema import FORMAT, ActuatorsFile, ChannelLaw, cross
from actuation.law import PressureAngleLaw, SaturatingBacklashLaw
from checked import FileProblems, parse_toml, read_text, validate
from kinematics.names import CHANNELS


@dataclass(frozen=True)
class FitStats:
    """How well a law fits its sweep: ``residual_rms_deg`` of measured θ − law (degrees, over both
    branches), ``range_deg`` (lo, hi) the angles the sweep reached, ``samples`` the samples fitted,
    ``camera_delay_s`` the camera's delay from exposure to a frame's arrival found with the fit (s),
    ``outliers`` the frames left out as the reconstruction's gross errors (not in ``samples``)."""

    residual_rms_deg: float
    range_deg: tuple[float, float]
    samples: int = 0
    camera_delay_s: float = 0.0
    outliers: int = 0


@dataclass(frozen=True)
class ChannelRecord:
    """One channel of an actuators.toml: its law, the fit's quality, when (ISO 8601) and from which run."""

    law: SaturatingBacklashLaw
    stats: FitStats
    date: str
    run: str


def read_actuators(path: str | Path) -> dict[str, ChannelRecord]:
    """Every channel of ``path`` (in CHANNELS order). Raises :class:`ActuationError` naming the file and,
    for a bad key, its line."""
    path = Path(path)
    try:
        text = read_text(path, "actuators file (actuators.toml)")
        data = parse_toml(text, str(path))
        model = validate(ActuatorsFile, data, str(path), text, cross=cross)
    except FileNotFoundError:
        raise ActuationError(
            f"{path}: actuators file not found; `softhand identify --out {path}` writes one"
        ) from None
    except OSError as exc:
        raise ActuationError(
            f"{path}: cannot read the actuators file ({exc.strerror}); check the path"
        ) from None
    except FileProblems as exc:
        raise ActuationError(str(exc)) from None
    return {name: _record(name, c) for name, c in model.channels if c is not None}


def load_actuators(path: str | Path) -> dict[str, PressureAngleLaw]:
    """The identified law of each channel in ``path``, by channel name (only the channels it holds)."""
    return {name: rec.law for name, rec in read_actuators(path).items()}


def _record(name: str, c: ChannelLaw) -> ChannelRecord:
    law = SaturatingBacklashLaw(
        channel=name,
        gain_pos_deg=c.gain_pos_deg,
        ref_pos_kpa=c.ref_pos_kpa,
        gain_neg_deg=c.gain_neg_deg,
        ref_neg_kpa=c.ref_neg_kpa,
        half_width_deg=c.hysteresis_deg / 2.0,
        lag_s=c.lag_s,
        range_kpa=(c.range_kpa[0], c.range_kpa[1]),
        curvature=c.curvature,
    )
    stats = FitStats(
        c.residual_rms_deg, (c.range_deg[0], c.range_deg[1]), c.samples, c.camera_delay_s, c.outliers
    )
    return ChannelRecord(law, stats, c.date, c.run)


def write_actuators(
    path: str | Path,
    laws: Mapping[str, PressureAngleLaw],
    *,
    run: str | Mapping[str, str],
    date: str | Mapping[str, str],
    fits: Mapping[str, FitStats],
) -> Path:
    """Write ``laws`` (each a :class:`SaturatingBacklashLaw`) with their ``fits`` to ``path`` (written to a
    temporary file first, then renamed: a reader never sees half a file). ``run`` is the run folder the
    sweep was recorded in, ``date`` ISO 8601: one for every channel, or one per channel. Returns the path."""
    path = Path(path)
    missing = [c for c in laws if c not in fits]
    if missing:
        raise ActuationError(f"write_actuators: no fit statistics for {', '.join(missing)}")
    lines = [
        "# softhand actuators: each channel's identified pressure → angle law (docs/files/actuators.md)",
        f"format = {FORMAT}",
    ]
    for name in CHANNELS:
        if name in laws:
            r = run if isinstance(run, str) else run[name]
            d = date if isinstance(date, str) else date[name]
            lines += ["", *_channel_lines(name, laws[name], fits[name], r, d)]
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
    tmp.replace(path)
    return path


def _string(text: str) -> str:
    """``text`` as a TOML basic string: quote and backslash escaped, control characters (and DEL, which
    TOML refuses raw) as \\uXXXX."""
    body = "".join(
        "\\" + ch if ch in '"\\' else f"\\u{ord(ch):04x}" if ord(ch) < 0x20 or ord(ch) == 0x7F else ch
        for ch in text
    )
    return f'"{body}"'


def _num(x: float) -> str:
    if not math.isfinite(x):
        raise ActuationError(f"write_actuators: a non-finite number ({x}) cannot be written")
    return repr(float(x))


def _channel_lines(name: str, law: PressureAngleLaw, fit: FitStats, run: str, date: str) -> list[str]:
    if not isinstance(law, SaturatingBacklashLaw):
        raise ActuationError(f"write_actuators: {name}: only a SaturatingBacklashLaw can be written")
    return [
        f"[channels.{name}]",
        'model = "saturating-backlash"',
        f"gain_pos_deg = {_num(law.gain_pos_deg)}  # θ at +ref_pos_kpa",
        f"ref_pos_kpa = {_num(law.ref_pos_kpa)}",
        f"gain_neg_deg = {_num(law.gain_neg_deg)}  # |θ| at -ref_neg_kpa",
        f"ref_neg_kpa = {_num(law.ref_neg_kpa)}",
        f"curvature = {_num(law.curvature)}",
        f"hysteresis_deg = {_num(law.hysteresis_deg)}  # full loop width, 2·h",
        f"lag_s = {_num(law.lag_s)}",
        f"range_kpa = [{_num(law.range_kpa[0])}, {_num(law.range_kpa[1])}]",
        f"range_deg = [{_num(fit.range_deg[0])}, {_num(fit.range_deg[1])}]",
        f"residual_rms_deg = {_num(fit.residual_rms_deg)}",
        f"samples = {int(fit.samples)}",
        f"camera_delay_s = {_num(fit.camera_delay_s)}",
        f"outliers = {int(fit.outliers)}",
        f"date = {_string(date)}",
        f"run = {_string(run)}",
    ]

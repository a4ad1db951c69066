"""The identification sweep: per channel a loading and an unloading ramp over its whole range, as a trial.

Each group of channels, one group after the other (the others at 0 kPa):

    0 → top (loading), hold · top → bottom (unloading), hold · bottom → top (loading), hold · top → 0, hold

so both branches are seen over the whole range, each after the play has been taken up by the ramp before
(the first ramp from rest starts inside the play: it is the one loading ramp the fit sees twice). Each
ramp goes in stairs of at most ``STAIR_KPA`` with a short pause on each: there the lag has died out, so
the static loop's width is seen apart from the lag's (on a continuous ramp both open the loop alike). ``top``
and ``bottom`` are ``margin`` of the rig's ``p_max_kpa`` and ``p_min_kpa`` (the controller trips 5 kPa
beyond a limit: the sweep keeps clear of it), the ramps run at most at ``rate_kpa_s`` and at
``slew_fraction`` of the channel's ``max_slew_kpa_s``. A channel whose range has no room below 0
(``p_min_kpa`` above −``MIN_SPAN_KPA``) is swept on its inward side only.

Groups: the fingers F1–F4 go in two pairs, F1 with F3, then F2 with F4; the thumbs F5 and F6 bend toward
them from both sides, so each goes alone; the palm actuators P1–P3 move the fingers' bases and go
together, with the fingers relaxed. The whole hand takes about 61 s on the simulated rig's limits.

Why pairs and not the four together: F1–F4 sit on one palm actuator (P2) and bend in parallel planes, so
when all four bend alike, each tip moves as a bend of P2 would move it. Near one outward angle (about
−22° on the simulated hand's geometry) the four tips then cannot tell P2's angle from the fingers' θ at
all: a tip error of 0.1 mm becomes some 17° of θ (the Gauss–Newton spread of the tips-only mapping;
0.9° with two of the four at rest), and the reconstruction put all four fingers 20° off together,
P2 with them. Bent alike side by side, neighbours also hide each other's outlines in the side views,
and one finger's mismeasured tip drags the palm angle it shares, and so every other finger's θ
(−3° on F2–F4 from one bad F1 tip at 80–90°). Two non-neighbours at a time keep the two others at rest
to pin P2, and a finger at rest between the two moving ones. (Through the camera, per finger, the
reconstructed θ against the simulator's over the fingers' own sweep: RMS 4.6–4.9° with the four
together, 0.4–0.8° in pairs.)
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from actuation.errors import ActuationError
from kinematics.names import CHANNELS

#: The groups swept together, in order (see the module's docstring).
GROUPS: tuple[tuple[str, ...], ...] = (("F1", "F3"), ("F2", "F4"), ("F5",), ("F6",), ("P1", "P2", "P3"))
#: A side of a channel's range narrower than this (kPa) is not swept: too little bending to fit.
MIN_SPAN_KPA = 20.0
#: Each ramp goes in stairs of at most this (kPa), with a pause of STAIR_HOLD_S (s) on each stair.
STAIR_KPA = 50.0
STAIR_HOLD_S = 0.3


@dataclass(frozen=True)
class ChannelLimits:
    """One channel's limits from rig.toml: ``p_min_kpa`` ≤ 0 ≤ ``p_max_kpa``, ``max_slew_kpa_s`` > 0."""

    p_min_kpa: float
    p_max_kpa: float
    max_slew_kpa_s: float


@dataclass(frozen=True)
class Step:
    """One trial step: ``kind`` "ramp" (to ``pressures_kpa`` over ``duration_s``), "hold" or "mark"."""

    kind: str
    duration_s: float = 0.0
    pressures_kpa: Mapping[str, float] | None = None
    name: str = ""


@dataclass(frozen=True)
class Sweep:
    """The sweep's steps, the channels it identifies, each channel's (bottom, top) kPa, its length (s)."""

    steps: tuple[Step, ...]
    channels: tuple[str, ...]
    span_kpa: Mapping[str, tuple[float, float]]

    @property
    def total_s(self) -> float:
        return sum(s.duration_s for s in self.steps)

    def trial_toml(self, name: str = "identification sweep") -> str:
        """The sweep as a trial.toml (docs/files/trial.md) that ``softhand run`` and the runner take."""
        out = [
            "# softhand identify's sweep (actuation/sweep.py): per channel group, loading and unloading",
            "# ramps over each channel's range, a hold at each end. Format: docs/files/trial.md.",
            "",
            "[trial]",
            f"name = {json.dumps(name)}",
            f'notes = "identifies {", ".join(self.channels)}"',
        ]
        for s in self.steps:
            out += ["", "[[steps]]", f'kind = "{s.kind}"']
            if s.kind == "mark":
                out.append(f'name = "{s.name}"')
            else:
                out.append(f"duration_s = {s.duration_s!r}")
            if s.pressures_kpa is not None:
                inner = ", ".join(f"{c} = {v!r}" for c, v in s.pressures_kpa.items())
                out.append(f"pressures_kpa = {{ {inner} }}")
        return "\n".join(out) + "\n"


def plan_sweep(
    limits: Mapping[str, ChannelLimits],
    channels: Iterable[str] = CHANNELS,
    *,
    margin: float = 0.95,
    rate_kpa_s: float = 100.0,
    slew_fraction: float = 0.8,
    hold_s: float = 0.6,
    where: str = "rig.toml",
) -> Sweep:
    """The sweep of ``channels`` within ``limits`` (by channel). Raises :class:`ActuationError` naming the
    channel and its limits when they leave no room for a sweep (nothing has moved then)."""
    wanted = list(dict.fromkeys(channels))
    unknown = [c for c in wanted if c not in CHANNELS]
    if unknown or not wanted:
        raise ActuationError(
            f"identify: unknown channel(s) {', '.join(unknown) or '(none)'}; give some of {', '.join(CHANNELS)}"
        )
    span = {c: _span(c, limits[c], margin, where) for c in wanted}
    steps: list[Step] = []
    for group in GROUPS:
        members = [c for c in group if c in wanted]
        if members:
            steps += _group_steps(members, span, limits, rate_kpa_s, slew_fraction, hold_s)
    ordered = tuple(c for c in CHANNELS if c in wanted)
    return Sweep(tuple(steps), ordered, span)


def _span(name: str, lim: ChannelLimits, margin: float, where: str) -> tuple[float, float]:
    if not lim.p_min_kpa <= 0.0 <= lim.p_max_kpa:
        raise ActuationError(
            f"{where}: channels.{name}: limits [{lim.p_min_kpa:g}, {lim.p_max_kpa:g}] kPa do not contain "
            "0 kPa, where every trial starts; no sweep is possible"
        )
    top = lim.p_max_kpa * margin
    bottom = lim.p_min_kpa * margin
    if top < MIN_SPAN_KPA:
        raise ActuationError(
            f"{where}: channels.{name}: p_max_kpa = {lim.p_max_kpa:g} leaves no room for an identification "
            f"sweep (it needs at least {MIN_SPAN_KPA / margin:.0f} kPa of pressure); raise it or leave {name} "
            "out (--channels)"
        )
    if lim.max_slew_kpa_s <= 0:
        raise ActuationError(f"{where}: channels.{name}: max_slew_kpa_s must be positive for a sweep")
    return (bottom if -bottom >= MIN_SPAN_KPA else 0.0, top)


def _group_steps(
    members: list[str],
    span: Mapping[str, tuple[float, float]],
    limits: Mapping[str, ChannelLimits],
    rate: float,
    slew_fraction: float,
    hold_s: float,
) -> list[Step]:
    # one duration per ramp for the whole group: the slowest member's (each within its own slew)
    def ramp(targets: dict[str, float], start: dict[str, float]) -> Step:
        need = max(
            abs(targets[c] - start[c]) / min(rate, slew_fraction * limits[c].max_slew_kpa_s) for c in members
        )
        return Step("ramp", round(max(need, 0.1), 3), targets)

    zero = {c: 0.0 for c in members}
    top = {c: span[c][1] for c in members}
    bottom = {c: span[c][0] for c in members}
    out = [Step("mark", name="identify-" + "-".join(members))]
    for a, b in ((zero, top), (top, bottom), (bottom, top), (top, zero)):
        # the ramp in stairs of at most STAIR_KPA, a short pause on each: there the lag has died out and
        # the angle shows the static branch, on the way up and on the way down at the same pressures
        n = max(1, math.ceil(max(abs(b[c] - a[c]) for c in members) / STAIR_KPA))
        level = a
        for k in range(1, n + 1):
            goal = b if k == n else {c: a[c] + (b[c] - a[c]) * k / n for c in members}
            out += [ramp(goal, level), Step("hold", hold_s if k == n else STAIR_HOLD_S)]
            level = goal
    return out

"""trial.toml: a grasp trial as pure data (metadata, control settings, steps), checked before anything moves.

The format (``examples/trials/`` holds complete files)::

    [trial]
    name = "bidirectional grasp"        # required; operator, object, notes optional
    rate_hz = 100                        # optional control-loop rate

    [control]                            # optional: how outputs follow setpoints
    mode = "pass-through"                # or "pid" (every channel)
    [control.pid]                        # gains of the PID channels
    kp = 0.4
    ki = 3.0
    [control.channels.F1]                # per-channel override of mode and gains
    mode = "pid"

    [[steps]]
    kind = "mark"                        # a named stage: grasp, bidirectional, release, ...
    name = "grasp"
    [[steps]]
    kind = "set"                         # channels to pressures, at once (slew-limited) or over ramp_s
    pressures_kpa = { F1 = 110, F2 = 110 }
    ramp_s = 1.5
    [[steps]]
    kind = "ramp"                        # the same with a required duration_s
    [[steps]]
    kind = "angle"                       # fingers to bending angles θ (degrees), under closed-loop control
    angles_deg = { F2 = 40 }             # F1..F6; at once or over ramp_s (or duration_s, as in a ramp)
    ramp_s = 1.0
    [[steps]]
    kind = "hold"                        # keep the setpoints (and the angle targets) for duration_s
    duration_s = 2.0
    [[steps]]
    kind = "wait"                        # until a condition holds, at most timeout_s
    until = "F1_pressure_kpa >= 100"     # {C}_pressure_kpa, {F}_theta_deg, {F}_phi_deg, {P}_phi_deg
    timeout_s = 3.0
    on_timeout = "fault"                 # or "continue"
    [[steps]]
    kind = "repeat"                      # its own [[steps.steps]], count times
    count = 3

A finger stays under angle control (:mod:`controller.angle`: feed-forward from the inverse of its
pressure → angle law, a slow outer loop on the reconstructed θ) from its angle step until a ``set`` or
``ramp`` names its channel again, which hands it back to pressure control from the pressure it holds.

This module holds the data types only; :mod:`controller.trial_file` reads and checks a file into them
(every error names the file, the line and the step: ``trial.toml:14: step 3 (ramp): ...``) and compiles
the program once. Validation against a rig (:meth:`Trial.validate`) checks pressures against each
channel's limits and ramps against its slew limit, so a trial that would trip is refused before a valve
moves, and every angle against each finger's reachable range (the kinematic θ range and the angles its
law reaches within the channel's pressure limits).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from controller.errors import TrialError
from kinematics.names import CHANNELS, FINGERS, PALM


def condition_signals() -> tuple[str, ...]:
    """Signals a wait step may test: measured pressures and reconstructed angles."""
    out = [f"{c}_pressure_kpa" for c in CHANNELS]
    out += [f"{f}_theta_deg" for f in FINGERS] + [f"{f}_phi_deg" for f in FINGERS]
    out += [f"{p}_phi_deg" for p in PALM]
    return tuple(out)


@dataclass(frozen=True)
class Condition:
    """``signal op value``, e.g. ``F1_pressure_kpa >= 100`` (kPa) or ``F3_theta_deg <= -20`` (degrees)."""

    signal: str
    op: str
    value: float

    def holds(self, x: float) -> bool:
        if not math.isfinite(x):
            return False
        return {">=": x >= self.value, "<=": x <= self.value, ">": x > self.value, "<": x < self.value}[
            self.op
        ]

    def __str__(self) -> str:
        return f"{self.signal} {self.op} {self.value:g}"


@dataclass(frozen=True)
class Step:
    """One step. ``label`` numbers it as the file does ("3", or "4.2" inside a repeat); ``line`` is its
    header's line in the file; ``key_lines`` the line of each of its keys (for later errors)."""

    kind: str
    label: str
    line: int | None
    pressures_kpa: dict[str, float] = field(default_factory=dict)
    angles_deg: dict[str, float] = field(default_factory=dict)
    duration_s: float = 0.0
    condition: Condition | None = None
    timeout_s: float = 0.0
    on_timeout: str = "fault"
    name: str = ""
    count: int = 1
    steps: tuple[Step, ...] = ()
    description: str = ""
    key_lines: dict[str, int] = field(default_factory=dict)

    def describe(self) -> str:
        if self.description:
            return self.description
        p = ", ".join(f"{c} {v:g}" for c, v in self.pressures_kpa.items())
        if self.kind == "set":
            return f"set {p} kPa" + (f" over {self.duration_s:g} s" if self.duration_s else "")
        if self.kind == "ramp":
            return f"ramp {p} kPa over {self.duration_s:g} s"
        if self.kind == "angle":
            a = ", ".join(f"{f} {v:g}°" for f, v in self.angles_deg.items())
            return f"angle {a}" + (f" over {self.duration_s:g} s" if self.duration_s else "")
        if self.kind == "hold":
            return f"hold {self.duration_s:g} s"
        if self.kind == "wait":
            return f"wait until {self.condition} (at most {self.timeout_s:g} s, then {self.on_timeout})"
        if self.kind == "mark":
            return f"mark {self.name}"
        return f"repeat {self.count}× ({len(self.steps)} steps)"


@dataclass(frozen=True)
class ChannelControl:
    """How one channel's output follows its setpoint: pass-through, or a PID on the measured pressure."""

    mode: str = "pass-through"
    kp: float = 0.5
    ki: float = 2.0
    kd: float = 0.0
    output_min_kpa: float | None = None
    output_max_kpa: float | None = None


@dataclass(frozen=True)
class Action:
    """One entry of the compiled program (:mod:`controller.program`): ``kind`` as the step's;
    ``duration_s`` the ramp or hold time (0 for an instant set or a mark); ``iteration`` the repeat
    counters (0-based) it runs in."""

    index: int
    kind: str
    step: Step
    duration_s: float
    iteration: tuple[int, ...] = ()

    def describe(self) -> str:
        text = self.step.describe()
        if self.iteration:
            text += " [" + ".".join(str(i + 1) for i in self.iteration) + "]"
        return text


@dataclass(frozen=True)
class Trial:
    """A checked trial: ``name`` and metadata, ``steps``, per-channel ``control`` (CHANNELS order) and
    ``program``, the steps compiled once into the actions the runner executes (repeats unrolled)."""

    path: Path
    name: str
    steps: tuple[Step, ...]
    operator: str = ""
    object: str = ""
    notes: str = ""
    rate_hz: float | None = None
    control: tuple[ChannelControl, ...] = tuple(ChannelControl() for _ in CHANNELS)
    text: str = ""
    program: tuple[Action, ...] = ()

    def metadata(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "operator": self.operator,
            "object": self.object,
            "notes": self.notes,
            "path": str(self.path),
            "steps": len(self.steps),
            "rate_hz": self.rate_hz,
            "control": {c: ctl.mode for c, ctl in zip(CHANNELS, self.control, strict=True)},
        }

    def walk(self) -> list[Step]:
        """Every step, repeats' children included once (for checks, not execution)."""
        out: list[Step] = []

        def visit(steps: tuple[Step, ...]) -> None:
            for s in steps:
                out.append(s)
                visit(s.steps)

        visit(self.steps)
        return out

    def check_waits(self, online: bool) -> Trial:
        """Without online reconstruction (``online`` False) a wait on an angle could never be met: refuse it."""
        if online:
            return self
        for step in self.walk():
            if step.condition is not None and not step.condition.signal.endswith("_pressure_kpa"):
                raise TrialError(
                    f"waits on {step.condition.signal}, a reconstructed angle, but this run has no online "
                    "reconstruction (no camera, or --no-vision); wait on a pressure or run with vision",
                    str(self.path),
                    step.key_lines.get("until", step.line),
                    f"{step.label} ({step.kind})",
                )
        return self

    def validate(self, rig: Any, laws: Mapping[str, Any] | None = None) -> Trial:
        """Check every pressure against ``rig`` (a :class:`hal.RigConfig`) limits, every ramp against its
        slew limit and every angle against the finger's reachable range (:func:`reachable_deg` with
        ``laws``, by channel; None: the nominal laws); raises :class:`TrialError` naming the line and
        step. Returns ``self``."""
        path = str(self.path)
        if not self.program:
            # the slew check walks the compiled program: a trial without one cannot be checked
            raise TrialError("this trial has no compiled program; read it with controller.parse_trial", path)
        limits = {c.name: c for c in rig.channels}
        for step in self.walk():
            for name, kpa in step.pressures_kpa.items():
                ch = limits[name]
                line = step.key_lines.get(
                    f"pressures_kpa.{name}", step.key_lines.get("pressures_kpa", step.line)
                )
                if not ch.p_min_kpa <= kpa <= ch.p_max_kpa:
                    raise TrialError(
                        f"pressures_kpa.{name} = {kpa:g} kPa is outside the rig's limits "
                        f"[{ch.p_min_kpa:g}, {ch.p_max_kpa:g}] kPa ({rig.path} channels.{name}); "
                        "lower it or change the rig file",
                        path,
                        line,
                        f"{step.label} ({step.kind})",
                    )
        self._check_angles(rig, laws)
        # ramp rates need the setpoints before each ramp: walk the program as the runner will
        current = {c: 0.0 for c in CHANNELS}
        for action in self.program:
            if action.kind in ("set", "ramp") and action.duration_s > 0:
                for name, kpa in action.step.pressures_kpa.items():
                    if not math.isfinite(current[name]):
                        continue  # it held an angle: the pressure it starts from is known only then
                    rate = abs(kpa - current[name]) / action.duration_s
                    slew = limits[name].max_slew_kpa_s
                    if rate > slew * (1 + 1e-9):
                        need = abs(kpa - current[name]) / slew
                        raise TrialError(
                            f"{name} ramps {current[name]:g} → {kpa:g} kPa in {action.duration_s:g} s "
                            f"({rate:g} kPa/s), faster than its slew limit {slew:g} kPa/s "
                            f"({rig.path} channels.{name}); make it at least {need:.3g} s",
                            path,
                            action.step.key_lines.get("duration_s", action.step.line),
                            f"{action.step.label} ({action.step.kind})",
                        )
            for name, kpa in action.step.pressures_kpa.items():
                current[name] = kpa
            for name in action.step.angles_deg:
                current[name] = math.nan
        return self

    def _check_angles(self, rig: Any, laws: Mapping[str, Any] | None) -> None:
        steps = [s for s in self.walk() if s.angles_deg]
        if not steps:
            return
        for step in steps:
            for name, deg in step.angles_deg.items():
                lo, hi, why = reachable_deg(name, rig, laws)
                if not lo <= deg <= hi:
                    line = step.key_lines.get(
                        f"angles_deg.{name}", step.key_lines.get("angles_deg", step.line)
                    )
                    raise TrialError(
                        f"angles_deg.{name} = {deg:g}° is outside {name}'s reachable range "
                        f"[{lo:.1f}, {hi:.1f}]° ({why}); choose an angle inside it",
                        str(self.path),
                        line,
                        f"{step.label} ({step.kind})",
                    )


def reachable_deg(finger: str, rig: Any, laws: Mapping[str, Any] | None = None) -> tuple[float, float, str]:
    """The angles (degrees) ``finger`` can be held at on ``rig``: the kinematic θ range intersected with
    what its law (``laws[finger]``, default :func:`actuation.nominal_laws`) reaches within the channel's
    pressure limits, on the branch that reaches least (the unloading branch at p_min, the loading one at
    p_max), so a target inside is reachable from either side. Also the reason in words, for errors."""
    from actuation import Branch, nominal_laws
    from kinematics.geometry import HandGeometry

    geometry = HandGeometry()
    g_lo, g_hi = geometry.fingers[FINGERS.index(finger)].theta_range_deg
    law = (laws or nominal_laws(geometry))[finger]
    ch = rig.channel(finger)
    l_lo = law.theta_deg(ch.p_min_kpa, Branch.UNLOADING)
    l_hi = law.theta_deg(ch.p_max_kpa, Branch.LOADING)
    why = (
        f"θ range [{g_lo:g}, {g_hi:g}]° of the hand's geometry; its pressure → angle law reaches"
        f" [{l_lo:.1f}, {l_hi:.1f}]° within [{ch.p_min_kpa:g}, {ch.p_max_kpa:g}] kPa "
        f"({rig.path} channels.{finger})"
    )
    return max(g_lo, l_lo), min(g_hi, l_hi), why

"""Reading a trial.toml: the guarded read, the checks of :mod:`controller.trial_schema`, and the
:class:`~controller.trial.Trial` built from them with its program compiled once.

Every problem of the file is reported at once, each as ``FILE:LINE: step LABEL (KIND): key: problem``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from checked import FileProblems, Problem, key_lines, parse_toml, read_text, validate
from checked.lines import Path as KeyPath
from controller.errors import TrialError
from controller.program import unroll
from controller.trial import ChannelControl, Condition, Step, Trial
from controller.trial_schema import CONDITION, STEP_KINDS, ChannelGains, Control, Gains, TrialFile
from kinematics.names import CHANNELS


def load_trial(path: str | Path, rig: Any = None, laws: Any = None) -> Trial:
    """Read and check a trial.toml; with ``rig`` (a :class:`hal.RigConfig`) also against its limits and
    the fingers' reachable angles (``laws`` by channel; None: the nominal laws)."""
    path = Path(path)
    try:
        text = read_text(path, "trial (trial.toml)")
    except OSError as exc:
        raise TrialError(f"cannot read the trial file ({exc.strerror}); check the path", str(path)) from None
    except FileProblems as exc:
        raise _error(exc.problems, {}) from None
    return parse_trial(text, path, rig, laws)


def parse_trial(text: str, path: str | Path = "<trial.toml>", rig: Any = None, laws: Any = None) -> Trial:
    """Check the text of a trial.toml (``path`` names it in errors); with ``rig`` also against its
    limits. Raises :class:`TrialError` listing every problem, the first one's line and step on it."""
    path = Path(path)
    data: dict[str, Any] = {}
    try:
        data = parse_toml(text, str(path))
        model = validate(TrialFile, data, str(path), text, tag_noun="step kind")
    except FileProblems as exc:
        raise _error(exc.problems, data) from None
    trial = _Builder(path, text).trial(model)
    if rig is not None:
        trial.validate(rig, laws)
    return trial


def _step_of(at: KeyPath, data: dict[str, Any]) -> tuple[str | None, KeyPath]:
    """The step an error path points into, as errors name it ("4.2 (hold)"; the label alone when its kind
    is the problem), and the rest of the path."""
    labels: list[str] = []
    node: Any = data
    k = 0
    while k + 1 < len(at) and at[k] == "steps" and isinstance(at[k + 1], int):
        labels.append(str(at[k + 1] + 1))
        children = node.get("steps") if isinstance(node, dict) else None
        node = children[at[k + 1]] if isinstance(children, list) and at[k + 1] < len(children) else None
        k += 2
    if not labels:
        return None, at
    label, rest = ".".join(labels), at[k:]
    kind = node.get("kind") if isinstance(node, dict) else None
    if rest == ("kind",) or kind not in STEP_KINDS:
        return label, rest
    return f"{label} ({kind})", rest


def _error(problems: list[Problem], data: dict[str, Any]) -> TrialError:
    """One :class:`TrialError` for every problem: the first one's path, line and step on it, its text
    every problem on one line (the CLI prints it as one)."""
    errors = []
    for p in problems:
        step, rest = _step_of(p.at, data)
        key = ".".join(str(r) for r in rest)
        # a message that names its key itself ("duration_s = -3 s is negative") is not prefixed again
        text = f"{key}: {p.message}" if key and not p.message.startswith(f"{key} = ") else p.message
        errors.append(TrialError(text, p.file, p.line, step))
    first = errors[0]
    if len(errors) > 1:
        first.args = ("; ".join(str(e) for e in errors),)
    return first


class _Builder:
    """The :class:`Trial` of a valid :class:`TrialFile`, each step with the lines of its keys."""

    def __init__(self, path: Path, text: str) -> None:
        self.path = path
        self.text = text
        self.lines = key_lines(text)

    def trial(self, model: TrialFile) -> Trial:
        meta = model.trial
        steps = tuple(self.step(s, ("steps", i)) for i, s in enumerate(model.steps))
        return Trial(
            path=self.path,
            name=meta.name,
            steps=steps,
            operator=meta.operator,
            object=meta.object,
            notes=meta.notes,
            rate_hz=meta.rate_hz,
            control=_control(model.control),
            text=self.text,
            program=unroll(steps, self.path),
        )

    def key_lines(self, at: KeyPath) -> dict[str, int]:
        n = len(at)
        return {
            ".".join(str(p) for p in path[n:]): line
            for path, line in self.lines.items()
            if len(path) > n and path[:n] == at and all(isinstance(p, str) for p in path[n:])
        }

    def step(self, s: Any, at: KeyPath) -> Step:
        label = ".".join(str(p + 1) for p in at[1::2])
        line = self.lines.get(at)
        keys = self.key_lines(at)
        common: dict[str, Any] = {"kind": s.kind, "label": label, "line": line, "description": s.description}
        if s.kind in ("set", "ramp"):
            pressures = {c: float(v) for c, v in s.pressures_kpa if v is not None}
            if s.kind == "set":
                if "ramp_s" in s.model_fields_set:
                    keys["duration_s"] = keys.get("ramp_s", line or 0)
                return Step(pressures_kpa=pressures, duration_s=s.ramp_s, key_lines=keys, **common)
            return Step(pressures_kpa=pressures, duration_s=s.duration_s, key_lines=keys, **common)
        if s.kind == "angle":
            angles = {f: float(v) for f, v in s.angles_deg if v is not None}
            for key in ("ramp_s", "duration_s"):
                if key in s.model_fields_set:
                    keys["duration_s"] = keys.get(key, line or 0)
            return Step(angles_deg=angles, duration_s=s.seconds, key_lines=keys, **common)
        if s.kind == "hold":
            return Step(duration_s=s.duration_s, key_lines=keys, **common)
        if s.kind == "wait":
            m = CONDITION.match(s.until)
            condition = Condition(m.group(1), m.group(2), float(m.group(3)))  # type: ignore[union-attr]
            return Step(
                condition=condition, timeout_s=s.timeout_s, on_timeout=s.on_timeout, key_lines=keys, **common
            )
        if s.kind == "mark":
            return Step(name=s.name, key_lines=keys, **common)
        children = tuple(self.step(c, (*at, "steps", i)) for i, c in enumerate(s.steps))
        return Step(count=s.count, steps=children, key_lines=keys, **common)


def _gains(g: Gains, base: ChannelControl, mode: str) -> ChannelControl:
    def pick(name: str) -> Any:
        v = getattr(g, name)
        return getattr(base, name) if v is None else v

    return ChannelControl(mode, *(pick(k) for k in ("kp", "ki", "kd", "output_min_kpa", "output_max_kpa")))


def _control(c: Control) -> tuple[ChannelControl, ...]:
    """Per-channel control in CHANNELS order: [control.pid] over the defaults, each channel's own over it."""
    base = _gains(c.pid, ChannelControl(), c.mode)
    out = []
    for name in CHANNELS:
        own: ChannelGains | None = getattr(c.channels, name)
        out.append(base if own is None else _gains(own, base, own.mode or base.mode))
    return tuple(out)

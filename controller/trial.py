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
    kind = "hold"                        # keep the setpoints for duration_s
    duration_s = 2.0
    [[steps]]
    kind = "wait"                        # until a condition holds, at most timeout_s
    until = "F1_pressure_kpa >= 100"     # {C}_pressure_kpa, {F}_theta_deg, {F}_phi_deg, {P}_phi_deg
    timeout_s = 3.0
    on_timeout = "fault"                 # or "continue"
    [[steps]]
    kind = "repeat"                      # its own [[steps.steps]], count times
    count = 3

Every error names the file, the line and the step (``trial.toml:14: step 3 (ramp): ...``). Validation
against a rig (:meth:`Trial.validate`) checks pressures against each channel's limits and ramps against
its slew limit, so a trial that would trip is refused before a valve moves.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from controller.errors import TrialError
from kinematics.names import CHANNELS, FINGERS, PALM

STEP_KINDS: tuple[str, ...] = ("set", "ramp", "hold", "wait", "mark", "repeat")
CONTROL_MODES: tuple[str, ...] = ("pass-through", "pid")
_STEP_KEYS: dict[str, set[str]] = {
    "set": {"pressures_kpa", "ramp_s"},
    "ramp": {"pressures_kpa", "duration_s"},
    "hold": {"duration_s"},
    "wait": {"until", "timeout_s", "on_timeout"},
    "mark": {"name"},
    "repeat": {"count", "steps"},
}
_COMMON_KEYS = {"kind", "description"}
_PID_KEYS = {"kp", "ki", "kd", "output_min_kpa", "output_max_kpa"}
MAX_REPEAT = 10_000
MAX_DURATION_S = 24 * 3600.0
_CONDITION = re.compile(r"^\s*([A-Za-z0-9_]+)\s*(>=|<=|>|<)\s*([-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)\s*$")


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
class Trial:
    """A checked trial: ``name`` and metadata, ``steps``, per-channel ``control`` (CHANNELS order)."""

    path: Path
    name: str
    steps: tuple[Step, ...]
    operator: str = ""
    object: str = ""
    notes: str = ""
    rate_hz: float | None = None
    control: tuple[ChannelControl, ...] = tuple(ChannelControl() for _ in CHANNELS)
    text: str = ""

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

    def validate(self, rig: Any) -> Trial:
        """Check every pressure against ``rig`` (a :class:`hal.RigConfig`) limits and every ramp against its
        slew limit; raises :class:`TrialError` naming the line and step. Returns ``self``."""
        path = str(self.path)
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
        # ramp rates need the setpoints before each ramp: walk the program as the runner will
        from controller.program import compile_program

        current = {c: 0.0 for c in CHANNELS}
        for action in compile_program(self):
            if action.kind in ("set", "ramp") and action.duration_s > 0:
                for name, kpa in action.step.pressures_kpa.items():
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
        return self


# --------------------------------------------------------------------------------------------------
# Loading


def load_trial(path: str | Path, rig: Any = None) -> Trial:
    """Read and check a trial.toml; with ``rig`` (a :class:`hal.RigConfig`) also against its limits."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise TrialError(f"cannot read the trial file ({exc.strerror}); check the path", str(path)) from None
    except UnicodeDecodeError as exc:
        raise TrialError(f"not UTF-8 text ({exc.reason} at byte {exc.start})", str(path)) from None
    return parse_trial(text, path, rig)


def parse_trial(text: str, path: str | Path = "<trial.toml>", rig: Any = None) -> Trial:
    path = Path(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        # Python 3.11's TOMLDecodeError carries the position only in its text
        m = re.search(r"\(at line (\d+), column \d+\)", str(exc))
        line = int(m.group(1)) if m else None
        msg = str(exc)
        raise TrialError(f"not valid TOML: {msg}", str(path), line) from None
    trial = _Parser(path, text, data).trial()
    if rig is not None:
        trial.validate(rig)
    return trial


_HEADER = re.compile(r"^\s*\[\[\s*([A-Za-z0-9_.\s]+?)\s*\]\]")
_TABLE = re.compile(r"^\s*\[\s*([A-Za-z0-9_.\s\"]+?)\s*\]")
_KEY = re.compile(r"^\s*([A-Za-z0-9_\"-]+)\s*=")


class _Lines:
    """Where things are in the file: the header line of each ``[[steps]]`` (by label "3", "4.2") and the
    lines of the keys inside each block. tomllib gives no positions, so this scans the text."""

    def __init__(self, text: str) -> None:
        self.step_line: dict[str, int] = {}
        self.step_keys: dict[str, dict[str, int]] = {}
        self.table_keys: dict[str, dict[str, int]] = {}
        counters: list[int] = []
        current: str | None = None
        table = ""
        for n, raw in enumerate(text.splitlines(), start=1):
            line = raw.split("#", 1)[0] if '"' not in raw else raw
            m = _HEADER.match(line)
            if m:
                parts = [p.strip() for p in m.group(1).split(".")]
                depth = len(parts)
                if all(p == "steps" for p in parts):
                    del counters[depth:]
                    while len(counters) < depth:
                        counters.append(0)
                    counters[depth - 1] += 1
                    current = ".".join(str(c) for c in counters[:depth])
                    self.step_line[current] = n
                    self.step_keys[current] = {}
                    table = ""
                else:
                    current = None
                continue
            m = _TABLE.match(line)
            if m and not line.lstrip().startswith("[["):
                name = m.group(1).replace('"', "").replace(" ", "")
                if current is not None:
                    table = name.split(".")[-1]  # e.g. [steps.pressures_kpa]
                else:
                    table = name
                    self.table_keys.setdefault(table, {})
                continue
            m = _KEY.match(line)
            if m:
                key = m.group(1).strip('"')
                if current is not None:
                    full = f"{table}.{key}" if table else key
                    self.step_keys[current].setdefault(full, n)
                    # inline tables: pressures_kpa = { F1 = 10, ... } → each channel on this line
                    if "{" in line:
                        for inner in re.findall(r"([A-Za-z0-9_]+)\s*=", line.split("{", 1)[1]):
                            self.step_keys[current].setdefault(f"{key}.{inner}", n)
                else:
                    self.table_keys.setdefault(table, {}).setdefault(key, n)


class _Parser:
    def __init__(self, path: Path, text: str, data: dict[str, Any]) -> None:
        self.path = path
        self.text = text
        self.data = data
        self.lines = _Lines(text)

    def fail(self, message: str, line: int | None = None, step: str | None = None) -> TrialError:
        return TrialError(message, str(self.path), line, step)

    def top_line(self, table: str, key: str | None = None) -> int | None:
        keys = self.lines.table_keys.get(table, {})
        if key is not None and key in keys:
            return keys[key]
        for n, raw in enumerate(self.text.splitlines(), start=1):
            if re.match(rf"^\s*\[\s*{re.escape(table)}\s*\]", raw):
                return n
        return None

    # -- sections ------------------------------------------------------------------------------------
    def trial(self) -> Trial:
        for key in self.data:
            if key not in ("trial", "control", "steps"):
                raise self.fail(
                    f"unknown top-level key {key!r} (expected [trial], [control] and [[steps]])",
                    self.top_line(key) or self.top_line("", key),
                )
        meta = self.data.get("trial")
        if not isinstance(meta, dict):
            raise self.fail('missing [trial] table with at least name = "..."', 1 if meta is None else None)
        for key in meta:
            if key not in ("name", "operator", "object", "notes", "rate_hz"):
                raise self.fail(
                    f"[trial] {key}: unknown key (expected name, operator, object, notes, rate_hz)",
                    self.top_line("trial", key),
                )
        name = meta.get("name")
        if not isinstance(name, str) or not name.strip():
            raise self.fail("[trial] name must be a non-empty string", self.top_line("trial", "name"))
        texts = {}
        for key in ("operator", "object", "notes"):
            value = meta.get(key, "")
            if not isinstance(value, str):
                raise self.fail(f"[trial] {key} must be a string, got {value!r}", self.top_line("trial", key))
            texts[key] = value
        rate = meta.get("rate_hz")
        if rate is not None:
            rate = self.number(rate, "[trial] rate_hz", self.top_line("trial", "rate_hz"))
            if not 1.0 <= rate <= 2000.0:
                raise self.fail(
                    f"[trial] rate_hz = {rate:g} is outside 1..2000 Hz", self.top_line("trial", "rate_hz")
                )
        control = self.control()
        steps = self.data.get("steps")
        if steps is None:
            raise self.fail("no [[steps]]: a trial needs at least one step", None)
        if not isinstance(steps, list) or not all(isinstance(s, dict) for s in steps):
            raise self.fail("steps must be an array of tables ([[steps]])", self.top_line("", "steps"))
        if not steps:
            raise self.fail("no [[steps]]: a trial needs at least one step", None)
        parsed = tuple(self.step(s, str(i + 1)) for i, s in enumerate(steps))
        return Trial(
            path=self.path,
            name=name.strip(),
            steps=parsed,
            operator=texts["operator"],
            object=texts["object"],
            notes=texts["notes"],
            rate_hz=rate,
            control=control,
            text=self.text,
        )

    def number(self, value: Any, what: str, line: int | None, step: str | None = None) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise self.fail(f"{what} must be a finite number, got {value!r}", line, step)
        return float(value)

    def control(self) -> tuple[ChannelControl, ...]:
        c = self.data.get("control", {})
        if not isinstance(c, dict):
            raise self.fail("[control] must be a table", self.top_line("", "control"))
        for key in c:
            if key not in ("mode", "pid", "channels"):
                raise self.fail(
                    f"[control] {key}: unknown key (expected mode, pid, channels)",
                    self.top_line("control", key),
                )
        mode = c.get("mode", "pass-through")
        if mode not in CONTROL_MODES:
            raise self.fail(
                f"[control] mode {mode!r} is not one of {', '.join(CONTROL_MODES)}",
                self.top_line("control", "mode"),
            )
        base = self.gains(c.get("pid", {}), "control.pid", ChannelControl(mode=mode))
        per = c.get("channels", {})
        if not isinstance(per, dict):
            raise self.fail(
                "[control.channels] must be a table of channels", self.top_line("control", "channels")
            )
        out = []
        for name in per:
            if name not in CHANNELS:
                raise self.fail(
                    f"[control.channels.{name}]: unknown channel (channels are {', '.join(CHANNELS)})",
                    self.top_line(f"control.channels.{name}"),
                )
        for name in CHANNELS:
            own = per.get(name, {})
            if not isinstance(own, dict):
                raise self.fail(
                    f"[control.channels.{name}] must be a table", self.top_line("control.channels")
                )
            ch_mode = own.get("mode", base.mode)
            if ch_mode not in CONTROL_MODES:
                raise self.fail(
                    f"[control.channels.{name}] mode {ch_mode!r} is not one of {', '.join(CONTROL_MODES)}",
                    self.top_line(f"control.channels.{name}", "mode"),
                )
            rest = {k: v for k, v in own.items() if k != "mode"}
            out.append(
                self.gains(
                    rest,
                    f"control.channels.{name}",
                    ChannelControl(
                        ch_mode, base.kp, base.ki, base.kd, base.output_min_kpa, base.output_max_kpa
                    ),
                )
            )
        return tuple(out)

    def gains(self, table: Any, where: str, base: ChannelControl) -> ChannelControl:
        if not isinstance(table, dict):
            raise self.fail(f"[{where}] must be a table", self.top_line(where))
        values: dict[str, float | None] = {}
        for key, value in table.items():
            if key not in _PID_KEYS:
                raise self.fail(
                    f"[{where}] {key}: unknown key (expected {', '.join(sorted(_PID_KEYS))}, mode)",
                    self.top_line(where, key),
                )
            values[key] = self.number(value, f"[{where}] {key}", self.top_line(where, key))
            if key in ("kp", "ki", "kd") and values[key] < 0:
                raise self.fail(f"[{where}] {key} must not be negative", self.top_line(where, key))
        return ChannelControl(
            base.mode,
            values.get("kp", base.kp),
            values.get("ki", base.ki),
            values.get("kd", base.kd),
            values.get("output_min_kpa", base.output_min_kpa),
            values.get("output_max_kpa", base.output_max_kpa),
        )

    # -- steps ----------------------------------------------------------------------------------------
    def step(self, s: dict[str, Any], label: str) -> Step:
        line = self.lines.step_line.get(label)
        keys = self.lines.step_keys.get(label, {})

        def where_line(key: str) -> int | None:
            return keys.get(key, line)

        kind = s.get("kind")
        tag = f"{label}"
        if kind is None:
            raise self.fail(f"missing kind (one of {', '.join(STEP_KINDS)})", line, tag)
        if not isinstance(kind, str) or kind not in STEP_KINDS:
            raise self.fail(
                f"unknown step kind {kind!r} (expected one of {', '.join(STEP_KINDS)})",
                where_line("kind"),
                tag,
            )
        tag = f"{label} ({kind})"
        allowed = _STEP_KEYS[kind] | _COMMON_KEYS
        for key in s:
            if key not in allowed:
                raise self.fail(
                    f"unknown key {key!r} for a {kind} step (expected {', '.join(sorted(allowed - {'kind'}))})",
                    where_line(key),
                    tag,
                )
        description = s.get("description", "")
        if not isinstance(description, str):
            raise self.fail("description must be a string", where_line("description"), tag)

        def duration(key: str, required: bool) -> float:
            if key not in s:
                if required:
                    raise self.fail(f"missing {key} (seconds)", line, tag)
                return 0.0
            v = self.number(s[key], key, where_line(key), tag)
            if v < 0:
                raise self.fail(f"{key} = {v:g} s is negative; durations are >= 0", where_line(key), tag)
            if v > MAX_DURATION_S:
                raise self.fail(
                    f"{key} = {v:g} s is longer than a day; is the unit right?", where_line(key), tag
                )
            return v

        common = {
            "kind": kind,
            "label": label,
            "line": line,
            "description": description,
            "key_lines": dict(keys),
        }
        if kind in ("set", "ramp"):
            if "pressures_kpa" not in s:
                raise self.fail("missing pressures_kpa = { F1 = ..., ... } (kPa)", line, tag)
            table = s["pressures_kpa"]
            if not isinstance(table, dict) or not table:
                raise self.fail(
                    "pressures_kpa must be a non-empty table of channel = kPa",
                    where_line("pressures_kpa"),
                    tag,
                )
            pressures = {}
            for name, value in table.items():
                key_line = keys.get(f"pressures_kpa.{name}", where_line("pressures_kpa"))
                if name not in CHANNELS:
                    raise self.fail(
                        f"pressures_kpa.{name}: unknown channel (channels are {', '.join(CHANNELS)})",
                        key_line,
                        tag,
                    )
                pressures[name] = self.number(value, f"pressures_kpa.{name}", key_line, tag)
            dur = duration("ramp_s" if kind == "set" else "duration_s", required=kind == "ramp")
            if kind == "set" and "ramp_s" in s:
                keys = {**keys, "duration_s": keys.get("ramp_s", line or 0)}
                common["key_lines"] = keys
            return Step(pressures_kpa=pressures, duration_s=dur, **common)
        if kind == "hold":
            return Step(duration_s=duration("duration_s", required=True), **common)
        if kind == "wait":
            until = s.get("until")
            if not isinstance(until, str):
                raise self.fail(
                    'missing until = "SIGNAL OP VALUE" (e.g. "F1_pressure_kpa >= 100")',
                    where_line("until"),
                    tag,
                )
            m = _CONDITION.match(until)
            if not m:
                raise self.fail(
                    f'until = {until!r} is not "SIGNAL OP VALUE" with OP one of >=, <=, >, <',
                    where_line("until"),
                    tag,
                )
            signal, op, value = m.group(1), m.group(2), float(m.group(3))
            if signal not in condition_signals():
                raise self.fail(
                    f"until: unknown signal {signal!r} (use {{C}}_pressure_kpa, {{F}}_theta_deg, "
                    "{F}_phi_deg or {P}_phi_deg)",
                    where_line("until"),
                    tag,
                )
            timeout = duration("timeout_s", required=True)
            if timeout <= 0:
                raise self.fail(
                    "timeout_s must be positive: a wait needs a bound", where_line("timeout_s"), tag
                )
            on_timeout = s.get("on_timeout", "fault")
            if on_timeout not in ("fault", "continue"):
                raise self.fail(
                    f"on_timeout {on_timeout!r} is not 'fault' or 'continue'", where_line("on_timeout"), tag
                )
            return Step(
                condition=Condition(signal, op, value), timeout_s=timeout, on_timeout=on_timeout, **common
            )
        if kind == "mark":
            name = s.get("name")
            if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", name or ""):
                raise self.fail(
                    f"name must be a stage name of letters, digits, _ . - (got {name!r})",
                    where_line("name"),
                    tag,
                )
            return Step(name=name, **common)
        # repeat
        count = s.get("count")
        if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= MAX_REPEAT:
            raise self.fail(
                f"count must be an integer 1..{MAX_REPEAT}, got {count!r}", where_line("count"), tag
            )
        children = s.get("steps")
        if not isinstance(children, list) or not children or not all(isinstance(c, dict) for c in children):
            raise self.fail("a repeat needs its own [[steps.steps]] (at least one)", line, tag)
        parsed = tuple(self.step(c, f"{label}.{i + 1}") for i, c in enumerate(children))
        return Step(count=count, steps=parsed, **common)

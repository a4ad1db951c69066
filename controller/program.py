"""A trial flattened into the actions the runner executes one after the other (repeats unrolled).

Each :class:`Action` keeps the :class:`~controller.trial.Step` it came from (its label and line) and its
``iteration`` inside repeats, so events and errors can name it. The runner's step boundary is the end of
an action: that is where a pause takes effect.
"""

from __future__ import annotations

from dataclasses import dataclass

from controller.trial import Step, Trial

#: Upper bound on the unrolled program, so a repeat of repeats cannot exhaust memory.
MAX_ACTIONS = 200_000


@dataclass(frozen=True)
class Action:
    """``kind`` as the step's; ``duration_s`` the ramp or hold time (0 for an instant set or a mark)."""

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


def compile_program(trial: Trial) -> list[Action]:
    """The actions of ``trial`` in execution order."""
    from controller.errors import TrialError

    out: list[Action] = []

    def emit(steps: tuple[Step, ...], iteration: tuple[int, ...]) -> None:
        for step in steps:
            if step.kind == "repeat":
                for k in range(step.count):
                    emit(step.steps, (*iteration, k))
                continue
            if len(out) >= MAX_ACTIONS:
                raise TrialError(
                    f"the trial unrolls to more than {MAX_ACTIONS} steps; lower the repeat counts",
                    str(trial.path),
                    step.line,
                    f"{step.label} ({step.kind})",
                )
            out.append(Action(len(out), step.kind, step, step.duration_s, iteration))

    emit(trial.steps, ())
    return out

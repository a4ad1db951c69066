"""A trial flattened into the actions the runner executes one after the other (repeats unrolled).

Each :class:`Action` keeps the :class:`~controller.trial.Step` it came from (its label and line) and its
``iteration`` inside repeats, so events and errors can name it. The runner's step boundary is the end of
an action: that is where a pause takes effect.
"""

from __future__ import annotations

from pathlib import Path

from controller.errors import TrialError
from controller.trial import Action, Step, Trial

__all__ = ["MAX_ACTIONS", "Action", "compile_program", "unroll"]

#: Upper bound on the unrolled program, so a repeat of repeats cannot exhaust memory.
MAX_ACTIONS = 200_000


def compile_program(trial: Trial) -> list[Action]:
    """The actions of ``trial`` in execution order: the program the parser compiled once (a trial read by
    :func:`controller.trial_file.parse_trial` carries it), or compiled now for a trial built by hand."""
    return list(trial.program) if trial.program else list(unroll(trial.steps, trial.path))


def unroll(steps: tuple[Step, ...], path: str | Path) -> tuple[Action, ...]:
    """``steps`` flattened into actions, repeats unrolled; refuses a program over :data:`MAX_ACTIONS`."""
    out: list[Action] = []
    # an explicit stack, not recursion: (steps, next index, iteration counters)
    stack: list[tuple[tuple[Step, ...], int, tuple[int, ...]]] = [(steps, 0, ())]
    while stack:
        seq, i, iteration = stack.pop()
        if i >= len(seq):
            continue
        step = seq[i]
        stack.append((seq, i + 1, iteration))
        if step.kind == "repeat":
            stack.extend((step.steps, 0, (*iteration, k)) for k in reversed(range(step.count)))
            continue
        if len(out) >= MAX_ACTIONS:
            raise TrialError(
                f"the trial unrolls to more than {MAX_ACTIONS} steps; lower the repeat counts",
                str(path),
                step.line,
                f"{step.label} ({step.kind})",
            )
        out.append(Action(len(out), step.kind, step, step.duration_s, iteration))
    return tuple(out)

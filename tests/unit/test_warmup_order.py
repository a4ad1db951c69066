"""The warm-up's task list: a task that waits for another names one that is queued before it."""

from __future__ import annotations

from softhand.commands.warmup import TASKS


def test_every_task_waited_for_exists_and_comes_first() -> None:
    names = [t.name for t in TASKS]
    assert len(set(names)) == len(names)
    for i, task in enumerate(TASKS):
        if task.after is not None:
            assert task.after in names[:i], task

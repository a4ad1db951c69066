"""``softhand warm-up``: compile the per-frame pipeline's loops and build the workspace database, once.

The reconstruction's pixel loops and the mapping's residual are compiled with numba and cached beside the
source; the workspace database is cached in the softhand cache. Both are made on first use, which on a
fresh install would fall inside the first trial and cost it frames. ``make`` runs this right after the
install, so a trial never compiles; run it by hand after changing the kernels or the hand geometry.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from dataclasses import dataclass

from kinematics import HandModel
from kinematics import kernels as kinematics_kernels
from sim import raycast
from softhand.progress import step_progress
from vision import kernels as vision_kernels
from vision.learned import refine, sides
from vision.store import load_workspace


@dataclass(frozen=True)
class Task:
    """One thing to make ready: ``run`` returns what it did in a few words."""

    name: str
    run: Callable[[], str]


def _kernels(module) -> Callable[[], str]:
    def run() -> str:
        before = _cache_counts(module)
        module.warm_up()
        after = _cache_counts(module)
        compiled = after[1] - before[1]
        return f"{compiled} compiled" if compiled else "loaded from the cache"

    return run


def _cache_counts(module) -> tuple[int, int]:
    """(cache hits, cache misses) summed over the module's compiled functions (numba dispatchers)."""
    hits = misses = 0
    for value in vars(module).values():
        stats = getattr(value, "stats", None)
        if stats is not None and hasattr(stats, "cache_hits"):
            hits += sum(stats.cache_hits.values())
            misses += sum(stats.cache_misses.values())
    return hits, misses


def _workspace() -> str:
    _, path, built = load_workspace(HandModel())
    return f"built {path}" if built else f"up to date ({path})"


TASKS: tuple[Task, ...] = (
    Task("kinematics kernels", _kernels(kinematics_kernels)),
    Task("vision kernels", _kernels(vision_kernels)),
    Task("learned tip refinement", _kernels(refine)),
    Task("learned thumb sides", _kernels(sides)),
    Task("simulated camera", _kernels(raycast)),
    Task("workspace database", _workspace),
)


def register(subparsers: argparse._SubParsersAction) -> None:
    text = "compile the reconstruction's loops and build the workspace database now, not in a trial"
    parser = subparsers.add_parser(
        "warm-up",
        help=text,
        description=text + ". `make` runs it after installing; run it again after changing the kernels.",
        epilog="example: softhand warm-up",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of progress")
    parser.set_defaults(func=_run)


def warm_up(on_done: Callable[[Task, str, float], None] | None = None) -> dict[str, dict[str, object]]:
    """Run every task; returns per task what it did and its seconds."""
    report: dict[str, dict[str, object]] = {}
    for task in TASKS:
        start = time.perf_counter()
        what = task.run()
        seconds = time.perf_counter() - start
        report[task.name] = {"result": what, "seconds": round(seconds, 3)}
        if on_done:
            on_done(task, what, seconds)
    return report


def _run(args: argparse.Namespace) -> int:
    if args.json:
        print(json.dumps(warm_up(), indent=2))
        return 0
    # a bar on a terminal only; each task's line is printed either way
    with step_progress() as progress:
        bar = progress.add_task(TASKS[0].name, total=len(TASKS))

        def done(task: Task, what: str, seconds: float) -> None:
            progress.console.print(f"  {task.name}: {what} ({seconds:.1f} s)")
            following = TASKS.index(task) + 1
            progress.update(
                bar,
                advance=1,
                description=TASKS[following].name if following < len(TASKS) else "done",
            )

        warm_up(done)
    return 0

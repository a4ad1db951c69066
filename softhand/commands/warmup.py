"""``softhand warm-up``: compile the per-frame pipeline's loops and build the workspace database, once.

The reconstruction's pixel loops and the mapping's residual are compiled with numba and cached beside the
source; the workspace database is cached in the softhand cache. Both are made on first use, which on a
fresh install would fall inside the first trial and cost it frames. ``make`` runs this right after the
install, so a trial never compiles; run it by hand after changing the kernels or the hand geometry.
"""

from __future__ import annotations

import argparse
import importlib
import json
import multiprocessing
import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass

from softhand.progress import step_progress


@dataclass(frozen=True)
class Task:
    """One thing to make ready: ``run`` returns what it did in a few words."""

    name: str
    run: Callable[[], str]
    after: str | None = None  # the task whose compiled loops this one calls: started once that one is done


def _kernels(module_name: str) -> Callable[[], str]:
    """The task compiling ``module_name``'s loops; it imports the module only when it runs (in its worker)."""

    def run() -> str:
        # a kernel with its signature given compiles (or loads) when its module is imported: counted from
        # zero when this task is the first to import it
        fresh = module_name not in sys.modules
        module = importlib.import_module(module_name)
        before = (0, 0) if fresh else _cache_counts(module)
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
    from kinematics import HandModel
    from vision.store import load_workspace

    _, path, built = load_workspace(HandModel())
    return f"built {path}" if built else f"up to date ({path})"


# in the order the two workers take them: the vision kernels (about half of all the compiling) on one, the
# others on the other, so that both finish together; the workspace database after the kinematics kernels.
# The learned refinement calls vision kernels (the disc fit, the edge sampler): started beside them it
# compiled those a second time (~6 s), so it waits for them and loads them from the cache
TASKS: tuple[Task, ...] = (
    Task("vision kernels", _kernels("vision.kernels")),
    Task("transmit kernels", _kernels("vision.refit_kernels"), after="vision kernels"),
    Task("kinematics kernels", _kernels("kinematics.kernels")),
    Task("simulated camera", _kernels("sim.raycast")),
    Task("learned thumb sides", _kernels("vision.learned.sides")),
    Task("actuator laws", _kernels("actuation.kernels")),
    Task("workspace database", _workspace),
    Task("learned tip refinement", _kernels("vision.learned.refine"), after="vision kernels"),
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


def _run_task(index: int) -> tuple[str, float]:
    """Run ``TASKS[index]`` (in a worker process); returns what it did and its seconds."""
    start = time.perf_counter()
    what = TASKS[index].run()
    return what, time.perf_counter() - start


def warm_up(
    on_done: Callable[[Task, str, float], None] | None = None, workers: int | None = None
) -> dict[str, dict[str, object]]:
    """Run every task, on up to ``workers`` processes (default: one per core, at most two); returns per task
    what it did and its seconds, in the order of :data:`TASKS`.

    numba compiles on one core and caches each module's loops in files of their own, so the modules compile
    side by side (the vision kernels take as long as all the others). The workspace database comes late in
    the queue, after the kinematics kernels it uses have been compiled and cached; a task with ``after`` is
    queued when that task is done.
    """
    workers = workers or min(2, os.cpu_count() or 1)
    results: dict[int, tuple[str, float]] = {}
    # spawn, not fork: the caller may run threads (the progress bar), which a forked child would inherit
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        futures = {pool.submit(_run_task, i): i for i, t in enumerate(TASKS) if t.after is None}
        while futures:
            future = next(as_completed(futures))
            index = futures.pop(future)
            results[index] = future.result()
            for i, t in enumerate(TASKS):
                if t.after == TASKS[index].name:
                    futures[pool.submit(_run_task, i)] = i
            if on_done:
                on_done(TASKS[index], *results[index])
    return {
        TASKS[i].name: {"result": results[i][0], "seconds": round(results[i][1], 3)} for i in sorted(results)
    }


def _run(args: argparse.Namespace) -> int:
    if args.json:
        print(json.dumps(warm_up(), indent=2))
        return 0
    # a bar on a terminal only; each task's line is printed either way
    with step_progress() as progress:
        bar = progress.add_task("compiling", total=len(TASKS))

        def done(task: Task, what: str, seconds: float) -> None:
            progress.console.print(f"  {task.name}: {what} ({seconds:.1f} s)")
            finished = progress.tasks[0].completed + 1
            progress.update(bar, advance=1, description="done" if finished == len(TASKS) else "compiling")

        warm_up(done)
    return 0

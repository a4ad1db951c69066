"""Running a batch: the unfinished chunks serially (in this process) or on a ``dask.distributed`` cluster, then
the merge in frame order, a progress display and the manifest.

On Dask: a ``LocalCluster`` of ``workers`` processes with one thread each (the reconstruction is one core's
work; processes keep the interpreters apart) on loopback, or the cluster at ``scheduler``. Each chunk is one
task; a worker that dies is replaced by its nanny and its chunk run again by Dask (up to 3 times). Chunks write
their own files, so the inputs and the output must be on a file system every worker sees (a lab cluster's
shared storage); the client only plans, shows progress and merges.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from batch.chunks import finished, item_dir, merge_recordings, merge_rows, plan
from batch.errors import BatchError
from batch.inputs import BatchInput
from batch.manifest import fingerprint, read_manifest, write_manifest
from batch.work import ChunkResult, ChunkTask, run_chunk


@dataclass
class BatchOptions:
    """How to run: ``workers`` (0 = serially in this process), ``scheduler`` (an existing cluster's
    address), frames per chunk, the detector (None: the calibration's), every n-th image in the recording
    (0 none), a recording at all, the frame rate for sources without times, and ``fresh`` (start over)."""

    out: Path
    workers: int = 2
    scheduler: str | None = None
    chunk_frames: int = 100
    detector: str | None = None
    image_every: int = 0
    rrd: bool = True
    fps: float = 30.0
    fresh: bool = False


@dataclass
class BatchReport:
    """What a batch did, per input and in all."""

    frames: int = 0
    reconstructed: int = 0
    unreadable: int = 0
    chunks: int = 0
    chunks_reused: int = 0
    seconds: float = 0.0
    workers_seen: set[int] = field(default_factory=set)
    state_loads: int = 0
    outputs: dict[str, dict[str, Any]] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "frames": self.frames,
            "reconstructed": self.reconstructed,
            "unreadable": self.unreadable,
            "chunks": self.chunks,
            "chunks_reused": self.chunks_reused,
            "seconds": round(self.seconds, 3),
            "worker_processes": len(self.workers_seen),
            "state_loads": self.state_loads,
            "outputs": self.outputs,
        }


def check_output(out: Path, fresh: bool) -> None:
    """Refuse an output folder holding a reconstruction that no batch manifest describes (an older
    ``softhand reconstruct``'s, or one written by hand) unless ``fresh``: it is never written over silently."""
    if fresh or read_manifest(out) is not None:
        return
    there = [n for n in ("frames.csv", "trial.rrd") if (out / n).exists()]
    if there:
        raise BatchError(
            f"{out}: already holds {' and '.join(there)}; give another --out, or --force to write over it"
        )


def _check_resumable(out: Path, fp: dict[str, Any], fresh: bool, tasks: list[ChunkTask]) -> None:
    check_output(out, fresh)
    old = read_manifest(out)
    if fresh:
        for t in tasks:
            for p in (t.rows_path, t.rows_path.with_suffix(".json"), t.rrd_path):
                if p is not None and p.exists():
                    p.unlink()
        return
    if old is not None and old.get("fingerprint") != fp:
        raise BatchError(
            f"{out}: holds a batch of other inputs or settings (manifest.json differs); use --fresh to start "
            "over or another --out"
        )


def _execute(todo: list[ChunkTask], opts: BatchOptions, done: Callable[[ChunkResult], None]) -> None:
    if not todo:
        return
    if opts.scheduler is None and (opts.workers == 0 or len(todo) == 1):
        # one chunk to do goes in this process: a local cluster's start-up (a few seconds) would only be added
        for task in todo:
            done(run_chunk(task))
        return
    # imported here: only a parallel batch needs Dask (1.5 s to import), serial runs and every other command not
    import dask
    from distributed import Client, LocalCluster, as_completed

    if opts.scheduler is not None:
        client = Client(opts.scheduler, timeout=30)
        cluster = None
    else:
        # Our own cluster's workers differ from Dask's defaults in two ways (a cluster given with --scheduler
        # keeps its own configuration; docs/reconstruct.md says how to set the same there):
        # - without a dashboard nothing reads the statistical profiler, which samples every thread every
        #   10 ms: off (5-15 % of a worker's CPU on short batches);
        # - the nanny sets MALLOC_TRIM_THRESHOLD_ in each worker's environment, and setting it turns off
        #   glibc's moving mmap threshold: every image-sized array (a frame is 3.7 MB) is then mmapped and
        #   unmapped again, each page faulted in zeroed. Unset (None), a worker needs 27 % less CPU a frame
        #   (sys time 3.7 → 0.5 s over 300 frames). A chunk frees its frames as it goes: memory stays flat.
        spawn_env = {"MALLOC_TRIM_THRESHOLD_": None}
        quiet = {
            "distributed.worker.profile.enabled": False,
            "distributed.nanny.pre-spawn-environ": spawn_env,
        }
        with dask.config.set(quiet):
            cluster = LocalCluster(
                n_workers=min(opts.workers, len(todo)),  # a worker without a chunk would only start up
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",  # loopback: nothing of ours listens on the network unless told
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
        client = Client(cluster)
    try:
        futures = client.map(
            run_chunk, todo, key=[f"chunk-{t.item.key}-{t.start:08d}" for t in todo], pure=False, retries=2
        )
        for future in as_completed(futures):
            done(future.result())
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_batch(
    inputs: list[BatchInput],
    opts: BatchOptions,
    progress: Callable[[int, int, int], None] | None = None,
) -> BatchReport:
    """Reconstruct every input into ``opts.out``; ``progress(frames_done, chunks_done, chunks_total)`` after
    each chunk. Returns the report; the manifest says the same."""
    out = opts.out
    out.mkdir(parents=True, exist_ok=True)
    tasks = plan(
        inputs,
        out,
        opts.chunk_frames,
        detector=opts.detector,
        image_every=opts.image_every,
        fps=opts.fps,
        rrd=opts.rrd,
    )
    fp = fingerprint(inputs, opts.detector, opts.chunk_frames)
    _check_resumable(out, fp, opts.fresh, tasks)
    report = BatchReport(chunks=len(tasks))
    todo = [t for t in tasks if not finished(t)]
    report.chunks_reused = len(tasks) - len(todo)
    write_manifest(out, fp, "running", {"chunks": len(tasks), "chunks_reused": report.chunks_reused})
    t0 = time.perf_counter()
    state = {"frames": sum(t.stop - t.start for t in tasks if finished(t)), "chunks": report.chunks_reused}
    if progress is not None:
        progress(state["frames"], state["chunks"], len(tasks))

    def done(result: ChunkResult) -> None:
        report.workers_seen.add(result.pid)
        report.state_loads += int(result.loaded)
        state["frames"] += result.frames
        state["chunks"] += 1
        if progress is not None:
            progress(state["frames"], state["chunks"], len(tasks))

    _execute(todo, opts, done)
    report.seconds = time.perf_counter() - t0
    _merge(inputs, tasks, out, report)
    write_manifest(out, fp, "complete", {"report": report.as_dict()})
    return report


def _merge(inputs: list[BatchInput], tasks: list[ChunkTask], out: Path, report: BatchReport) -> None:
    single = len(inputs) == 1
    for item in inputs:
        mine = [t for t in tasks if t.item.key == item.key]
        folder = item_dir(out, item, single)
        folder.mkdir(parents=True, exist_ok=True)
        frames_csv = folder / "frames.csv"
        n = merge_rows(mine, frames_csv)
        ok, bad, first = _count(mine)
        rrd = folder / "trial.rrd"
        has_rrd = merge_recordings(mine, rrd)
        report.frames += n
        report.reconstructed += ok
        report.unreadable += bad
        report.outputs[item.key] = {
            "input": str(item.path),
            "kind": item.kind,
            "frames": n,
            "reconstructed": ok,
            "unreadable": bad,
            "first_unreadable": None
            if first is None
            else (item.files[first] if item.files else f"frame {first}"),
            "frames_csv": str(frames_csv),
            "recording": str(rrd) if has_rrd else None,
        }


def _count(tasks: list[ChunkTask]) -> tuple[int, int, int | None]:
    """(reconstructed, unreadable, position of the first unreadable) of an input's chunks, from each
    chunk's counts file."""
    ok = bad = 0
    first = None
    for t in sorted(tasks, key=lambda t: t.start):
        counts = json.loads(t.rows_path.with_suffix(".json").read_text(encoding="utf-8"))
        ok += counts["reconstructed"]
        bad += counts["unreadable"]
        if first is None:
            first = counts.get("first_unreadable")
    return ok, bad, first


__all__ = ["BatchOptions", "BatchReport", "run_batch"]

"""Batch re-processing throughput: 1000 stored frames reconstructed by one and by two local Dask workers.

Prints the speed-up of two workers over one (target ≥ 1.8 on a 2-core machine), frames per second per worker,
each end to end (cluster start-up included) and between the first and the last chunk (the steady state), and
Dask's overhead per task (a round trip of a task that does nothing, on the running cluster).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from batch.engine import BatchOptions, run_batch
from batch.inputs import resolve_inputs
from sim.raw_run import write_raw_run

FRAMES = 1000
CHUNK = 50
TARGET = 1.8
ROUNDS = 2


def _noop(x: int) -> int:
    return x


def _overhead_ms(workers: int, n: int = 200) -> float:
    """Per-task round trip of ``n`` no-op tasks on a LocalCluster of ``workers``, ms."""
    import logging

    from distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            host="127.0.0.1",
            dashboard_address=None,
            silence_logs=logging.ERROR,
        ) as cluster,
        Client(cluster) as client,
    ):
        client.gather(client.map(_noop, range(20), pure=False))  # warm
        t = time.perf_counter()
        client.gather(client.map(_noop, range(n), pure=False))
        return (time.perf_counter() - t) / n * 1e3


def _one(run: Path, out: Path, workers: int) -> tuple[float, float]:
    """(end-to-end s, steady frames/s) of one batch. The steady state starts when every
    worker has finished its first chunk (its start-up paid) and ends with the last chunk: the chunks
    finished between those two times are its work. (Counting from the very first chunk would credit ``w``
    workers with chunks they ran before it: 5 % too fast for two workers and 20 chunks.)"""
    stamps: list[float] = []
    inputs = resolve_inputs([run], None)
    opts = BatchOptions(out, workers=workers, chunk_frames=CHUNK, rrd=False, fresh=True)
    t = time.perf_counter()
    report = run_batch(inputs, opts, lambda frames, chunks, total: stamps.append(time.perf_counter()))
    wall = time.perf_counter() - t
    assert report.frames == FRAMES, report.as_dict()
    done = stamps[1:]  # the first call is before any chunk
    return wall, (len(done) - workers) * CHUNK / (done[-1] - done[workers - 1])


def run() -> list[str]:
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp)
        t = time.perf_counter()
        write_raw_run(base / "run", FRAMES, seed=11)
        render_s = time.perf_counter() - t
        # alternated, the best of ROUNDS each (as timeit's minimum): the machine is a VM whose two cores
        # are sometimes slowed from outside for tens of seconds, which a single pass of each mistakes
        # for a worse or better speed-up (1.5-2.3× seen within one morning)
        runs: dict[int, list[tuple[float, float]]] = {1: [], 2: []}
        for _ in range(ROUNDS):
            runs[1].append(_one(base / "run", base / "one", 1))
            runs[2].append(_one(base / "run", base / "two", 2))
        w1, w2 = (min(wall for wall, _ in runs[w]) for w in (1, 2))
        steady1, steady2 = (max(rate for _, rate in runs[w]) for w in (1, 2))
        same = (base / "one" / "frames.csv").read_bytes() == (base / "two" / "frames.csv").read_bytes()
        overhead = _overhead_ms(2)
    e2e = w1 / w2
    steady = steady2 / steady1
    return [
        f"{FRAMES} frames rendered and stored in {render_s:.1f} s; chunks of {CHUNK}; best of {ROUNDS} alternated runs",
        f"1 worker: {w1:.1f} s end to end ({FRAMES / w1:.1f} frames/s), steady {steady1:.1f} frames/s",
        f"2 workers: {w2:.1f} s end to end ({FRAMES / w2:.1f} frames/s, {FRAMES / w2 / 2:.1f} per worker), "
        f"steady {steady2:.1f} frames/s ({steady2 / 2:.1f} per worker)",
        f"speed-up of 2 workers: {e2e:.2f}× end to end, {steady:.2f}× steady "
        f"(target ≥ {TARGET}: ratio {steady / TARGET:.2f}) {'ok' if steady >= TARGET else 'BELOW TARGET'}",
        f"frames.csv of 1 and 2 workers byte-identical: {same}",
        f"Dask overhead per task (no-op round trip, 2 workers): {overhead:.2f} ms "
        f"= {overhead / (CHUNK * 1e3 / steady1) * 100:.3f} % of a {CHUNK}-frame chunk",
    ]


if __name__ == "__main__":
    print("\n".join(run()))

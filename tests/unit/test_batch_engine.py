"""How a batch's chunks are run: a single chunk in this process, never a cluster started for it."""

from __future__ import annotations

import os
from pathlib import Path

import distributed
import pytest

from batch import engine
from batch.engine import BatchOptions
from batch.inputs import BatchInput
from batch.work import ChunkResult, ChunkTask


def _task(tmp_path: Path, start: int) -> ChunkTask:
    item = BatchInput("run", tmp_path, "images", 8, None)
    return ChunkTask(item, start, start + 4, tmp_path / f"{start}.csv", None, "rid")


def _result(task: ChunkTask) -> ChunkResult:
    return ChunkResult(task.item.key, task.start, 4, 4, 0, os.getpid(), False, 0.0)


def test_one_chunk_to_do_runs_here_without_a_cluster(tmp_path: Path, monkeypatch) -> None:
    def no_cluster(*args, **kwargs):
        raise AssertionError("a LocalCluster was started for one chunk")

    monkeypatch.setattr(distributed, "LocalCluster", no_cluster)
    monkeypatch.setattr(engine, "run_chunk", _result)
    done: list[ChunkResult] = []
    engine._execute([_task(tmp_path, 0)], BatchOptions(tmp_path, workers=2), done.append)
    assert [r.pid for r in done] == [os.getpid()]


def test_a_local_cluster_has_no_more_workers_than_chunks(tmp_path: Path, monkeypatch) -> None:
    asked: dict[str, int] = {}

    class Stop(Exception):
        pass

    def cluster(*args, n_workers: int, **kwargs):
        asked["workers"] = n_workers
        raise Stop

    monkeypatch.setattr(distributed, "LocalCluster", cluster)
    with pytest.raises(Stop):
        engine._execute([_task(tmp_path, 0), _task(tmp_path, 4)], BatchOptions(tmp_path, workers=8), print)
    assert asked == {"workers": 2}

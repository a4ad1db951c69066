"""softhand export's Parquet twins of a run folder's tables: the same rows and columns, typed."""

from __future__ import annotations

import csv

import numpy as np
import pyarrow.parquet as pq
import pytest

from analysis.errors import AnalysisError
from analysis.tables import write_parquet
from sim.synthetic_run import write_synthetic_run


def test_the_tables_come_back_typed_with_every_row(tmp_path):
    run = write_synthetic_run(tmp_path / "run", duration_s=3.0, fps=10.0, rrd=False)
    files = write_parquet(run, tmp_path / "out")
    assert [f.name for f in files] == ["samples.parquet", "frames.parquet", "events.parquet"]
    for name in ("samples", "frames", "events"):
        with (run / f"{name}.csv").open(newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
        table = pq.read_table(tmp_path / "out" / f"{name}.parquet")
        assert table.column_names == list(rows[0]) and table.num_rows == len(rows), name
    frames = pq.read_table(tmp_path / "out" / "frames.parquet").to_pydict()
    with (run / "frames.csv").open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    theta = [float(r["F1_theta_deg"]) if r["F1_theta_deg"] else None for r in rows]
    assert frames["F1_theta_deg"] == theta  # an empty cell is a null, a value the same float
    assert frames["frame"] == [int(r["frame"]) for r in rows]
    assert frames["failure"] == [r["failure"] for r in rows]
    schema = pq.read_schema(tmp_path / "out" / "frames.parquet")
    assert str(schema.field("ok").type) == "int8" and str(schema.field("F1_views").type) == "int8"
    assert str(schema.field("source").type) == "string"
    assert np.isfinite([v for v in frames["F1_tip_x_mm"] if v is not None]).all()


def test_a_folder_without_frames_is_refused(tmp_path):
    with pytest.raises(AnalysisError, match=r"no frames\.csv"):
        write_parquet(tmp_path)

"""A run folder's tables as Parquet beside the CSV files (pyarrow): typed columns, for the large tables.

``samples.csv`` grows by 100 rows a second; a Parquet file of it loads with its types (pandas, polars,
DuckDB, R's arrow), compressed and without parsing text. The CSV files stay the record: the
Parquet files are made from them, column for column, with the same names and units (docs/run-folder.md);
an empty cell is a null.
"""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from analysis.errors import AnalysisError

#: The run folder's tables that have a Parquet twin.
TABLES = ("samples", "frames", "events")
#: Columns of text; the others are numbers.
TEXT = {"state", "failure", "source", "kind", "name", "detail"}


def column_type(name: str) -> pa.DataType:
    """The Parquet type of a run-folder column: text, an integer count or flag, else a float."""
    if name in TEXT:
        return pa.string()
    if name in ("cycle", "frame"):
        return pa.int64()
    if name == "ok" or name.endswith(("_ok", "_views")):
        return pa.int8()
    return pa.float64()


def read_table(path: Path) -> pa.Table:
    """One CSV table of a run folder, typed by :func:`column_type` (empty cell → null)."""
    try:
        with path.open(encoding="utf-8") as fh:
            header = fh.readline().strip().split(",")
    except FileNotFoundError:
        raise AnalysisError(f"{path} does not exist; is this a softhand run folder?") from None
    convert = pacsv.ConvertOptions(
        column_types={c: column_type(c) for c in header},
        strings_can_be_null=False,
        quoted_strings_can_be_null=False,
    )
    try:
        return pacsv.read_csv(path, convert_options=convert)
    except pa.ArrowInvalid as exc:
        raise AnalysisError(f"{path}: not a run-folder table ({exc}); see docs/run-folder.md") from None


def write_parquet(run_dir: Path, out: Path | None = None) -> list[Path]:
    """``samples.parquet``, ``frames.parquet`` and ``events.parquet`` from the run folder's CSV files
    (those present; frames.csv required) into ``out`` (default: the run folder). Returns the files."""
    out = out or run_dir
    out.mkdir(parents=True, exist_ok=True)
    if not (run_dir / "frames.csv").exists():
        raise AnalysisError(f"{run_dir}: no frames.csv here; give a run folder written by `softhand run`")
    written = []
    for name in TABLES:
        src = run_dir / f"{name}.csv"
        if src.exists():
            dst = out / f"{name}.parquet"
            pq.write_table(read_table(src), dst)
            written.append(dst)
    return written

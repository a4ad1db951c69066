"""``softhand export RUN``: the run folder's tables as Parquet beside its CSV files."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "export",
        help="write a run folder's tables as Parquet (samples, frames, events) beside the CSV files",
        description=(
            "Write RUN/samples.parquet, RUN/frames.parquet and RUN/events.parquet from the CSV files: the "
            "same columns (docs/run-folder.md), typed, empty cells as nulls, compressed, read without "
            "parsing by pandas, polars, DuckDB or R's arrow. The CSV files stay as they are."
        ),
    )
    p.add_argument("run", type=Path, metavar="RUN", help="a run folder (or softhand reconstruct's --out)")
    p.add_argument("--out", type=Path, metavar="DIR", help="where the .parquet files go (default: RUN)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from analysis.tables import write_parquet  # lazy: pyarrow only for this command

    for path in write_parquet(args.run, args.out):
        print(path)
    return 0

"""Speed measurements, run with ``make bench`` (``python -m benchmarks [NAME ...]``).

Each ``bench_*.py`` module defines ``run() -> list[str]``: it does its measuring and returns its result
lines (ratios and rates, with the target they are judged against). The runner prints every module's
lines together at the end, so the figures are easy to find after the progress output.
"""

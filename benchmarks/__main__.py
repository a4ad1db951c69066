"""Run the benchmarks: ``python -m benchmarks`` runs all, ``python -m benchmarks kinematics`` one."""

from __future__ import annotations

import importlib
import pkgutil
import sys
import time

import benchmarks


def main(argv: list[str]) -> int:
    names = sorted(m.name for m in pkgutil.iter_modules(benchmarks.__path__) if m.name.startswith("bench_"))
    wanted = [f"bench_{a.removeprefix('bench_')}" for a in argv]
    unknown = [w for w in wanted if w not in names]
    if unknown:
        print(f"unknown benchmark(s) {', '.join(unknown)}; have {', '.join(names)}", file=sys.stderr)
        return 2
    results: list[tuple[str, list[str], float]] = []
    for name in wanted or names:
        print(f"== {name}", flush=True)
        start = time.perf_counter()
        lines = importlib.import_module(f"benchmarks.{name}").run()
        results.append((name, lines, time.perf_counter() - start))
    print("\n==================== results ====================")
    for name, lines, seconds in results:
        print(f"[{name}] ({seconds:.1f} s)")
        for line in lines:
            print(f"  {line}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

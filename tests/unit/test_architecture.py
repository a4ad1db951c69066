"""The house rules of the import graph: every arrow points down, and no two of our files import each other.

The allowed order lives here and nowhere else (README's layout table describes it in words). Imports inside
functions count as much as those at the top: a lazy import is still a dependency.
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

ROOT = Path(__file__).resolve().parents[2]

# package -> the packages of ours it may import. Lower layers first; a package never imports one above it.
ALLOWED: dict[str, set[str]] = {
    "kinematics": set(),
    # the guarded read and checks of every file a user gives: no I/O in kinematics, so a package of its own
    "checked": set(),
    "hal": {"checked", "kinematics"},
    # the actuators' pressure → angle laws, their fit and actuators.toml (identification, angle control)
    "actuation": {"checked", "kinematics"},
    "vision": {"checked", "kinematics"},
    "analysis": {"checked", "actuation", "kinematics"},
    # batch re-processing: sources (hal), the reconstruction (vision), on Dask; nothing of the controller
    "batch": {"checked", "hal", "vision", "kinematics"},
    "controller": {"checked", "actuation", "hal", "vision", "analysis", "kinematics"},
    # the simulated rig: hal's codecs and vision's camera model, and nothing of the product above them
    "sim": {"checked", "hal", "vision", "kinematics"},
    "tui": {"checked", "actuation", "controller", "hal", "vision", "analysis", "kinematics"},
    "evaluation": {"checked", "actuation", "sim", "controller", "hal", "vision", "analysis", "kinematics"},
    "training": {"checked", "evaluation", "sim", "vision", "kinematics"},
    "softhand": {
        "actuation",
        "batch",
        "checked",
        "tui",
        "evaluation",
        "training",
        "controller",
        "sim",
        "hal",
        "vision",
        "analysis",
        "kinematics",
    },
    "benchmarks": {
        "actuation",
        "batch",
        "checked",
        "softhand",
        "tui",
        "evaluation",
        "controller",
        "sim",
        "hal",
        "vision",
        "analysis",
        "kinematics",
    },
}

# where a test may import the simulated rig from: nothing below the CLI but these
SIM_USERS = {"sim", "evaluation", "training", "softhand", "benchmarks"}


def _modules() -> dict[str, Path]:
    """Every module of ours by dotted name (``hal.modbus``, ``vision.learned``), tests excluded."""
    found: dict[str, Path] = {}
    for package in ALLOWED:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


def _imports(path: Path, modules: dict[str, Path]) -> list[tuple[str, int]]:
    """The modules of ours that ``path`` imports, anywhere in the file, with the line of each import."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out: list[tuple[str, int]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            # `from pkg import name` imports the submodule pkg.name where there is one
            targets = [f"{node.module}.{a.name}" for a in node.names if f"{node.module}.{a.name}" in modules]
            targets = targets or [node.module]
        else:
            continue
        for target in targets:
            while target and target not in modules:
                target = target.rpartition(".")[0]
            if target:
                out.append((target, node.lineno))
    return out


@functools.cache
def _graph() -> tuple[dict[str, Path], dict[str, list[tuple[str, int]]]]:
    modules = _modules()
    return modules, {name: _imports(path, modules) for name, path in modules.items()}


def test_every_arrow_points_down():
    modules, graph = _graph()
    wrong = []
    for name, targets in graph.items():
        here = name.split(".")[0]
        for target, line in targets:
            there = target.split(".")[0]
            if there != here and there not in ALLOWED[here]:
                wrong.append(f"{modules[name].relative_to(ROOT)}:{line} imports {target} ({here} → {there})")
    assert not wrong, "imports against the layer order:\n" + "\n".join(wrong)


def test_no_import_loops_between_files():
    modules, graph = _graph()
    names = sorted(modules)
    index = {n: i for i, n in enumerate(names)}
    rows, cols = [], []
    for name, targets in graph.items():
        for target, _ in targets:
            # a package's __init__ that hands on its submodules' names is not a loop with them
            if target != name and not name.startswith(target + "."):
                rows.append(index[name])
                cols.append(index[target])
    adjacency = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(names), len(names)))
    _, labels = connected_components(adjacency, directed=True, connection="strong")
    loops = [sorted(names[i] for i in np.flatnonzero(labels == k)) for k in np.unique(labels)]
    loops = [loop for loop in loops if len(loop) > 1]
    assert not loops, "files that import each other: " + "; ".join(" ↔ ".join(loop) for loop in loops)


@pytest.mark.parametrize("package", sorted(set(ALLOWED) - SIM_USERS))
def test_the_product_never_imports_the_simulated_rig(package):
    _, graph = _graph()
    users = [
        n
        for n, targets in graph.items()
        if n.split(".")[0] == package
        for t, _ in targets
        if t.startswith("sim")
    ]
    assert not users, f"{package} imports the simulated rig in {sorted(set(users))}"

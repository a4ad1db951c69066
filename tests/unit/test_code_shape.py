"""Every class and function of ours stays small enough to read: the limits of issue 13, held over the tree.

No class over 400 lines, no function over 80 lines, no function with a cyclomatic complexity (radon's count)
over 20. The numba-compiled kernels (decorated with ``njit``, ``jit`` or any ``numba.*``) are exempt: their
loops are written out by hand for the compiler, and splitting them costs speed the pipeline is measured on.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from radon.complexity import cc_visit

from tests.unit.test_architecture import ALLOWED

ROOT = Path(__file__).resolve().parents[2]
MAX_CLASS_LINES = 400
MAX_FUNCTION_LINES = 80
MAX_COMPLEXITY = 20
NUMBA_DECORATORS = {"njit", "jit", "vectorize", "guvectorize", "cfunc", "stencil"}


def _files() -> list[Path]:
    """Every .py file of our packages (the import-graph test's list), tests excluded."""
    return [path for package in sorted(ALLOWED) for path in sorted((ROOT / package).rglob("*.py"))]


def _decorator_names(node: ast.expr) -> set[str]:
    """The dotted parts of one decorator: ``@numba.njit(cache=True)`` gives {"numba", "njit"}."""
    target = node.func if isinstance(node, ast.Call) else node
    names: set[str] = set()
    while isinstance(target, ast.Attribute):
        names.add(target.attr)
        target = target.value
    if isinstance(target, ast.Name):
        names.add(target.id)
    return names


def _is_kernel(node: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    """Whether numba compiles this function (``@njit``, ``@jit``, ``@nb.njit``, ``@numba.vectorize``, …)."""
    for decorator in node.decorator_list:
        names = _decorator_names(decorator)
        if names & NUMBA_DECORATORS or names & {"numba", "nb"}:
            return True
    return False


def _lines(node: ast.AST) -> int:
    """The lines a definition spans, its decorators included."""
    first = min([node.lineno] + [d.lineno for d in getattr(node, "decorator_list", [])])
    return node.end_lineno - first + 1


def _kernel_lines(tree: ast.Module) -> set[int]:
    """The lines of the numba-compiled functions, and so of anything defined inside them."""
    lines: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and _is_kernel(node):
            lines.update(range(node.lineno, node.end_lineno + 1))
    return lines


def _violations(source: str, where: str) -> list[str]:
    """What in the source of one file (``where``) breaks a limit, one line each: ``file:line name: what``."""
    tree = ast.parse(source, filename=where)
    kernels = _kernel_lines(tree)
    found: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ClassDef) and _lines(node) > MAX_CLASS_LINES:
            found.append(f"{where}:{node.lineno} class {node.name}: {_lines(node)} lines > {MAX_CLASS_LINES}")
        elif (
            isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
            and node.lineno not in kernels
            and _lines(node) > MAX_FUNCTION_LINES
        ):
            found.append(f"{where}:{node.lineno} {node.name}: {_lines(node)} lines > {MAX_FUNCTION_LINES}")
    for block in _blocks(cc_visit(source)):
        if block.lineno not in kernels and block.complexity > MAX_COMPLEXITY:
            found.append(
                f"{where}:{block.lineno} {block.fullname}: complexity {block.complexity} > {MAX_COMPLEXITY}"
            )
    return found


def _blocks(blocks: list) -> list:
    """radon's functions and methods, once each, closures and nested classes' methods included (classes
    themselves left out: radon scores a class by its methods' mean, and the methods are checked one by one;
    ``cc_visit`` lists a class's methods both on their own and under the class)."""
    out: dict[tuple[int, str], object] = {}
    for block in blocks:
        if hasattr(block, "methods"):  # a class
            members = _blocks(block.methods) + _blocks(block.inner_classes)
        else:
            members = [block, *_blocks(block.closures)]
        out.update({(m.lineno, m.fullname): m for m in members})
    return list(out.values())


def test_the_files_are_found() -> None:
    files = _files()
    assert len(files) > 50
    assert ROOT / "vision" / "kernels.py" in files


def test_a_numba_kernel_is_recognised() -> None:
    tree = ast.parse(
        "@njit(cache=True)\ndef a(): pass\n@numba.jit\ndef b(): pass\n@staticmethod\ndef c(): pass\n"
    )
    assert [_is_kernel(node) for node in tree.body] == [True, True, False]


def test_a_long_branching_function_is_reported_and_a_kernel_is_not() -> None:
    branches = "".join(f"    if x == {i}:\n        return {i}\n" for i in range(45))
    source = f"def slow(x):\n{branches}\n@njit(cache=True)\ndef fast(x):\n{branches}"
    found = _violations(source, "m.py")
    assert found == ["m.py:1 slow: 91 lines > 80", "m.py:1 slow: complexity 46 > 20"]


@pytest.mark.parametrize("path", _files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_class_function_or_branching_over_the_limits(path: Path) -> None:
    found = _violations(path.read_text(encoding="utf-8"), str(path.relative_to(ROOT)))
    assert not found, "split these along what they do (named helpers with one job each):\n" + "\n".join(found)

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


def _violations(path: Path) -> list[str]:
    """What in one file breaks a limit, one line each: ``file:line name: what``."""
    source = path.read_text(encoding="utf-8")
    tree = ast.parse(source, filename=str(path))
    where = path.relative_to(ROOT)
    found: list[str] = []
    kernels: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ClassDef) and _lines(node) > MAX_CLASS_LINES:
            found.append(f"{where}:{node.lineno} class {node.name}: {_lines(node)} lines > {MAX_CLASS_LINES}")
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            if _is_kernel(node):
                # the kernel and anything defined inside it
                kernels.update(range(node.lineno, node.end_lineno + 1))
            elif _lines(node) > MAX_FUNCTION_LINES:
                found.append(
                    f"{where}:{node.lineno} {node.name}: {_lines(node)} lines > {MAX_FUNCTION_LINES}"
                )
    found = [f for f in found if int(f.split(":")[1].split()[0]) not in kernels]
    for block in _blocks(cc_visit(source)):
        if block.lineno not in kernels and block.complexity > MAX_COMPLEXITY:
            found.append(
                f"{where}:{block.lineno} {block.fullname}: complexity {block.complexity} > {MAX_COMPLEXITY}"
            )
    return found


def _blocks(blocks: list) -> list:
    """radon's functions and methods, closures and nested classes' methods included (classes themselves left out:
    radon scores a class by its methods' mean, and the methods are checked one by one)."""
    out = []
    for block in blocks:
        if hasattr(block, "methods"):  # a class
            out.extend(_blocks(block.methods))
            out.extend(_blocks(block.inner_classes))
        else:
            out.append(block)
            out.extend(_blocks(block.closures))
    return out


def test_the_files_are_found() -> None:
    files = _files()
    assert len(files) > 50
    assert ROOT / "vision" / "kernels.py" in files


def test_a_numba_kernel_is_recognised() -> None:
    tree = ast.parse(
        "@njit(cache=True)\ndef a(): pass\n@numba.jit\ndef b(): pass\n@staticmethod\ndef c(): pass\n"
    )
    assert [_is_kernel(node) for node in tree.body] == [True, True, False]


@pytest.mark.parametrize("path", _files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_class_function_or_branching_over_the_limits(path: Path) -> None:
    found = _violations(path)
    assert not found, "split these along what they do (named helpers with one job each):\n" + "\n".join(found)

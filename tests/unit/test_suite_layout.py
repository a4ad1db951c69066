"""The suite's own layout, as ``make test`` relies on it.

``make test`` runs the tests marked ``exclusive`` in a second pass of their own, collecting only the files
that ``grep`` finds the literal ``pytest.mark.exclusive`` in (the Makefile's ``EXCLUSIVE``). A test marked
some other way (an alias, ``getattr``, a mark built elsewhere) would be deselected by the first pass and never
collected by the second: it would silently never run. This holds every use of the mark to the literal form.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
LITERAL = "pytest.mark.exclusive"


def _uses_exclusive(tree: ast.AST) -> bool:
    """Whether the module names the ``exclusive`` mark anywhere (attribute, string or name)."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr == "exclusive":
            return True
        if isinstance(node, ast.Constant) and node.value == "exclusive":
            return True
    return False


def test_every_exclusive_test_file_names_the_mark_as_the_makefile_greps_it() -> None:
    offenders = []
    found = []
    for path in sorted((ROOT / "tests").rglob("test_*.py")):
        if path.resolve() == Path(__file__).resolve():
            continue
        text = path.read_text()
        if _uses_exclusive(ast.parse(text)):
            found.append(path.name)
            if LITERAL not in text:
                offenders.append(str(path.relative_to(ROOT)))
    assert found, "no test is marked exclusive: the Makefile's second pass has nothing to run"
    assert not offenders, f"mark these with the literal {LITERAL} (make test greps for it): {offenders}"


def test_the_makefile_collects_its_second_pass_from_the_grepped_files() -> None:
    makefile = (ROOT / "Makefile").read_text()
    assert f"'{LITERAL}' tests" in makefile
    assert "-m exclusive" in makefile and "$(EXCLUSIVE)" in makefile

"""Checked files: every file a user gives is read, parsed and validated through here.

:func:`read_text` guards the bytes (size, binary data, encoding); :func:`parse_toml` the syntax and the
nesting depth; :func:`validate` runs a pydantic model over the data and reports *every* problem at once,
each as ``FILE:LINE: key.path: problem``. This package sits at the bottom of the stack with kinematics:
it knows no file format of ours, only how to check one; each package owns its own models and wraps
:class:`FileProblems` in its own exception base.
"""

from __future__ import annotations

from checked.errors import FileProblems, Problem
from checked.lines import key_lines, line_of
from checked.models import Strict, list_default, validate
from checked.read import MAX_BYTES, read_text
from checked.toml import MAX_DEPTH, parse_toml

__all__ = [
    "MAX_BYTES",
    "MAX_DEPTH",
    "FileProblems",
    "Problem",
    "Strict",
    "key_lines",
    "line_of",
    "list_default",
    "parse_toml",
    "read_text",
    "validate",
]

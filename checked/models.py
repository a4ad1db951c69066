"""pydantic models as file checks: every error of a file at once, each named by file, line and key path.

A file's model derives from :class:`Strict` (unknown keys refused, no silent str → number coercion, no
nan/inf). :func:`validate` runs it and turns pydantic's errors into :class:`~checked.errors.Problem`\\ s:
the error's location is mapped back to the line of the key, and an unknown key is named with the nearest
known one ("flipp: unknown key; did you mean flip?").
"""

from __future__ import annotations

import difflib
import types
import typing
from collections.abc import Callable, Iterable
from typing import Any, ClassVar, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from checked.errors import FileProblems, Problem
from checked.lines import Path, dotted, key_lines, line_of

M = TypeVar("M", bound=BaseModel)


class Strict(BaseModel):
    """The base of a file's tables. ``unknown`` is how an unknown key of this table is called ("unknown
    channel"); a table whose field holds another table reads ``missing table [name]`` when absent."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)
    unknown: ClassVar[str] = "unknown key"


def list_default(*items: Any) -> Any:
    """A list default (a fresh list per model, and shown as the default in the JSON Schema)."""
    return Field(default_factory=lambda: list(items), json_schema_extra={"default": list(items)})


#: A cross check after the model passed: (key path, message) for each fault it finds.
CrossCheck = Callable[[Any], Iterable[tuple[Path, str]]]


def validate(
    model: type[M],
    data: Any,
    file: str,
    text: str | None = None,
    cross: CrossCheck | None = None,
    tag_noun: str = "",
) -> M:
    """``model`` validated from ``data`` (parsed from ``text`` of ``file``; without ``text`` errors carry
    no line). ``cross`` runs on the valid model for the checks between keys. ``tag_noun`` names a tagged
    union's tag in errors ("step kind"). Raises :class:`FileProblems` with every problem found."""
    lines = key_lines(text) if text is not None else {}
    try:
        value = model.model_validate(data)
    except ValidationError as exc:
        problems = [_problem(model, data, err, file, lines, tag_noun) for err in exc.errors()]
        raise FileProblems(problems) from None
    if cross is not None:
        found = [Problem(file, line_of(lines, path), dotted(path), msg, path) for path, msg in cross(value)]
        if found:
            raise FileProblems(found)
    return value


def _problem(model: type[BaseModel], data: Any, err: Any, file: str, lines: dict, tag_noun: str) -> Problem:
    loc = tuple(err["loc"])
    path = data_path(data, loc)
    kind = err["type"]
    if kind in ("union_tag_invalid", "union_tag_not_found"):
        path = (*path, err["ctx"]["discriminator"].strip("'"))
    return Problem(file, line_of(lines, path), dotted(path), _message(model, loc, path, err, tag_noun), path)


def data_path(data: Any, loc: tuple) -> Path:
    """The path in the data of a pydantic error location: tagged unions' tags and validator names,
    which pydantic puts in the location, are dropped; a missing key's name is kept."""
    out: list[str | int] = []
    node = data
    for k, part in enumerate(loc):
        inside = isinstance(node, dict) and part in node
        inside |= isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node)
        if inside:
            node = node[part]
        elif isinstance(node, dict) and k == len(loc) - 1 and part not in node.values():
            out.append(part)  # a missing key
            break
        else:
            continue
        out.append(part)
    return tuple(out)


def _message(model: type[BaseModel], loc: tuple, path: Path, err: Any, tag_noun: str) -> str:
    kind, ctx, got = err["type"], err.get("ctx", {}), err.get("input")
    name = path[-1] if path else ""
    if kind == "extra_forbidden":
        return _unknown(model_at(model, loc[:-1]), str(loc[-1]))
    if kind == "missing":
        inner = _unwrap(_field_type(model_at(model, loc[:-1]), str(loc[-1])))
        if isinstance(inner, type) and issubclass(inner, BaseModel):
            return f"missing table [{dotted(path)}]; add it"
        return f"missing key {name}; it is required"
    if kind == "union_tag_invalid":
        noun = f"{tag_noun} " if tag_noun else ""
        return f"unknown {noun}{ctx['tag']!r}; {name} must be one of {ctx['expected_tags']}"
    if kind == "union_tag_not_found":
        return f"missing {name} (one of {', '.join(tags_at(model, loc, str(name)))})"
    return _value_message(kind, ctx, got, name) or f"{err['msg'].removeprefix('Value error, ')}"


_TYPES = {
    "int_type": "expected int (an integer)",
    "float_type": "must be a finite number",
    "finite_number": "must be a finite number",
    "string_type": "expected a string",
    "bool_type": "expected true or false",
    "list_type": "expected an array",
    "model_type": "expected a table",
    "dict_type": "expected a table",
    "model_attributes_type": "expected a table",
}


def _value_message(kind: str, ctx: dict, got: Any, name: str | int) -> str | None:
    if kind in _TYPES:
        return f"{_TYPES[kind]}, got {got!r}"
    if kind == "literal_error":
        return f"{name} must be one of {ctx['expected']}, got {got!r}"
    if kind in ("too_short", "too_long"):
        return f"expected {ctx.get('min_length', ctx.get('max_length'))} items, got {got!r}"
    if kind == "greater_than":
        return f"must be positive, got {got!r}" if ctx["gt"] == 0 else f"must be > {ctx['gt']}, got {got!r}"
    bounds = {"greater_than_equal": ("≥", "ge"), "less_than": ("<", "lt"), "less_than_equal": ("≤", "le")}
    if kind in bounds:
        op, key = bounds[kind]
        return f"must be {op} {ctx[key]}, got {got!r}"
    return None


def _unknown(where: type[BaseModel] | None, key: str) -> str:
    if where is None:
        return "unknown key"
    known = [f.alias or n for n, f in where.model_fields.items()]
    near = difflib.get_close_matches(key, known, n=1, cutoff=0.6)
    word = getattr(where, "unknown", "unknown key")
    hint = f"; did you mean {near[0]}?" if near else ""
    return f"{word} {key}{hint} (expected one of {', '.join(known)})"


# -- walking a model along an error location ---------------------------------------------------------


def _unwrap(tp: Any) -> Any:
    """The type inside Annotated[...] and Optional[...] (the first non-None member)."""
    while True:
        origin = typing.get_origin(tp)
        if origin is typing.Annotated:
            tp = typing.get_args(tp)[0]
        elif origin in (typing.Union, types.UnionType):
            members = [a for a in typing.get_args(tp) if a is not type(None)]
            if len(members) != 1:
                return tp
            tp = members[0]
        else:
            return tp


def _field_type(model: Any, key: str) -> Any:
    if not (isinstance(model, type) and issubclass(model, BaseModel)):
        return None
    for n, f in model.model_fields.items():
        if key in (n, f.alias):
            return f.annotation
    return None


def _tagged(tp: Any, tag: Any) -> Any:
    """The member of a tagged union whose literal tag is ``tag``."""
    for member in typing.get_args(tp):
        if isinstance(member, type) and issubclass(member, BaseModel):
            for f in member.model_fields.values():
                if typing.get_origin(f.annotation) is typing.Literal and tag in typing.get_args(f.annotation):
                    return member
    return None


def type_at(model: type[BaseModel], loc: tuple) -> Any:
    """The annotation that pydantic's location ``loc`` (from ``model``) points at, or None."""
    tp: Any = model
    for part in loc:
        tp = _unwrap(tp)
        origin = typing.get_origin(tp)
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            tp = _field_type(tp, str(part))
        elif origin in (list, tuple) and isinstance(part, int):
            tp = typing.get_args(tp)[0]
        elif origin is dict:
            tp = typing.get_args(tp)[1]
        elif origin in (typing.Union, types.UnionType):
            tp = _tagged(tp, part)
        if tp is None:
            return None
    return tp


def model_at(model: type[BaseModel], loc: tuple) -> type[BaseModel] | None:
    """The model class that pydantic's location ``loc`` (from ``model``) points into, or None."""
    tp = _unwrap(type_at(model, loc))
    return tp if isinstance(tp, type) and issubclass(tp, BaseModel) else None


def tags_at(model: type[BaseModel], loc: tuple, discriminator: str) -> list[str]:
    """The tags of the tagged union at ``loc``: the literal values its members' ``discriminator`` takes."""
    tags: list[str] = []
    for member in typing.get_args(_unwrap(type_at(model, loc))):
        f = getattr(member, "model_fields", {}).get(discriminator)
        if f is not None and typing.get_origin(f.annotation) is typing.Literal:
            tags.extend(str(a) for a in typing.get_args(f.annotation))
    return tags

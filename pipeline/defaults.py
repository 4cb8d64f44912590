"""One home for each default: the library's config dataclass.

A stage's Dagster ``Config`` field is declared with ``library_field(LibraryConfig, "path")``:
its default is ``LibraryConfig()``'s value at that path and its description the field's
docstring in the library, so the launchpad, ``configs/paper.yaml`` (checked by
tests/test_defaults.py) and a library user calling ``LibraryConfig()`` see the same numbers.
The bounds (``ge=1`` ...) stay with the Dagster field: they are what the launchpad checks
(docs/architecture.md, "Rules of the house").
"""

import ast
import dataclasses
import functools
import inspect
import textwrap
from collections.abc import Callable
from typing import Any

from pydantic import Field


@functools.cache
def field_docstrings(cls: type) -> dict[str, str]:
    """The attribute docstrings of a dataclass: the string literal right after a field."""
    try:
        source = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):
        return {}
    (node,) = ast.parse(source).body
    docs = {}
    for field, doc in zip(node.body, node.body[1:], strict=False):
        if (
            isinstance(field, ast.AnnAssign)
            and isinstance(field.target, ast.Name)
            and isinstance(doc, ast.Expr)
            and isinstance(doc.value, ast.Constant)
            and isinstance(doc.value.value, str)
        ):
            docs[field.target.id] = " ".join(inspect.cleandoc(doc.value.value).split())
    return docs


def library_value(cls: type, path: str) -> tuple[Any, type, str]:
    """``cls()``'s value at the dotted ``path`` (an integer part indexes a tuple), with the
    dataclass that owns the last named field and that field's name."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    value: Any = cls()
    owner, name = cls, ""
    for part in path.split("."):
        if part.isdigit():
            value = value[int(part)]
            continue
        if not dataclasses.is_dataclass(value) or part not in {
            f.name for f in dataclasses.fields(value)
        }:
            raise AttributeError(f"{cls.__name__} has no field {path!r} (at {part!r})")
        owner, name, value = type(value), part, getattr(value, part)
    return value, owner, name


def library_field(
    cls: type,
    path: str,
    *,
    description: str | None = None,
    encode: Callable[[Any], Any] | None = None,
    **bounds: Any,
) -> Any:
    """A pydantic ``Field`` whose default and description come from ``cls``.

    ``description`` is used where the library's docstring does not fit: the library field
    has none, the path indexes one end of a range, or ``encode`` turns the library value
    into another Dagster one (None -> 0.0 where 0 means off). Tuples become lists
    (Dagster's config lists).
    """
    value, owner, name = library_value(cls, path)
    own = path.split(".")[-1].isdigit() or encode is not None
    doc = None if own else field_docstrings(owner).get(name)
    text = doc or description
    if not text:
        raise ValueError(
            f"{owner.__name__}.{name} has no docstring: document it in the library "
            "or pass description="
        )
    if encode is not None:
        value = encode(value)
    if isinstance(value, tuple):
        value = list(value)
    return Field(value, description=text, **bounds)

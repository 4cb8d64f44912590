"""One home for each default: the library's config dataclass.

A stage's Dagster ``Config`` is derived from its library dataclass by ``library_config``:
one config field per dataclass field, nested where the dataclass nests, with the
dataclass's default as the default, its attribute docstring as the description and the
bounds of its type (``mrdiff.bounds``: ``Count``, ``Share`` ...) as the checks Dagster runs
before a run starts. The launchpad, a profile YAML and a library user calling
``LibraryConfig()`` see the same numbers, and a new library knob is a config field at once.
``to_library()`` builds the dataclass back; a field left out (``exclude``) keeps the
library's value.
"""

import ast
import dataclasses
import functools
import inspect
import textwrap
import types
import typing
from collections.abc import Callable, Iterable
from typing import Annotated, Any, ClassVar, Literal

import dagster as dg
import pydantic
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
    """``cls()``'s value at the dotted ``path``, with the dataclass that owns the last field
    and that field's name."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    value: Any = cls()
    owner, name = cls, ""
    for part in path.split("."):
        if not dataclasses.is_dataclass(value) or part not in {
            f.name for f in dataclasses.fields(value)
        }:
            raise AttributeError(f"{cls.__name__} has no field {path!r} (at {part!r})")
        owner, name, value = type(value), part, getattr(value, part)
    return value, owner, name


def library_field(cls: type, path: str, *, description: str | None = None, **bounds: Any) -> Any:
    """A pydantic ``Field`` whose default and description are ``cls()``'s at ``path``: one
    library value used by a config that is not derived from ``cls`` (a check's time limit)."""
    value, owner, name = library_value(cls, path)
    text = field_docstrings(owner).get(name) or description
    if not text:
        raise ValueError(
            f"{owner.__name__}.{name} has no docstring: document it in the library "
            "or pass description="
        )
    return Field(list(value) if isinstance(value, tuple) else value, description=text, **bounds)


def _one_of(choices: tuple[str, ...]) -> Callable[[list[str]], list[str]]:
    def check(values: list[str]) -> list[str]:
        unknown = [v for v in values if v not in choices]
        if unknown:
            raise ValueError(f"unknown {unknown}; accepted: {list(choices)}")
        return values

    return check


def config_type(hint: Any) -> Any:
    """The Dagster-config form of a dataclass field's type: tuples become lists (a fixed
    length is checked), ``X | None`` an optional X, and a list of ``Literal`` choices a list
    of strings checked against them (Dagster has no list of enums). Bounds are kept."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is Annotated:
        return Annotated[(config_type(args[0]), *hint.__metadata__)]
    if origin in (typing.Union, types.UnionType):
        present = [a for a in args if a is not type(None)]
        if len(present) != 1:
            raise TypeError(f"config fields take one type or None, not {hint}")
        return config_type(present[0]) | None
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            item = args[0]
            if typing.get_origin(item) is Literal:
                return Annotated[list[str], pydantic.AfterValidator(_one_of(typing.get_args(item)))]
            return list[config_type(item)]
        if len(set(args)) != 1:
            raise TypeError(f"a fixed-length tuple config field needs one item type, not {hint}")
        length = Field(min_length=len(args), max_length=len(args))
        return Annotated[list[config_type(args[0])], length]
    return hint


def _lists(value: Any) -> Any:
    return [_lists(v) for v in value] if isinstance(value, tuple) else value


def _tuples(value: Any) -> Any:
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


class LibraryFields(dg.Config):
    """A Dagster config derived from a library dataclass (``library_config``)."""

    LIBRARY_DEFAULT: ClassVar[Any] = None
    """The dataclass instance whose values are the defaults (and fill excluded fields)."""

    def to_library(self) -> Any:
        """The dataclass with this config's values; its ``__post_init__`` checks them."""
        return _build(self, self.LIBRARY_DEFAULT)


def _build(config: pydantic.BaseModel, default: Any) -> Any:
    changes = {}
    for field in dataclasses.fields(default):
        if field.name not in type(config).model_fields:
            continue  # excluded: the default's value
        value = getattr(config, field.name)
        if isinstance(value, LibraryFields):
            value = _build(value, getattr(default, field.name))
        changes[field.name] = _tuples(value)
    return dataclasses.replace(default, **changes)


def library_config(
    library: type | Any,
    *,
    exclude: Iterable[str] = (),
    base: type[LibraryFields] = LibraryFields,
    name: str | None = None,
) -> type[LibraryFields]:
    """The Dagster config class of a library dataclass (or of one instance: its values are
    the defaults). ``exclude``: dotted paths of fields that are not config knobs (a machine
    setting, a measured constant); they keep the library's value. ``base``: the class to
    derive from (``EdgeConfig``-like, for a stage's own config)."""
    default = library() if isinstance(library, type) else library
    cls = type(default)
    excluded = set(exclude)
    hints = typing.get_type_hints(cls, include_extras=True)
    docs = field_docstrings(cls)
    fields: dict[str, Any] = {}
    for field in dataclasses.fields(cls):
        if field.name in excluded or not field.init:
            continue
        description = docs.get(field.name)
        if not description:
            raise ValueError(f"{cls.__name__}.{field.name} has no docstring: document it")
        value = getattr(default, field.name)
        if dataclasses.is_dataclass(value):
            inner = library_config(
                value,
                exclude=[p.split(".", 1)[1] for p in excluded if p.startswith(f"{field.name}.")],
                name=f"{name or cls.__name__}_{field.name}",
            )
            fields[field.name] = (inner, Field(default_factory=inner, description=description))
        else:
            fields[field.name] = (
                config_type(hints[field.name]),
                Field(_lists(value), description=description),
            )
    unknown = {p.split(".")[0] for p in excluded} - {f.name for f in dataclasses.fields(cls)}
    if unknown:
        raise ValueError(f"{cls.__name__} has no fields {sorted(unknown)} to exclude")
    bases = (base,) if issubclass(base, LibraryFields) else (base, LibraryFields)
    derived = pydantic.create_model(name or f"{cls.__name__}Fields", __base__=bases, **fields)
    derived.LIBRARY_DEFAULT = default
    return derived

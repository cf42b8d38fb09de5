"""Strict conversion of TOML tables into frozen, typed dataclasses.

Each field declares its unit, documentation and allowed range in its metadata (:func:`spec`). The
loader refuses unknown keys, wrong types, non-finite numbers and out-of-range values with a
:class:`SceneError` that names the file, the table, the key, the value and what is allowed.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import itertools
import math
import textwrap
import types
import typing
from collections.abc import Mapping
from typing import Any, Literal, NamedTuple, TypeVar, get_args, get_origin, get_type_hints

T = TypeVar("T")


class SceneError(ValueError):
    """A scene file or override is invalid; the message names file, table, key and the allowed values."""


def spec(
    default: Any,
    *,
    doc: str,
    unit: str = "",
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    choices: tuple[Any, ...] | None = None,
    set_by_loader: bool = False,
) -> Any:
    """A dataclass field with its unit, docstring and allowed range for strict loading."""
    meta = {"doc": doc, "unit": unit, "ge": ge, "gt": gt, "le": le, "lt": lt, "choices": choices}
    meta["set_by_loader"] = set_by_loader  # not a key of the file: refused, and not listed as allowed
    return dataclasses.field(default=default, metadata=meta)


def describe_range(meta: Mapping[str, Any]) -> str:
    """The allowed range of a field in words, e.g. ``"> 0 and <= 1e+06"``."""
    if meta.get("choices") is not None:
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    parts = [
        f"{op} {meta[key]:g}"
        for key, op in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<="))
        if meta.get(key) is not None
    ]
    return " and ".join(parts) if parts else "any"


def _allowed(meta: Mapping[str, Any]) -> str:
    """``"; allowed: ..."`` for a type error, so it names the range too (empty when unconstrained)."""
    described = describe_range(meta)
    return "" if described == "any" else f"; allowed: {described}"


def _where(source: str, table: str, key: str) -> str:
    return f"{source}: [{table}] {key}" if table else f"{source}: {key}"


def _check_number(value: float, meta: Mapping[str, Any], where: str) -> None:
    if not math.isfinite(value):
        raise SceneError(f"{where} = {value!r}: must be a finite number{_allowed(meta)}")
    bad = (
        (meta.get("gt") is not None and not value > meta["gt"])
        or (meta.get("ge") is not None and not value >= meta["ge"])
        or (meta.get("lt") is not None and not value < meta["lt"])
        or (meta.get("le") is not None and not value <= meta["le"])
    )
    if bad:
        raise SceneError(f"{where} = {value!r}: out of range; allowed: {describe_range(meta)}")


def _convert(value: Any, hint: Any, meta: Mapping[str, Any], where: str) -> Any:
    """Convert one TOML value to ``hint``, checking type and range."""
    origin = get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in get_args(hint) if a is not type(None)]
        if value is None:
            return None
        return _convert(value, args[0], meta, where)
    if origin is Literal:
        if value not in get_args(hint):
            allowed = ", ".join(repr(a) for a in get_args(hint))
            raise SceneError(f"{where} = {value!r}: not an allowed choice; allowed: {allowed}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise SceneError(f"{where} = {value!r}: must be true or false")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise SceneError(f"{where} = {value!r}: must be an integer{_allowed(meta)}")
        _check_number(value, meta, where)
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise SceneError(f"{where} = {value!r}: must be a number{_allowed(meta)}")
        _check_number(float(value), meta, where)
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise SceneError(f"{where} = {value!r}: must be a string{_allowed(meta)}")
        if meta.get("choices") is not None and value not in meta["choices"]:
            raise SceneError(f"{where} = {value!r}: not an allowed choice; allowed: {describe_range(meta)}")
        return value
    if origin is tuple:
        targs = get_args(hint)
        variadic = len(targs) == 2 and targs[1] is Ellipsis
        if not isinstance(value, list | tuple):
            size = "" if variadic else f" of {len(targs)} elements"
            raise SceneError(f"{where} = {value!r}: must be an array{size}")
        if variadic:
            return tuple(_convert(v, targs[0], meta, f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(targs):
            raise SceneError(f"{where} = {value!r}: must have exactly {len(targs)} elements")
        pairs = enumerate(zip(value, targs, strict=True))
        return tuple(_convert(v, a, meta, f"{where}[{i}]") for i, (v, a) in pairs)
    if origin is dict or hint is dict:
        if not isinstance(value, Mapping):
            raise SceneError(f"{where} = {value!r}: must be a table")
        return dict(value)
    raise TypeError(f"schema: unsupported field type {hint!r} at {where}")  # a bug in the schema


def from_dict(cls: type[T], data: Mapping[str, Any], *, source: str, table: str = "") -> T:
    """Build the frozen dataclass ``cls`` from a TOML table, strictly (see the module docstring)."""
    if not isinstance(data, Mapping):
        raise SceneError(f"{source}: [{table}] must be a table, got {data!r}")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    allowed = [name for name, f in fields.items() if not f.metadata.get("set_by_loader")]
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        where = f"[{table}]" if table else "top level"
        raise SceneError(
            f"{source}: {where}: unknown key(s) {', '.join(unknown)}; allowed keys: {', '.join(allowed)}"
        )
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        hint = hints[name]
        sub = f"{table}.{name}" if table else name
        sub_table = table_class(hint)
        if sub_table is not None:
            kwargs[name] = from_dict(sub_table, value, source=source, table=sub)
            continue
        kwargs[name] = _convert(value, hint, fields[name].metadata, _where(source, table, name))
    return cls(**kwargs)


def apply_overrides(data: dict[str, Any], overrides: Mapping[str, Any], *, source: str) -> dict[str, Any]:
    """Set dotted keys (``"material.ks": 100.0``) in a raw TOML dict, before validation."""
    out = _deep_copy(data)
    for dotted, value in overrides.items():
        parts = dotted.split(".")
        if not all(parts):
            raise SceneError(f"{source}: override {dotted!r}: not a dotted key like 'material.ks'")
        node = out
        for part in parts[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise SceneError(f"{source}: override {dotted!r}: {part!r} is a value, not a table")
            node = child
        node[parts[-1]] = value
    return out


def _deep_copy(data: Mapping[str, Any]) -> dict[str, Any]:
    return {k: _deep_copy(v) if isinstance(v, Mapping) else v for k, v in data.items()}


class FieldDoc(NamedTuple):
    """One key of a scene table as the generated docs show it."""

    key: str
    type: str
    unit: str
    default: Any
    allowed: str
    doc: str


def table_class(hint: Any) -> type | None:
    """The dataclass of a sub-table field (``X`` or ``X | None``), or None for a value field."""
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return hint
    tables = [a for a in get_args(hint) if isinstance(a, type) and dataclasses.is_dataclass(a)]
    return tables[0] if tables else None


def type_name(hint: Any) -> str:
    """The TOML type of a field in words, e.g. ``"[float, float, float]"``."""
    origin = get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return type_name(next(a for a in get_args(hint) if a is not type(None)))
    if origin is Literal:
        return "string" if all(isinstance(a, str) for a in get_args(hint)) else "choice"
    if origin is tuple:
        targs = get_args(hint)
        if len(targs) == 2 and targs[1] is Ellipsis:
            return f"[{type_name(targs[0])}, ...]"
        return "[" + ", ".join(type_name(a) for a in targs) + "]"
    if origin is dict or hint is dict:
        return "table"
    return {bool: "bool", int: "int", float: "float", str: "string"}.get(hint, str(hint))


def describe_allowed(hint: Any, meta: Mapping[str, Any]) -> str:
    """The allowed values of a field in words: Literal choices, booleans, or its range."""
    origin = get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return describe_allowed(next(a for a in get_args(hint) if a is not type(None)), meta)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in get_args(hint))
    if hint is bool:
        return "true or false"
    if origin is dict or hint is dict:
        return "a table"
    described = describe_range(meta)
    # a tuple's metadata range is checked on each element (see _convert)
    return f"each {described}" if origin is tuple and described != "any" else described


def _attribute_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings (a string right after ``name: type = ...``) of a dataclass without metadata."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError):
        return {}
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    docs = {}
    for node, after in itertools.pairwise(body):
        doc = (
            after.value.value
            if isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant)
            else None
        )
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(doc, str):
            docs[node.target.id] = " ".join(doc.split())
    return docs


def field_docs(cls: type) -> list[FieldDoc]:
    """Key, type, unit, default, allowed values and doc of each value field of a spec dataclass."""
    rows = []
    hints = get_type_hints(cls)
    attribute_docs = _attribute_docs(cls)  # physics' Terms documents its fields this way
    for f in dataclasses.fields(cls):
        hint, meta = hints[f.name], f.metadata
        if table_class(hint) is not None or meta.get("set_by_loader"):
            continue
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            default = None
        doc = meta.get("doc") or attribute_docs.get(f.name, "")
        rows.append(
            FieldDoc(
                f.name, type_name(hint), meta.get("unit", ""), default, describe_allowed(hint, meta), doc
            )
        )
    return rows

"""The strict loader: TOML tables and ``--set KEY=VALUE`` pairs into frozen, typed dataclasses.

One loader for every configuration of the house: the scene (:mod:`cavity_env.scene.spec`) and the
training config (:class:`agents.config.TrainConfig`). Each field declares its doc, unit and allowed
range in its metadata (:func:`spec`). :func:`from_dict` refuses unknown keys, wrong types, non-finite
numbers and out-of-range values with a :class:`StrictError` (or the caller's subclass of it) that
names the file, the table, the key, the value and what is allowed; :func:`parse_sets` is the one
parser of command-line ``--set`` pairs; :func:`field_docs` feeds the generated references.

Why hand-written rather than pydantic: the standard library's ``tomllib`` and ``dataclasses`` already
do the reading and the frozen types (physics' ``Terms`` is a plain dataclass and loads unchanged), and
what this module adds is ~300 lines of conversion whose messages name file, table, key, value and
range in one line, the way a scene author needs them. Pydantic would bring that only as a new
dependency of the core install (with a compiled core), its own error format to re-word, and a base
class on every spec.
"""

from __future__ import annotations

import ast
import dataclasses
import difflib
import inspect
import itertools
import math
import numbers
import re
import textwrap
import tomllib
import types
import typing
from collections.abc import Iterable, Mapping
from typing import Any, Literal, NamedTuple, TypeVar, get_args, get_origin, get_type_hints

import numpy as np

T = TypeVar("T")


class StrictError(ValueError):
    """A value the strict loader refuses; the message names file, table, key, value and what is allowed.

    ``keys`` holds the dotted keys at fault (``"material.ks"``), where known, so that a caller can tell
    which of several sources (a file, an override) set them.
    """

    def __init__(self, message: str, keys: Iterable[str] = ()) -> None:
        super().__init__(message)
        self.keys: tuple[str, ...] = tuple(keys)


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
    pattern: str | None = None,
    set_by_loader: bool = False,
) -> Any:
    """A dataclass field with its unit, docstring and allowed range (or choices, or text pattern)."""
    meta = {"doc": doc, "unit": unit, "ge": ge, "gt": gt, "le": le, "lt": lt, "choices": choices}
    meta["pattern"] = pattern  # a str field must match it in full (re.fullmatch)
    meta["set_by_loader"] = set_by_loader  # not a key of the file: refused, and not listed as allowed
    return dataclasses.field(default=default, metadata=meta)


def _bound(value: float) -> str:
    """A range bound as text: ``1e+06`` where that is exact, every digit where it is not."""
    short = f"{value:g}"
    return short if float(short) == value else str(value)


def describe_range(meta: Mapping[str, Any]) -> str:
    """The allowed range of a field in words, e.g. ``"> 0 and <= 1e+06"``."""
    if meta.get("choices") is not None:
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    if meta.get("pattern") is not None:
        return f"text matching {meta['pattern']}"
    parts = [
        f"{op} {_bound(meta[key])}"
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


def _dotted(table: str, key: str) -> str:
    return f"{table}.{key}" if table else key


def _is_bool(value: Any) -> bool:
    return isinstance(value, bool | np.bool_)


def check_number(
    value: float,
    meta: Mapping[str, Any],
    where: str,
    *,
    key: str = "",
    error: type[StrictError] = StrictError,
) -> None:
    """Refuse a non-finite ``value`` or one outside ``meta``'s range; the message starts with ``where``."""
    if not isinstance(value, int) and not math.isfinite(value):  # a Python int is finite, and may be huge
        raise error(f"{where} = {value!r}: must be a finite number{_allowed(meta)}", [key])
    bad = (
        (meta.get("gt") is not None and not value > meta["gt"])
        or (meta.get("ge") is not None and not value >= meta["ge"])
        or (meta.get("lt") is not None and not value < meta["lt"])
        or (meta.get("le") is not None and not value <= meta["le"])
    )
    if bad:
        raise error(f"{where} = {value!r}: out of range; allowed: {describe_range(meta)}", [key])


def convert(
    value: Any,
    hint: Any,
    meta: Mapping[str, Any],
    where: str,
    *,
    key: str = "",
    error: type[StrictError] = StrictError,
) -> Any:
    """One value as type ``hint``, checked against ``meta``'s range; ``where`` prefixes the message.

    Nothing converts silently but these: an integer (NumPy's too) for a float, a NumPy scalar for the
    Python number or bool it stands for, a NumPy array for an array. A bool is never a number.
    """
    origin = get_origin(hint)

    def refuse(problem: str) -> StrictError:
        return error(f"{where} = {value!r}: {problem}", [key])

    if origin in (typing.Union, types.UnionType):
        args = [a for a in get_args(hint) if a is not type(None)]
        if value is None:
            return None
        return convert(value, args[0], meta, where, key=key, error=error)
    if isinstance(value, np.generic):
        value = value.item()  # np.float32(80) -> 80.0, np.int64(3) -> 3, np.bool_ -> bool, np.str_ -> str
    if origin is Literal:
        if not isinstance(value, str | int) or _is_bool(value) or value not in get_args(hint):
            allowed = ", ".join(repr(a) for a in get_args(hint))
            raise refuse(f"not an allowed choice; allowed: {allowed}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise refuse("must be true or false")
        return value
    if hint is int:
        if _is_bool(value) or not isinstance(value, numbers.Integral):
            raise refuse(f"must be an integer{_allowed(meta)}")
        check_number(int(value), meta, where, key=key, error=error)
        return int(value)
    if hint is float:
        if _is_bool(value) or not isinstance(value, numbers.Real):
            raise refuse(f"must be a number{_allowed(meta)}")
        check_number(float(value), meta, where, key=key, error=error)
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise refuse(f"must be a string{_allowed(meta)}")
        if meta.get("choices") is not None and value not in meta["choices"]:
            raise refuse(f"not an allowed choice; allowed: {describe_range(meta)}")
        if meta.get("pattern") is not None and re.fullmatch(meta["pattern"], value) is None:
            raise refuse(f"not allowed; allowed: {describe_range(meta)}")
        return value
    if origin is tuple:
        targs = get_args(hint)
        variadic = len(targs) == 2 and targs[1] is Ellipsis
        if isinstance(value, np.ndarray):
            value = value.tolist()
        if not isinstance(value, list | tuple):
            size = "" if variadic else f" of {len(targs)} elements"
            raise refuse(f"must be an array{size}")
        if variadic:
            return tuple(
                convert(v, targs[0], meta, f"{where}[{i}]", key=key, error=error) for i, v in enumerate(value)
            )
        if len(value) != len(targs):
            raise refuse(f"must have exactly {len(targs)} elements")
        pairs = enumerate(zip(value, targs, strict=True))
        return tuple(convert(v, a, meta, f"{where}[{i}]", key=key, error=error) for i, (v, a) in pairs)
    if origin is dict or hint is dict:
        if not isinstance(value, Mapping):
            raise refuse("must be a table")
        return {k: v.item() if isinstance(v, np.generic) else v for k, v in value.items()}
    raise TypeError(f"strict: unsupported field type {hint!r} at {where}")  # a bug in the spec


def _unknown_keys(unknown: list[str], allowed: list[str]) -> str:
    """``"kss (did you mean ks?)"`` for each unknown key, as the unknown-key message lists them."""
    shown = []
    for key in unknown:
        close = difflib.get_close_matches(key, allowed, n=1)
        shown.append(f"{key} (did you mean {close[0]}?)" if close else key)
    return ", ".join(shown)


def convert_fields(
    cls: type,
    data: Mapping[str, Any],
    *,
    source: str,
    table: str = "",
    error: type[StrictError] = StrictError,
) -> dict[str, Any]:
    """The keys of ``data`` converted to the field types of dataclass ``cls`` (sub-tables built too).

    Unknown keys, wrong types and out-of-range values raise ``error`` (see the module docstring);
    absent keys are left out, so the result suits ``cls(**...)`` and ``dataclasses.replace``.
    """
    if not isinstance(data, Mapping):
        raise error(f"{source}: [{table}] must be a table, got {data!r}", [table])
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    allowed = [name for name, f in fields.items() if not f.metadata.get("set_by_loader")]
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        where = f"[{table}]" if table else "top level"
        raise error(
            f"{source}: {where}: unknown key(s) {_unknown_keys(unknown, allowed)}; allowed keys:"
            f" {', '.join(allowed)}",
            [_dotted(table, k) for k in unknown],
        )
    out: dict[str, Any] = {}
    for name, value in data.items():
        hint = hints[name]
        sub = _dotted(table, name)
        sub_table = table_class(hint)
        if sub_table is not None:
            out[name] = from_dict(sub_table, value, source=source, table=sub, error=error)
            continue
        meta = fields[name].metadata
        out[name] = convert(value, hint, meta, _where(source, table, name), key=sub, error=error)
    return out


def from_dict(
    cls: type[T],
    data: Mapping[str, Any],
    *,
    source: str,
    table: str = "",
    error: type[StrictError] = StrictError,
) -> T:
    """Build the frozen dataclass ``cls`` from a TOML table, strictly (see the module docstring)."""
    return cls(**convert_fields(cls, data, source=source, table=table, error=error))


def validate_fields(obj: Any, *, source: str, error: type[StrictError] = StrictError) -> None:
    """Check every value field of a dataclass instance as :func:`from_dict` would, normalising in place.

    For ``__post_init__``: a config built in code (``TrainConfig(seed=-1)``) is refused like one read
    from a file, and an int given for a float, or a list for a tuple, is stored as the field's type.
    """
    hints = get_type_hints(type(obj))
    for f in dataclasses.fields(obj):
        if table_class(hints[f.name]) is not None or f.metadata.get("set_by_loader"):
            continue
        value = convert(
            getattr(obj, f.name),
            hints[f.name],
            f.metadata,
            _where(source, "", f.name),
            key=f.name,
            error=error,
        )
        object.__setattr__(obj, f.name, value)  # frozen dataclasses allow this in __post_init__


def apply_overrides(
    data: dict[str, Any], overrides: Mapping[str, Any], *, source: str, error: type[StrictError] = StrictError
) -> dict[str, Any]:
    """Set dotted keys (``"material.ks": 100.0``) in a raw TOML dict, before validation."""
    out = _deep_copy(data)
    for dotted, value in overrides.items():
        parts = dotted.split(".")
        if not all(parts):
            raise error(f"{source}: override {dotted!r}: not a dotted key like 'material.ks'", [dotted])
        node = out
        for part in parts[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise error(f"{source}: override {dotted!r}: {part!r} is a value, not a table", [dotted])
            node = child
        node[parts[-1]] = value
    return out


def _deep_copy(data: Mapping[str, Any]) -> dict[str, Any]:
    return {k: _deep_copy(v) if isinstance(v, Mapping) else v for k, v in data.items()}


def key_hint(cls: type, dotted: str) -> Any:
    """The type of dotted key ``dotted`` in dataclass ``cls`` (``"material.ks"`` -> float), or None."""
    *tables, key = dotted.split(".")
    for part in tables:
        hint = get_type_hints(cls).get(part)
        sub = None if hint is None else table_class(hint)
        if sub is None:
            return None
        cls = sub
    return get_type_hints(cls).get(key)


def _is_text(hint: Any) -> bool:
    """Whether a field of type ``hint`` holds text (``str``, a Literal of strings, or either or None)."""
    if get_origin(hint) in (typing.Union, types.UnionType):
        return all(_is_text(a) for a in get_args(hint) if a is not type(None))
    if get_origin(hint) is Literal:
        return all(isinstance(a, str) for a in get_args(hint))
    return hint is str


def parse_set_value(text: str, hint: Any = None) -> Any:
    """The value of one ``--set KEY=VALUE``: a TOML value (``1e-3``, ``true``, ``[0, 0, 1]``), else the text.

    For a text field (``hint`` str or a Literal of strings) the text is taken as it is (a TOML string,
    quoted, is unquoted), so ``--set run_name=a/b`` and ``--set simulation.integrator=rk4`` need no quotes.
    Anything else that is not a TOML value stays a string, and the loader refuses it by key.
    """
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
    if hint is not None and _is_text(hint) and not isinstance(value, str):
        return text
    return value


def parse_sets(
    pairs: Iterable[str],
    target: type | None = None,
    *,
    option: str = "--set",
    error: type[StrictError] = StrictError,
) -> dict[str, Any]:
    """Command-line ``KEY=VALUE`` pairs as typed overrides (see :func:`parse_set_value`).

    ``target`` is the dataclass the keys belong to (dotted for sub-tables), used only to know which
    keys hold text; the loader checks keys and values afterwards, naming them. A later pair wins.
    """
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        key = key.strip()
        if not sep or not key:
            raise error(f"{option} {pair!r}: expected KEY=VALUE with VALUE a TOML value or a bare word")
        out[key] = parse_set_value(text.strip(), None if target is None else key_hint(target, key))
    return out


class FieldDoc(NamedTuple):
    """One key of a table as the generated docs show it."""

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
    # a tuple's metadata range is checked on each element (see convert)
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

"""Old home of the strict loader, kept so that existing imports keep working; import from
:mod:`cavity_env.scene.strict` (the loader) and :mod:`cavity_env.scene` (``SceneError``) instead.

"Schema" in this house names the scene format (:mod:`cavity_env.scene.spec`, ``scenarios/README.md``);
this module only re-exports. Its loader functions raise :class:`SceneError` by default, as they did.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, TypeVar

from cavity_env.scene import strict
from cavity_env.scene.errors import SceneError
from cavity_env.scene.strict import (
    FieldDoc,
    describe_allowed,
    describe_range,
    field_docs,
    spec,
    table_class,
    type_name,
)

T = TypeVar("T")

__all__ = [
    "FieldDoc",
    "SceneError",
    "apply_overrides",
    "describe_allowed",
    "describe_range",
    "field_docs",
    "from_dict",
    "spec",
    "table_class",
    "type_name",
]


def from_dict(cls: type[T], data: Mapping[str, Any], *, source: str, table: str = "") -> T:
    """:func:`cavity_env.scene.strict.from_dict`, raising :class:`SceneError`."""
    return strict.from_dict(cls, data, source=source, table=table, error=SceneError)


def apply_overrides(data: dict[str, Any], overrides: Mapping[str, Any], *, source: str) -> dict[str, Any]:
    """:func:`cavity_env.scene.strict.apply_overrides`, raising :class:`SceneError`."""
    return strict.apply_overrides(data, overrides, source=source, error=SceneError)

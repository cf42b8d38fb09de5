"""numba's disk cache, made to notice a change in any file the kernels are compiled from.

numba checks a cached kernel against the source file of the function it was asked to compile only
(a content hash of that one file). The fused kernel in ``_core.py`` inlines code from ``_coupled.py``,
``_contact.py`` and ``_fpenv.py`` and constants of ``physics/contact.py``; an edit there left the old
machine code in the cache, silently (measured: a callee in another file changed, the caller kept its
cached result). The locators here take the place of numba's own for the functions of this package
(same places: ``NUMBA_CACHE_DIR``, else ``__pycache__`` beside the source, else the user-wide cache)
and stamp each cache with the hashes of every file in :data:`SOURCES`, so any edit to any of them
recompiles every kernel. Registered on import, before the kernel modules decorate anything.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from numba.core import caching

KERNELS_DIR = Path(__file__).resolve().parent
PURE_PYTHON = frozenset({"__init__.py", "_cache.py", "_notice.py"})
"""Files of the package that hold no compiled code (an edit there recompiles nothing)."""
SOURCES: tuple[Path, ...] = (
    *sorted(p for p in KERNELS_DIR.glob("*.py") if p.name not in PURE_PYTHON),
    KERNELS_DIR.parent / "contact.py",
)
"""Every file whose code or constants the compiled kernels can contain (a new file in the package
counts unless named in :data:`PURE_PYTHON`)."""


def sources_stamp(sources: tuple[Path, ...] | None = None) -> tuple[Any, ...]:
    """Content hashes of ``sources`` (default :data:`SOURCES`; numba's own hash, memoised on mtime and
    size)."""
    out = []
    for path in SOURCES if sources is None else sources:
        st = os.stat(path)
        out.append((path.name, caching._hash_source_file(str(path), st.st_mtime, st.st_size)))
    return tuple(out)


class _KernelSources:
    """Mixin: only for functions defined in this package; stamped with every kernel source."""

    @classmethod
    def from_function(cls, py_func: Any, py_file: str) -> Any:
        if Path(py_file).resolve().parent != KERNELS_DIR:
            return None
        return super().from_function(py_func, py_file)  # type: ignore[misc]

    def get_source_stamp(self) -> tuple[Any, ...]:
        return sources_stamp()


class KernelUserProvidedLocator(_KernelSources, caching.UserProvidedCacheLocator):
    """``NUMBA_CACHE_DIR``, when set."""


class KernelInTreeLocator(_KernelSources, caching.InTreeCacheLocator):
    """``__pycache__`` beside the source, when writable."""


class KernelUserWideLocator(_KernelSources, caching.UserWideCacheLocator):
    """The user-wide cache directory, otherwise."""


LOCATORS = (KernelUserProvidedLocator, KernelInTreeLocator, KernelUserWideLocator)


def register() -> None:
    """Put the kernel locators first in numba's list (once)."""
    classes = caching.CacheImpl._locator_classes
    if classes[: len(LOCATORS)] != list(LOCATORS):
        classes[0:0] = list(LOCATORS)


register()

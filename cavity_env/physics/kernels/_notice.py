"""The one-line notice on stderr when a first call in this process is about to compile a kernel.

Cold compilation of the fused kernels takes up to a minute on a small machine, during which nothing
else is printed; a user who sees no output cannot tell a compile from a hang. So, before a kernel
call, :func:`notify_compile` asks numba whether that call will compile: whether the dispatcher
already holds the argument types' specialisation in this process (``Dispatcher.overloads``), and if
not, whether its on-disk cache (``cache=True``) has an entry for them (the cache's own index, read
the way its loader reads it: same key, same staleness check against the source file). Only a call
that has neither prints :data:`MESSAGE`, at most once per process. Each distinct call shape (the
caller's ``key``: dtype, layout, ...) is looked at once, so the steady state costs one set lookup.

numba's cache internals are not public API: if reading them fails, the notice is skipped (silence,
never a false claim), and ``tests/physics/test_contact_sim.py`` checks it against the installed numba.
"""

from __future__ import annotations

import sys
from collections.abc import Hashable
from typing import Any

MESSAGE = "cavity-env: compiling the numba kernels (first use: up to a minute; cached on disk afterwards)"

_state: dict[str, Any] = {"printed": False, "seen": set()}


def will_compile(dispatcher: Any, args: tuple[Any, ...]) -> bool | None:
    """Whether calling ``dispatcher(*args)`` compiles: False if the specialisation is in memory or in
    the disk cache, True if neither, None if numba's internals could not be read."""
    try:
        sig = tuple(dispatcher.typeof_pyval(a) for a in args)
        if sig in dispatcher.overloads:
            return False
        cache = dispatcher._cache
        impl = getattr(cache, "_impl", None)
        if impl is None:  # a NullCache: cache=False, so it compiles
            return True
        key = cache._index_key(sig, dispatcher.targetctx.codegen())
        return key not in cache._cache_file._load_index()
    except Exception:  # numba internals moved: say nothing rather than guess
        return None


def notify_compile(dispatcher: Any, args: tuple[Any, ...], key: Hashable) -> None:
    """Print :data:`MESSAGE` to stderr (once per process) if ``dispatcher(*args)`` is about to compile.

    ``key`` names the call's shape for the caller (e.g. dtype and layout): each (dispatcher, key) is
    checked once, so later calls pay a set lookup only.
    """
    if _state["printed"]:
        return
    seen: set[Any] = _state["seen"]
    tag = (id(dispatcher), key)
    if tag in seen:
        return
    seen.add(tag)
    if will_compile(dispatcher, args):
        _state["printed"] = True
        print(MESSAGE, file=sys.stderr, flush=True)


def already_said() -> None:
    """Count the notice as printed: a caller that announces compilation itself (``cavity-env warmup``)."""
    _state["printed"] = True

"""Where a native step's time goes, by layer of the package (public entry points only).

One episode of the native vector env through its public ``step`` under cProfile; each function's own
time is charged to the layer of the file that defines it (``cavity_env/physics/``, ``cavity_env/envs/``,
...), and a builtin's (a NumPy ufunc, a compiled kernel's dispatch) to the layers of its callers. No
function is named, so renaming or moving code inside a layer does not change what is measured.
"""

from __future__ import annotations

import cProfile
import pstats
from collections import defaultdict
from pathlib import PurePath
from typing import Any

import numpy as np

from benchmarks.envs.runners import SceneInfo, native

LAYERS = (
    (("cavity_env", "physics"), "physics layer (simulator, kernels, inspection)"),
    (("cavity_env", "envs"), "envs layer (task, batch core, vector env)"),
    (("cavity_env",), "other cavity_env layers"),
    (("numpy",), "NumPy's Python code"),
    (("gymnasium",), "Gymnasium"),
)
"""(path parts, label) in matching order; the first whose parts appear in a file's path wins."""

OTHER = "the rest (interpreter, other libraries)"


def layer_of(file: str) -> str:
    """The label of the layer a source file belongs to."""
    parts = PurePath(file).parts
    for key, label in LAYERS:
        for i in range(len(parts) - len(key) + 1):
            if parts[i : i + len(key)] == key:
                return label
    return OTHER


def layer_shares(stats: dict[Any, Any]) -> dict[str, float]:
    """Shares of the total own time by layer, from ``pstats.Stats.stats``.

    ``stats`` maps ``(file, line, name)`` to ``(cc, nc, tottime, cumtime, callers)`` where ``callers``
    maps each caller's key to the ``(cc, nc, tottime, cumtime)`` of the calls it made; builtins have
    the file ``"~"``.
    """
    own: dict[str, float] = defaultdict(float)
    for (file, _, _), (_, _, tottime, _, callers) in stats.items():
        if file != "~":
            own[layer_of(file)] += tottime
            continue
        charged = sum(c[2] for c in callers.values())
        for (caller_file, _, _), c in callers.items():
            if charged > 0:
                own[OTHER if caller_file == "~" else layer_of(caller_file)] += tottime * c[2] / charged
        if charged == 0:
            own[OTHER] += tottime
    total = sum(own.values()) or 1.0
    order = [label for _, label in LAYERS] + [OTHER]
    return {label: own[label] / total for label in order if own.get(label)}


def profile_native(info: SceneInfo, n: int = 64) -> dict[str, float]:
    """Shares of one native episode's time (its autoresets included) by layer."""
    runner = native(info.name, n)
    actions = (
        np.random.default_rng(0).uniform(-1.0, 1.0, (info.max_steps, n, info.action_dim)).astype(np.float32)
    )
    runner.reset()
    for a in actions:  # warm-up
        runner.step(a)
    runner.reset()
    profiler = cProfile.Profile()
    profiler.enable()
    for a in actions:
        runner.step(a)
    profiler.disable()
    runner.close()
    stats: Any = getattr(pstats.Stats(profiler), "stats")  # noqa: B009  (untyped in typeshed)
    return layer_shares(stats)

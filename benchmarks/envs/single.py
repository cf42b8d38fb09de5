"""The single-env study: one ``CavityReach-v0`` env stepped with random actions, per scenario.

Each scenario's env is built and warmed up, then ``rounds`` interleaved rounds each time ``episodes``
whole episodes of every scenario in turn (resets on episode end inside the timed window, as a training
loop pays them); the table gives the best round's wall and CPU rates and the median round's.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from benchmarks.common import markdown_table
from benchmarks.envs.measure import Row, build, measure
from benchmarks.envs.runners import SceneInfo

SCENARIOS = ("sphere", "stomach")
"""The default scene and the organ-like one."""


def run_single(infos: Sequence[SceneInfo], rounds: int, episodes: int) -> list[Row]:
    """The single env on each scene: ``rounds`` interleaved rounds of ``episodes`` episodes each."""
    return measure([build(info, "single", 1, episodes) for info in infos], rounds)


def single_table(rows: Sequence[Row], infos: Mapping[str, SceneInfo]) -> list[str]:
    """The Markdown table of the single-env study."""
    body = []
    for r in rows:
        info = infos[r.scenario]
        body.append(
            (
                r.scenario,
                info.n_vertices,
                f"{info.max_steps} x {info.substeps} {info.integrator} ({info.dtype}),"
                f" settle {info.settle_steps} ({info.settle_dtype})",
                f"{r.best_env_steps_per_s:,.0f}",
                f"{r.median_env_steps_per_s:,.0f}",
                f"{r.cpu_env_steps_per_s:,.0f}",
                f"{1e3 / r.best_env_steps_per_s:.3f}",
                f"{1e3 / r.cpu_env_steps_per_s:.3f}",
                f"{r.repeats} x {r.env_steps // max(r.repeats, 1)}",
            )
        )
    header = (
        "scene",
        "vertices",
        "episode: steps x substeps, reset settle steps",
        "steps/s (best round)",
        "steps/s (median round)",
        "steps per CPU s (best round)",
        "ms per step (wall)",
        "CPU ms per step",
        "rounds x steps",
    )
    return list(markdown_table(header, body))

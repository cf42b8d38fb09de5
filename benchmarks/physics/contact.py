"""What contact costs per substep: the stomach without contact, with two tools clear of it, pressed into
it (held, and sliding), and lying on a support plane, side by side in one run.

Run from the repository root::

    python -m benchmarks.physics.contact          # ~1 min; benchmarks/results/physics_contact.{md,csv}
    python -m benchmarks.physics.contact --quick  # seconds: short rounds, a temporary folder

The scene is ``scenarios/stomach.toml`` (290 vertices, RK4 at its 1.5 ms step), one environment, the
fused kernel on one thread. Two sphere tools (radii 4 and 6 mm, the law below) sit over the front of the
stomach: 1 cm clear of it, or pushed 2 mm into its rest surface and held (the body settles against
them for 0.3 s before timing), or pushed in and sliding sideways at 2 cm/s. The support is a plane
1 mm into the back of the stomach (the side its pinned strip lies on). A far plane touches nothing: the
contact path's fixed cost. Every case times the same number of substeps from its settled state; the
cases run in interleaved rounds, each timed by the calling thread's CPU clock (the work itself on a
shared machine), and the best round counts. The model without contact runs the kernel specialisation
that has no contact code at all (checked here by its signature).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from benchmarks.common import (
    RESULTS,
    Trial,
    add_output_args,
    command_line,
    describe_machine,
    interleave,
    load_average,
    log,
    markdown_table,
    output_dir,
    write_csv,
    write_text,
)
from benchmarks.common.timing import THREAD_CPU
from cavity_env.physics import Control, Model, Simulator, State, kernels
from cavity_env.physics.contact import ContactLaw, Planes, Tools
from cavity_env.physics.kernels import _core
from cavity_env.scene import build_scene, load_scene

LAW = ContactLaw(2e3, damping=0.5, friction=0.3, slip_velocity=0.05)
"""The tools' and the support's law: ~0.1 N at 1.7 mm, with friction."""
RADII = (0.004, 0.006)
"""Tool radii, m."""
TARGET = 1.30
"""Pressed cost over the cost without contact that the contact code aims at."""


@dataclass(frozen=True)
class Case:
    """One row: a model, its tool poses (None without tools) and their velocity."""

    name: str
    model: Model
    tips: np.ndarray | None
    velocity: np.ndarray | None


def cases() -> tuple[list[Case], float]:
    """The cases and the scene's step."""
    built = build_scene(load_scene("stomach"))
    base, dt = built.model, built.scene.simulation.dt_s
    x0 = base.rest_positions.astype(np.float64)
    centre = x0.mean(axis=0)
    front = np.argsort(x0[:, 1])  # the front (-y) side, where the scene's probes press
    second = next(i for i in front[1:] if np.linalg.norm(x0[i] - x0[front[0]]) > 0.03)
    spots = [int(front[0]), int(second)]

    def tips(depth: float) -> np.ndarray:
        out = []
        for i, r in zip(spots, RADII, strict=True):
            n = x0[i] - centre
            n[0] = 0.0
            out.append(x0[i] + n / np.linalg.norm(n) * (r - depth))
        return np.stack(out)[None]

    tools = base.replace(tools=Tools.spheres(list(RADII), LAW))
    still = np.zeros((1, 2, 3))
    sliding = np.tile([0.02, 0.0, 0.0], (1, 2, 1))
    back = float(x0[:, 1].max())
    inward = np.array([[0.0, -1.0, 0.0]])
    support = Planes(np.array([[0.0, back - 0.001, 0.0]]), inward, LAW)
    far = Planes(np.array([[0.0, back + 1.0, 0.0]]), inward, LAW)
    return [
        Case("no contact", base, None, None),
        Case("2 tools, 1 cm clear", tools, tips(-0.01), still),
        Case("2 tools pressed 2 mm, held", tools, tips(0.002), still),
        Case("2 tools pressed 2 mm, sliding 2 cm/s", tools, tips(0.002), sliding),
        Case("support plane (1 mm into the back)", base.replace(planes=support), None, None),
        Case("plane touching nothing", base.replace(planes=far), None, None),
    ], dt


def _trial(case: Case, dt: float, substeps: int) -> tuple[Trial, dict[str, float]]:
    """A timed run of ``substeps`` kernel substeps from the case's settled state, and what it touches."""
    sim = Simulator(case.model, dt_s=dt, backend="numba")
    prepared = sim.prepared
    state = case.model.state(1)
    x, v = np.ascontiguousarray(state.x, np.float64), np.ascontiguousarray(state.v, np.float64)
    kw: dict[str, Any] = {}
    held: dict[str, Any] = {}
    if case.tips is not None and case.velocity is not None:
        kw = {"tool_position": case.tips, "tool_velocity": case.velocity}
        held = {**kw, "tool_velocity": np.zeros_like(case.velocity)}
    settle = round(0.3 / dt)
    kernels.advance(prepared, x, v, None, dt, settle, "rk4", **held)  # settle against the held tools
    x0, v0 = x.copy(), v.copy()
    info: dict[str, float] = {"vertices": case.model.n_vertices}
    if case.tips is not None:
        sensed = sim.sense(State(x=x0, v=v0), Control(**kw))
        info["penetration_mm"] = float(np.max(sensed.penetration)) * 1e3
        info["tool_force_n"] = float(np.sum(np.linalg.norm(sensed.tool_force, axis=-1)))

    def run() -> None:
        xs, vs = x0.copy(), v0.copy()
        kernels.advance(prepared, xs, vs, None, dt, substeps, "rk4", **kw)

    run()  # compiled, and warm
    return Trial(run, units=substeps), info


def main(argv: Sequence[str] | None = None) -> int:
    """Measure, print, and write ``physics_contact.md`` and ``physics_contact.csv``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="python -m benchmarks.physics.contact", description=__doc__)
    add_output_args(parser, RESULTS, "short rounds (seconds)")
    args = parser.parse_args(argv)
    load_start = load_average()
    out = output_dir(args, RESULTS, "physics_contact")
    substeps, rounds = (200, 3) if args.quick else (2000, 25)
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        all_cases, dt = cases()
        trials, infos = [], []
        for case in all_cases:
            log(f"contact cost: {case.name}")
            trial, info = _trial(case, dt, substeps)
            trials.append(trial)
            infos.append(info)
        if not any(sig[-1] == numba.types.none for sig in _core.run_serial.signatures):
            raise AssertionError("the model without contact did not run the kernel without contact code")
        timings = interleave(trials, rounds, cpu_clock=THREAD_CPU)
    finally:
        numba.set_num_threads(threads)
    base = timings[0].cpu_s
    rows: list[dict[str, Any]] = []
    for case, timing, info in zip(all_cases, timings, infos, strict=True):
        rows.append(
            {
                "case": case.name,
                "vertices": int(info["vertices"]),
                "cpu_us_per_substep": timing.cpu_s * 1e6,
                "wall_us_per_substep": timing.best_s * 1e6,
                "over_no_contact": timing.cpu_s / base,
                "penetration_mm": info.get("penetration_mm", float("nan")),
                "tool_force_n": info.get("tool_force_n", float("nan")),
            }
        )
    pressed = float(rows[2]["over_no_contact"])
    verdict = "met" if pressed <= TARGET else "missed"
    table = markdown_table(
        [
            "case",
            "CPU us/substep",
            "wall us/substep",
            "x no contact",
            "deepest penetration",
            "force on tools",
        ],
        [
            [
                r["case"],
                f"{r['cpu_us_per_substep']:.1f}",
                f"{r['wall_us_per_substep']:.1f}",
                f"{r['over_no_contact']:.3f}",
                "-" if np.isnan(r["penetration_mm"]) else f"{r['penetration_mm']:.2f} mm",
                "-" if np.isnan(r["tool_force_n"]) else f"{r['tool_force_n']:.3f} N",
            ]
            for r in rows
        ],
    )
    text = "\n".join(
        [
            "# Contact cost per substep",
            "",
            f"Command: `{command_line('benchmarks.physics.contact', argv)}`  ",
            f"Machine: {describe_machine(load_start)}.",
            "",
            f"Stomach scene ({rows[0]['vertices']} vertices), RK4 at dt = {dt * 1e3:g} ms, one environment,"
            f" one thread; {substeps} substeps per timed run, best of {rounds} interleaved rounds (thread CPU"
            " time; wall time beside it). Law: k = 2e3 N/m^1.5, exponent 1.5, damping 0.5 s/m, friction"
            " 0.3, slip velocity 0.05 m/s; tools of 4 and 6 mm radius.",
            "",
            *table,
            "",
            f"Target: two pressed tools cost at most {TARGET:.2f}x the substep without contact:"
            f" {pressed:.3f}x, {verdict}.",
            "",
        ]
    )
    print(text)
    write_text(out / "physics_contact.md", text)
    write_csv(out / "physics_contact.csv", rows, list(rows[0]), decimals=4)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

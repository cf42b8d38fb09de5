"""Speed against accuracy with contact: contact stiffness x step x integrator, on a tool press.

Run from the repository root::

    python -m benchmarks.tradeoff.contact          # ~2 min; benchmarks/results/tradeoff_contact.*
    python -m benchmarks.tradeoff.contact --quick  # seconds: one stiffness, two steps, a temporary folder

Workload: the 162-vertex sphere of the paper's material (r = 5 cm, 0.1 kg, base pinned) and one sphere
tool (radius 5 mm) that starts 1 mm above the top and moves straight down at 2 cm/s for 0.3 s (5 mm
into the rest surface), the body deforming under it. Each run samples every 5 ms: the tool's
penetration and the contact force on it (:meth:`Simulator.sense`). The reference is RK4 at 1/16 of
its stable-step estimate (which includes the contact stiffness) with the stiff law; every step divides
the sample period, so all runs are compared at the same instants. *Penetration error*: the largest
difference of penetration from the reference's, over the reference's deepest penetration; *force
error*: the largest difference of the force vector, over the reference's largest force. Cost: CPU
seconds of stepping per simulated second (one environment, one thread). A friction side table gives the
stable-step estimates of the regularised Coulomb friction (the damper ``mu f_n / v_eps``).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numba
import numpy as np

from benchmarks.common import (
    RESULTS,
    add_output_args,
    command_line,
    describe_machine,
    fmt_result,
    load_average,
    log,
    markdown_table,
    output_dir,
    write_csv,
    write_text,
)
from cavity_env.physics import Control, Model, Simulator, State, guard, stable_dt
from cavity_env.physics.contact import ContactLaw, Tools
from cavity_env.scene import build_scene, load_scene

STIFFNESS = {"soft": 5e2, "medium": 5e3, "stiff": 5e4}
"""Tool law stiffness k of each level, N/m^1.5 (exponent 1.5, damping 0.5 s/m, no friction)."""
FRACTIONS = (1.0, 0.9, 0.5, 0.25, 0.1)
"""Physics steps as fractions of each integrator's own estimate for the contact model."""
INTEGRATORS = ("explicit_euler", "semi_implicit_euler", "rk4")
RADIUS_M = 0.005
SPEED_M_S = 0.02
DURATION_S = 0.3
SAMPLE_S = 0.005
REF_FRACTION = 1 / 16
FRICTION = ((0.0, 1e-3), (0.3, 0.5), (0.3, 0.05), (0.3, 0.005))
"""(mu, v_eps) pairs of the friction side table."""


@dataclass(frozen=True)
class Run:
    """One run's samples: penetration (S,), m, and force on the tool (S, 3), N; None if it diverged."""

    penetration: np.ndarray | None
    force: np.ndarray | None
    cpu_s: float
    dt_s: float


def sphere() -> tuple[Model, np.ndarray]:
    """The press_sphere scene's model (no press) and the tool's start tip over its top."""
    model = build_scene(load_scene("press_sphere")).model
    top = float(model.rest_positions[:, 2].max())
    return model, np.array([0.0, 0.0, top + RADIUS_M + 0.001])


def law(k: float, mu: float = 0.0, slip: float = 1e-3) -> ContactLaw:
    """The study's law at stiffness ``k``."""
    return ContactLaw(k, exponent=1.5, damping=0.5, friction=mu, slip_velocity=slip)


def step_for(estimate: float, fraction: float) -> float:
    """The longest step within ``fraction`` of the estimate that divides the sample period."""
    return SAMPLE_S / math.ceil(SAMPLE_S / (fraction * estimate) * (1 - 1e-12))


def run(model: Model, tip0: np.ndarray, integrator: str, dt: float, duration: float) -> Run:
    """The press at step ``dt``, sampled every :data:`SAMPLE_S`."""
    sim = Simulator(model, dt_s=dt, integrator=integrator, backend="numba")
    per = round(SAMPLE_S / dt)
    velocity = np.array([[[0.0, 0.0, -SPEED_M_S]]])
    state = model.state(1)
    n = round(duration / SAMPLE_S)
    pen, force = np.zeros(n), np.zeros((n, 3))
    cpu = 0.0
    for k in range(n):
        control = Control(
            tool_position=(tip0 + k * SAMPLE_S * velocity[0, 0])[None, None], tool_velocity=velocity
        )
        c0 = time.thread_time()
        state = sim.advance(state, control, substeps=per)
        cpu += time.thread_time() - c0
        if bool(guard.unstable_mask(model, state.x, state.v)[0]):
            return Run(None, None, cpu, dt)
        after = Control(
            tool_position=(tip0 + (k + 1) * SAMPLE_S * velocity[0, 0])[None, None], tool_velocity=velocity
        )
        sensed = sim.sense(State(x=state.x, v=state.v), after)
        pen[k], force[k] = sensed.penetration[0, 0], sensed.tool_force[0, 0]
    return Run(pen, force, cpu, dt)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the grid, print the tables, write CSV, Markdown and the plot."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="python -m benchmarks.tradeoff.contact", description=__doc__)
    add_output_args(parser, RESULTS, "one stiffness, two steps, 0.05 s (seconds)")
    args = parser.parse_args(argv)
    load_start = load_average()
    out = output_dir(args, RESULTS, "tradeoff_contact")
    levels = {"medium": STIFFNESS["medium"]} if args.quick else STIFFNESS
    fractions = (1.0, 0.25) if args.quick else FRACTIONS
    duration = 0.05 if args.quick else DURATION_S
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    base, tip0 = sphere()
    rows: list[dict[str, Any]] = []
    try:
        for level, k in levels.items():
            model = base.replace(tools=Tools.spheres([RADIUS_M], law(k)))
            ref_dt = step_for(stable_dt(model, "rk4"), REF_FRACTION)
            log(f"contact tradeoff {level}: reference rk4 dt = {ref_dt:.3g} s")
            ref = run(model, tip0, "rk4", ref_dt, duration)
            assert ref.penetration is not None and ref.force is not None
            pen_scale = float(np.max(ref.penetration))
            f_scale = float(np.max(np.linalg.norm(ref.force, axis=1)))
            for integrator in INTEGRATORS:
                estimate = stable_dt(model, integrator)
                for fraction in fractions:
                    dt = step_for(estimate, fraction)
                    log(f"  {integrator} {fraction:g} x estimate: dt = {dt:.3g} s")
                    r = run(model, tip0, integrator, dt, duration)
                    pen_err = f_err = deepest = math.inf
                    if r.penetration is not None and r.force is not None:
                        pen_err = float(np.max(np.abs(r.penetration - ref.penetration)))
                        f_err = float(np.max(np.linalg.norm(r.force - ref.force, axis=1)))
                        deepest = float(np.max(r.penetration)) * 1e3
                    rows.append(
                        {
                            "stiffness": level,
                            "k": k,
                            "integrator": integrator,
                            "fraction": fraction,
                            "dt_s": dt,
                            "estimate_s": estimate,
                            "max_penetration_mm": deepest,
                            "ref_penetration_mm": pen_scale * 1e3,
                            "penetration_error": pen_err / pen_scale,
                            "force_error": f_err / f_scale,
                            "ref_force_n": f_scale,
                            "cpu_cost_s_per_sim_s": r.cpu_s / duration,
                        }
                    )
    finally:
        numba.set_num_threads(threads)
    friction = []
    for mu, slip in FRICTION:
        m = base.replace(tools=Tools.spheres([RADIUS_M], law(STIFFNESS["medium"], mu, slip)))
        friction.append([f"{mu:g}", f"{slip:g}", *(f"{stable_dt(m, i) * 1e3:.3g} ms" for i in INTEGRATORS)])
    text = report(rows, friction, command_line("benchmarks.tradeoff.contact", argv), load_start, duration)
    print(text)
    write_text(out / "tradeoff_contact.md", text)
    write_csv(out / "tradeoff_contact.csv", rows, list(rows[0]), decimals=9)
    plot(out / "tradeoff_contact.png", rows)
    return 0


def report(
    rows: list[dict[str, Any]], friction: list[list[str]], command: str, load: Any, duration: float
) -> str:
    """The Markdown tables."""
    table = markdown_table(
        [
            "stiffness k",
            "integrator",
            "step",
            "deepest penetration",
            "penetration error",
            "force error",
            "CPU s/s",
        ],
        [
            [
                f"{r['stiffness']} ({r['k']:g})",
                r["integrator"],
                f"{r['fraction']:g} x estimate ({r['dt_s'] * 1e3:.3g} ms)",
                f"{fmt_result(r['max_penetration_mm'])} mm (ref {r['ref_penetration_mm']:.3g})",
                fmt_result(r["penetration_error"]),
                fmt_result(r["force_error"]),
                fmt_result(r["cpu_cost_s_per_sim_s"]),
            ]
            for r in rows
        ],
    )
    return "\n".join(
        [
            "# Speed against accuracy with contact",
            "",
            f"Command: `{command}`  ",
            f"Machine: {describe_machine(load)}.",
            "",
            "A 5 mm sphere tool driven 2 cm/s into the top of the pinned 162-vertex sphere for"
            f" {duration:g} s; errors against RK4 at 1/16 of its estimate, relative to the reference's"
            " deepest penetration and largest force; 'diverged': flagged by the guard. Steps are fractions"
            " of each integrator's own stable-step estimate for the contact model (contact stiffness in).",
            "",
            *table,
            "",
            "## Friction and the step",
            "",
            "Stable-step estimates with the medium law and regularised Coulomb friction (mu, slip velocity"
            " v_eps): the friction is a damper of rate mu f_n / v_eps at zero slip, so a small v_eps forces"
            " a short step.",
            "",
            *markdown_table(["mu", "v_eps (m/s)", *INTEGRATORS], friction),
            "",
        ]
    )


def plot(path: Path, rows: list[dict[str, Any]]) -> None:
    """Force error against cost, one curve per integrator and stiffness."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from benchmarks.tradeoff.plot import COLORS

    styles = {"soft": ":", "medium": "--", "stiff": "-"}
    fig, ax = plt.subplots(figsize=(7, 5))
    for level in styles:
        for integrator in INTEGRATORS:
            pts = sorted(
                (r["cpu_cost_s_per_sim_s"], max(r["force_error"], 1e-16))
                for r in rows
                if r["stiffness"] == level
                and r["integrator"] == integrator
                and math.isfinite(r["force_error"])
            )
            if pts:
                ax.plot(
                    *zip(*pts, strict=True),
                    styles[level],
                    marker="o",
                    markersize=3,
                    color=COLORS[integrator],
                    label=f"{integrator}, {level}",
                )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("cost: CPU s per simulated s")
    ax.set_ylabel("contact force error / largest force")
    ax.set_title("Tool press: force error against cost (diverged runs omitted)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())

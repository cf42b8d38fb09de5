"""The physics results: targets, the kernel table, integrators without a kernel, MuJoCo, side studies."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numba

from benchmarks.common import markdown_section, markdown_table, write_csv
from benchmarks.physics.cases import Row
from benchmarks.physics.measure import NUMPY_ONLY, Measured

TARGET_RK4_US = 25.0
"""One RK4 step, 642 vertices, B = 1, us."""

TARGET_BATCH_RATE = 80_000.0
"""env-substeps/s, RK4, 642 vertices, B = 64."""

ONE_THREAD = "B = 64 on 1 thread, per environment"
"""The side study the batch target is read against."""


def find(rows: list[Row], **key: Any) -> Row | None:
    """The first row whose fields equal ``key``."""
    return next((r for r in rows if all(getattr(r, k) == v for k, v in key.items())), None)


def _verdict(value: float, target: float, higher_is_better: bool) -> str:
    ratio = value / target if higher_is_better else target / value
    return "met" if ratio >= 1.0 else f"missed by {1.0 / ratio:.2f}x"


def targets(rows: list[Row], side: dict[str, float]) -> list[str]:
    """The targets with wall and CPU measurements and verdicts (those the run has rows for)."""
    threads = numba.get_num_threads()
    lines = [
        "## Targets",
        "",
        "Wall time is what the targets name; on this shared machine it is inflated by the other jobs (see "
        "the load above), so the CPU time of the (single) computing thread is given beside it.",
        "",
        "| target | wall clock | CPU time | verdict (wall / CPU) |",
        "|---|---|---|---|",
    ]
    rk4 = find(rows, backend="numba", integrator="rk4", dtype="float64", vertices=642, batch=1)
    if rk4:
        lines.append(
            f"| one RK4 step, 642 vertices, B = 1: <= {TARGET_RK4_US:.0f} us | {rk4.best_us:.1f} us | "
            f"{rk4.cpu_us:.1f} us | {_verdict(rk4.best_us, TARGET_RK4_US, False)} / "
            f"{_verdict(rk4.cpu_us, TARGET_RK4_US, False)} |"
        )
    b64 = find(rows, backend="numba", integrator="rk4", dtype="float64", vertices=642, batch=64)
    per_env = side.get(ONE_THREAD)
    if b64 and per_env:
        one = 1e6 / per_env
        lines.append(
            f"| RK4, 642 vertices, B = 64, {threads} threads: >= 80,000 env-substeps/s | "
            f"{b64.env_steps_per_s:,.0f} | one thread {one:,.0f}; x {threads} = {one * threads:,.0f} | "
            f"{_verdict(b64.env_steps_per_s, TARGET_BATCH_RATE, True)} / "
            f"{_verdict(one * threads, TARGET_BATCH_RATE, True)} |"
        )
    ones = [r for r in rows if (r.backend, r.integrator, r.dtype, r.batch) == ("numba", "rk4", "float64", 1)]
    if len(ones) >= 2:
        cells, verdicts = [], []
        for key in ("best_us", "cpu_us"):
            per = {r.vertices: getattr(r, key) / r.vertices for r in ones}
            ns = sorted(per)
            slope = math.log(per[ns[-1]] * ns[-1] / (per[ns[0]] * ns[0])) / math.log(ns[-1] / ns[0])
            text = ", ".join(f"{n}: {per[n] * 1e3:.0f}" for n in ns)
            cells.append(f"ns per vertex {text}; t ~ N^{slope:.2f}")
            verdicts.append("met" if slope <= 1.1 else f"missed (N^{slope:.2f})")
        lines.append(
            f"| cost linear in vertices (RK4, B = 1) | {cells[0]} | {cells[1]} | {' / '.join(verdicts)} |"
        )
    return [*lines, ""]


def kernel_table(measured: Measured) -> list[str]:
    """Kernel against the NumPy reference, float32 beside float64."""
    rows = measured.rows
    table = []
    for r in rows:
        if r.backend != "numba" or r.dtype != "float64":
            continue
        key = {"integrator": r.integrator, "vertices": r.vertices, "batch": r.batch}
        f32 = find(rows, backend="numba", dtype="float32", **key)
        ref = find(rows, backend="numpy", **key)
        stable = "yes" if measured.stable_1ms.get((r.vertices, r.integrator)) else "no"
        f32_us = f32.best_us if f32 else math.nan
        ref_us = ref.best_us if ref else math.nan
        table.append(
            (
                r.vertices,
                r.batch,
                r.integrator,
                r.layout,
                f"{r.best_us:.1f}",
                f"{r.cpu_us:.1f}",
                f"{r.env_steps_per_s:,.0f}",
                f"{r.rtf_1ms:.1f}",
                stable,
                f"{f32_us:.1f}",
                f"{r.best_us / f32_us:.2f}",
                f"{ref_us:.0f}",
                f"{ref_us / r.best_us:.1f}x",
            )
        )
    header = (
        "vertices | batch | integrator | layout | kernel us/step | CPU us/step | env-steps/s | RTF @ 1 ms"
        " | 1 ms stable | kernel f32 us/step | f64 / f32 | NumPy us/step | kernel speed-up"
    ).split(" | ")
    return markdown_section("Kernel against the NumPy reference (float64 unless marked)", header, table)


def numpy_only_table(measured: Measured) -> list[str]:
    """Integrators without a kernel, at dt = 1 ms."""
    others = [r for r in measured.rows if r.backend == "numpy" and r.integrator in NUMPY_ONLY]
    if not others:
        return []
    table = []
    for r in others:
        flag = measured.stable_1ms.get((r.vertices, r.integrator))
        stable = "adaptive" if flag is None else "yes" if flag else "no"
        table.append(
            (
                r.vertices,
                r.batch,
                r.integrator,
                f"{r.best_us:.0f}",
                f"{r.env_steps_per_s:,.1f}",
                f"{r.rtf_1ms:.3f}",
                stable,
                r.note,
            )
        )
    header = (
        "vertices",
        "batch",
        "integrator",
        "us/step",
        "env-steps/s",
        "RTF @ 1 ms",
        "1 ms stable",
        "note",
    )
    return markdown_section("Integrators without a kernel (NumPy, dt = 1 ms, default options)", header, table)


def mujoco_table(measured: Measured) -> list[str]:
    """MuJoCo against the kernel at B = 1, same mesh and step."""
    title = "## MuJoCo, the same mesh as flexcomp edge springs, one environment"
    if not measured.mujoco:
        return [title, "", "Not measured: MuJoCo is not importable (`pip install 'cavity-env[bench]'`).", ""]
    table = []
    for r in (r for r in measured.rows if r.backend == "mujoco"):
        ours_name = "semi_implicit_euler" if r.integrator == "euler" else "rk4"
        ours = find(
            measured.rows,
            backend="numba",
            integrator=ours_name,
            dtype="float64",
            vertices=r.vertices,
            batch=1,
        )
        ours_us = ours.best_us if ours else math.nan
        table.append(
            (
                r.vertices,
                r.integrator,
                f"{r.dt_s:.2g}",
                f"{r.best_us:.1f}",
                f"{ours_us:.1f} ({ours_name})",
                f"{r.best_us / ours_us:.1f}x",
                r.note,
            )
        )
    header = (
        "vertices | MuJoCo integrator | dt s | MuJoCo us/step"
        " | kernel us/step (B = 1) | kernel speed-up | note"
    ).split(" | ")
    return [
        title,
        "",
        *markdown_table(header, table),
        "",
        "MuJoCo's Euler is semi-implicit with implicit joint damping: set against our semi-implicit Euler.",
        "",
    ]


def report(
    measured: Measured,
    side: dict[str, float],
    side_vertices: int,
    compile_s: dict[str, float],
    head: list[str],
) -> str:
    """The Markdown results."""
    lines = [*head, *targets(measured.rows, side), "## Compile (first kernel calls in a fresh process)", ""]
    if "cold" in compile_s:
        lines += [
            f"float64 + float32, scalar (B = 1, 5) and lanes (B = 64) layouts: cold (empty numba cache) "
            f"{compile_s['cold']:.1f} s, from the disk cache {compile_s['cached']:.2f} s.",
            "",
        ]
    elif compile_s:
        lines += [f"float64, B = 1, from the disk cache {compile_s['cached']:.2f} s (cold not measured).", ""]
    else:
        lines += ["Not measured in this run.", ""]
    lines += kernel_table(measured)
    if measured.skipped:
        lines += [
            f"Not registered when this ran (measured once they are): {', '.join(measured.skipped)}.",
            "",
        ]
    lines += numpy_only_table(measured)
    lines += mujoco_table(measured)
    if side:
        lines += [
            f"## Denormals, call overhead, one thread ({side_vertices} vertices, RK4, float64,"
            " CPU us per step)",
            "",
            *markdown_table(("case", "us"), ((k, f"{v:.1f}") for k, v in side.items())),
            "",
        ]
    return "\n".join(lines) + "\n"


CSV_FIELDS = (
    "backend",
    "integrator",
    "dtype",
    "vertices",
    "batch",
    "dt_s",
    "best_us_per_step",
    "median_us_per_step",
    "cpu_us_per_step",
    "env_steps_per_s",
    "rtf_at_1ms",
    "layout",
    "note",
)


def write_rows_csv(path: Path, rows: list[Row]) -> Path:
    """Every measured row."""
    return write_csv(
        path,
        (
            {
                "backend": r.backend,
                "integrator": r.integrator,
                "dtype": r.dtype,
                "vertices": r.vertices,
                "batch": r.batch,
                "dt_s": f"{r.dt_s:.6g}",
                "best_us_per_step": f"{r.best_us:.3f}",
                "median_us_per_step": f"{r.median_us:.3f}",
                "cpu_us_per_step": f"{r.cpu_us:.3f}",
                "env_steps_per_s": f"{r.env_steps_per_s:.1f}",
                "rtf_at_1ms": f"{r.rtf_1ms:.4f}",
                "layout": r.layout,
                "note": r.note,
            }
            for r in rows
        ),
        CSV_FIELDS,
    )

"""Physics speed on a device: the torch backend beside the numba kernel, env-substeps/s over the batch.

Run from the repository root::

    python -m benchmarks.physics.device --device cpu     # writes benchmarks/results/physics_device.md
    python -m benchmarks.physics.device --device cuda    # on a machine with a CUDA device
    python -m benchmarks.physics.device --quick          # seconds: 162 vertices, B = 1 and 4

The cavities and start states of :mod:`benchmarks.physics.cases` (icospheres of radius 5 cm, 0.1 kg,
the default material, 162 and 642 vertices), RK4 at dt = 1 ms with no contact. One env-substep is one
RK4 step of one environment; a measurement advances the whole batch by a number of steps sized to the
time budget (the best of several repeats; CUDA timings synchronise before reading the clock). The
numba kernel runs in the same process and run, on the CPU whatever ``--device`` is, so ratios are
side by side. The gradient section times a rollout forward and backward (``loss.backward()`` of the
final positions) with and without gradient checkpointing, and reports the bytes autograd keeps for
the backward pass (the saved tensors' storages; on CUDA also the peak allocated memory).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from benchmarks.common import (
    RESULTS,
    add_output_args,
    command_line,
    describe_machine,
    fmt_count,
    fmt_g,
    load_average,
    log,
    markdown_section,
    output_dir,
    sized_best_of,
    write_csv,
    write_text,
)
from benchmarks.physics.cases import kernel_runner, sphere, start_state

DT = 1e-3
"""The step, s (RK4 is stable at it on both meshes)."""
FULL_BATCHES = (1, 16, 256, 1024, 4096, 16384)
QUICK_BATCHES = (1, 4)
GPU_TARGET = 1_000_000
"""env-substeps/s at 162 vertices that the torch backend aims at on one GPU."""


@dataclass(frozen=True)
class Grid:
    """What one run measures."""

    subdivisions: tuple[int, ...]
    batches: tuple[int, ...]
    budget_s: float
    repeats: int
    max_torch_batch: dict[int, int]
    """Largest batch the torch backend is timed at, per subdivision (CPU runs get shortened)."""
    grad_batch: int
    grad_periods: int
    grad_substeps: int


@dataclass
class Row:
    """One measurement."""

    backend: str
    device: str
    dtype: str
    vertices: int
    batch: int
    steps: int
    best_s_per_step: float

    @property
    def env_substeps_per_s(self) -> float:
        """Environment-substeps per second of wall time (best repeat)."""
        return self.batch / self.best_s_per_step


def _torch_runner(subdivisions: int, batch: int, device: str, dtype: str) -> Callable[[int], None]:
    import torch

    from cavity_env.physics.torch_backend import TorchModel, advance

    model = sphere(subdivisions, dtype)
    tm = TorchModel.from_model(model, device)
    x0, v0 = (torch.tensor(a, device=tm.device) for a in start_state(model, batch))

    def run(steps: int) -> None:
        with torch.no_grad():
            x, _ = advance(tm, x0, v0, DT, steps)
        if tm.device.type == "cuda":
            torch.cuda.synchronize()
        assert bool(torch.isfinite(x[0, 0, 0]))

    return run


def measure(grid: Grid, device: str, dtype: str) -> list[Row]:
    """Every (mesh, batch) on the numba kernel (CPU) and on torch (``device``)."""
    rows: list[Row] = []
    for sub in grid.subdivisions:
        model = sphere(sub, dtype)
        for batch in grid.batches:
            runners: list[tuple[str, str, Callable[[int], None]]] = [
                ("numba", "cpu", kernel_runner(model, batch, "rk4", DT))
            ]
            if batch <= grid.max_torch_batch[sub]:
                runners.append(("torch", device, _torch_runner(sub, batch, device, dtype)))
            for backend, dev, run in runners:
                run(1)  # untimed: compiles the kernel's layout for this batch (numba caches it)
                timing = sized_best_of(run, grid.budget_s, grid.repeats, slow_call_s=30.0, max_units=4096)
                steps = max(1, round(grid.budget_s / max(timing.best_s, 1e-12)))
                rows.append(Row(backend, dev, dtype, model.n_vertices, batch, steps, timing.best_s))
                rate = fmt_count(rows[-1].env_substeps_per_s)
                log(f"  {backend:5s} {model.n_vertices:4d} vertices B = {batch:5d}: {rate} /s")
    return rows


@dataclass
class GradRow:
    """One forward + backward rollout."""

    checkpoint_every: int | None
    saved_mb: float
    peak_cuda_mb: float
    wall_s: float
    substeps_per_s: float


def measure_gradients(grid: Grid, device: str, dtype: str) -> list[GradRow]:
    """A rollout of ``grad_periods`` x ``grad_substeps`` steps, 162 vertices, forward and backward."""
    import torch

    from cavity_env.physics.torch_backend import TorchModel, rollout

    model = sphere(2, dtype)
    tm = TorchModel.from_model(model, device)
    b, k, s = grid.grad_batch, grid.grad_periods, grid.grad_substeps
    x0, v0 = (torch.tensor(a, device=tm.device) for a in start_state(model, b))
    rng = np.random.default_rng(0)
    forces = torch.tensor(
        0.01 * rng.standard_normal((k, b, model.n_vertices, 3)), dtype=tm.dtype, device=tm.device
    )
    out: list[GradRow] = []
    warm = forces[:1].clone().requires_grad_(True)  # first calls import and set up checkpointing: untimed
    (rollout(tm, x0, v0, DT, 1, 1, f_ext=warm, checkpoint_every=1).x[-1] ** 2).sum().backward()
    for every in (None, s):
        f = forces.clone().requires_grad_(True)
        storages: dict[int, int] = {}

        def pack(t: torch.Tensor, storages: dict[int, int] = storages) -> torch.Tensor:
            storage = t.untyped_storage()
            storages[storage.data_ptr()] = storage.nbytes()
            return t

        if tm.device.type == "cuda":
            torch.cuda.synchronize()
            torch.cuda.reset_peak_memory_stats()
        t0 = time.perf_counter()
        with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
            result = rollout(tm, x0, v0, DT, s, k, f_ext=f, checkpoint_every=every)
            loss = (result.x[-1] ** 2).sum()
        loss.backward()
        if tm.device.type == "cuda":
            torch.cuda.synchronize()
        wall = time.perf_counter() - t0
        peak = torch.cuda.max_memory_allocated() / 1e6 if tm.device.type == "cuda" else math.nan
        assert f.grad is not None and bool(torch.all(torch.isfinite(f.grad)))
        out.append(GradRow(every, sum(storages.values()) / 1e6, peak, wall, b * k * s / wall))
        log(f"  gradients, checkpoint every {every}: {out[-1].saved_mb:.1f} MB saved, {wall:.2f} s")
    return out


def report(rows: list[Row], grads: list[GradRow], grid: Grid, device: str, head: list[str]) -> str:
    """The Markdown results."""
    lines = list(head)
    table = []
    for vertices in sorted({r.vertices for r in rows}):
        for batch in grid.batches:
            by = {r.backend: r for r in rows if r.vertices == vertices and r.batch == batch}
            numba, torch_row = by.get("numba"), by.get("torch")
            ratio = (
                torch_row.env_substeps_per_s / numba.env_substeps_per_s if numba and torch_row else math.nan
            )
            table.append(
                [
                    vertices,
                    batch,
                    fmt_count(numba.env_substeps_per_s) if numba else "-",
                    fmt_count(torch_row.env_substeps_per_s) if torch_row else "not timed",
                    fmt_g(ratio),
                ]
            )
    lines += markdown_section(
        f"RK4 env-substeps/s: numba kernel (CPU) and torch ({device})",
        ["vertices", "B", "numba", f"torch {device}", "torch / numba"],
        table,
    )
    b, k, s = grid.grad_batch, grid.grad_periods, grid.grad_substeps
    lines += markdown_section(
        f"Gradients: rollout of {k} periods x {s} RK4 steps, B = {b}, 162 vertices, forward + backward"
        f" ({device})",
        ["checkpoint every", "saved for backward (MB)", "CUDA peak (MB)", "wall (s)", "env-substeps/s"],
        [
            [
                "none" if g.checkpoint_every is None else f"{g.checkpoint_every} steps",
                fmt_g(g.saved_mb),
                fmt_g(g.peak_cuda_mb),
                fmt_g(g.wall_s),
                fmt_count(g.substeps_per_s),
            ]
            for g in grads
        ],
    )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Measure, print, and write ``physics_device.md`` and ``physics_device.csv``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.physics.device", description=__doc__.split("\n")[0]
    )
    add_output_args(parser, RESULTS, "162 vertices, B = 1 and 4, tiny budgets (seconds)")
    parser.add_argument("--device", default="cpu", help="torch device: cpu, cuda, cuda:1, ... (default cpu)")
    parser.add_argument(
        "--dtype", choices=("float64", "float32"), default="float64", help="precision (default float64)"
    )
    parser.add_argument(
        "--max-torch-batch",
        type=int,
        nargs=2,
        default=None,
        metavar=("B162", "B642"),
        help="largest batch timed on torch at 162 and 642 vertices (default: all on cuda; 4096, 1024 on cpu)",
    )
    parser.add_argument(
        "--torch-threads", type=int, default=None, help="torch's intra-op CPU threads (default: torch's own)"
    )
    args = parser.parse_args(argv)
    import torch

    from cavity_env.physics.torch_backend import resolve_device

    if args.torch_threads is not None:
        torch.set_num_threads(args.torch_threads)

    device = str(resolve_device(args.device))
    load_start = load_average()
    if args.quick:
        grid = Grid((2,), QUICK_BATCHES, 0.005, 2, {2: 4}, 2, 2, 5)
    else:
        cap = args.max_torch_batch or ((FULL_BATCHES[-1],) * 2 if device.startswith("cuda") else (4096, 1024))
        grid = Grid((2, 3), FULL_BATCHES, 0.5, 3, {2: cap[0], 3: cap[1]}, 16, 10, 20)
    out = output_dir(args, RESULTS, "physics_device")
    rows = measure(grid, device, args.dtype)
    grads = measure_gradients(grid, device, args.dtype)
    target = f"The GPU target, >= {GPU_TARGET:,} env-substeps/s at 162 vertices, needs a CUDA device:" + (
        " this run had one (see the table)."
        if device.startswith("cuda")
        else " this run had none, so it is not measured here."
    )
    head = [
        "# Physics speed on a device: torch backend beside the numba kernel",
        "",
        f"Command: `{command_line('benchmarks.physics.device', argv)}`  ",
        f"Machine: {describe_machine(load_start)}; torch {torch.__version__} with"
        f" {torch.get_num_threads()} CPU thread(s).",
        "",
        f"RK4 at dt = {DT * 1e3:g} ms, {args.dtype}, no contact; one env-substep = one step of one"
        " environment; best of repeats. The numba kernel always runs on the CPU; torch on the device"
        ' named. Batches the torch backend was not timed at are marked "not timed": this run timed it up'
        f" to B = {grid.max_torch_batch[2]:,} at 162 vertices and B = {grid.max_torch_batch.get(3, 0):,}"
        " at 642"
        " (`--max-torch-batch`; on a CPU the larger batches take tens of seconds per step and add nothing"
        " the trend does not show).",
        "",
        target,
        "",
    ]
    text = report(rows, grads, grid, device, head)
    print(text)
    write_text(out / "physics_device.md", text)
    fields = [
        "backend",
        "device",
        "dtype",
        "vertices",
        "batch",
        "steps",
        "best_s_per_step",
        "env_substeps_per_s",
    ]
    write_csv(
        out / "physics_device.csv",
        [{**vars(r), "env_substeps_per_s": r.env_substeps_per_s} for r in rows],
        fields,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

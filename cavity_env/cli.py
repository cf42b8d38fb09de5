"""The ``cavity-env`` command: the paper's press-release experiment, its force sweep and integrator table.

A thin argparse layer over :mod:`cavity_env.experiments`: it parses and checks arguments, runs the
experiment, prints tables on stdout (progress on stderr) and writes CSV, PNG and markdown files,
only inside ``--out`` (each named after the scene, whose ``name`` the schema restricts to a safe
identifier). With ``--json`` the last line of stdout is one JSON object of summary figures.

For users finding their way: ``scenes`` lists the scenes (one line each: name, kind, vertex count,
description), ``show SCENE [--set k=v ...]`` prints a scene as built (presets resolved) as TOML with
each key's unit and meaning in a comment, then derived figures; ``warmup`` compiles every numba kernel
variant ahead of the first run (numba caches them on disk).

Errors: bad input (an argument, a scene, an override, a mesh file) is one line on stderr and exit
status 2. Only the project's own error types are caught for that (:data:`USER_ERRORS`); anything else
is a bug and keeps its traceback. The agents' commands share this plumbing (:class:`ArgumentParser`,
:func:`report_error`) and the one ``--set`` parser, :func:`cavity_env.scene.strict.parse_sets`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import re
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn, get_type_hints

from cavity_env.mesh import MeshError
from cavity_env.scene import Scene, SceneError, StrictError, load_scene, parse_sets

if TYPE_CHECKING:
    from cavity_env.scene import BuiltScene

DEMO_SCENARIO = "press_sphere"
"""The default experiment scene (the demo's)."""

SWEEP_SCENARIOS = ("press_sphere", "press_stomach")

USER_ERRORS: tuple[type[Exception], ...] = (StrictError, MeshError)
"""What a command reports as bad input (one line, status 2): the strict loader's errors (SceneError,
agents' ConfigError, argument errors) and the mesh layer's. Nothing broader: a bug keeps its traceback."""

MAX_REFINE = 50
"""Most bisection steps of ``sweep --refine`` (50 halvings of a log-force bracket exhaust a float)."""


class ArgumentError(StrictError):
    """A command-line argument that is not allowed; the message names the option, value and range."""


class ArgumentParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line on stderr (``prog: error: ...``) and exit status 2."""

    def error(self, message: str) -> NoReturn:
        """Print ``message`` as one line (with a pointer to ``--help``) and exit with status 2."""
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def report_error(prog: str, err: BaseException) -> int:
    """Print ``err`` as one line on stderr, prefixed by ``prog``; return the exit status 2."""
    print(f"{prog}: error: {' '.join(str(err).split())}", file=sys.stderr)
    return 2


def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _overrides(pairs: Sequence[str]) -> dict[str, Any]:
    """``KEY=VALUE`` pairs as scene overrides (the one ``--set`` parser, typed by the scene schema)."""
    return parse_sets(pairs, Scene, error=ArgumentError)


def check_number(
    option: str, value: float, *, gt: float | None = None, le: float | None = None, unit: str = ""
) -> None:
    """Refuse an option's value outside ``(gt, le]``, naming the option, the value and the range."""
    suffix = f" {unit}" if unit else ""
    if not math.isfinite(value) or (gt is not None and not value > gt):
        parts = [
            f"> {gt:g}{suffix}" if gt is not None else "",
            f"<= {le:g}{suffix}" if le is not None else "",
        ]
        allowed = " and ".join(part for part in parts if part) or "a finite number"
        raise ArgumentError(f"{option} {value:g}: out of range; allowed: {allowed}")
    if le is not None and not value <= le:
        raise ArgumentError(f"{option} {value:g}: too large; the limit is {le:g}{suffix}")


def out_dir(option: str, path: str | Path) -> Path:
    """The output folder ``path``, made if needed; an existing file there (or above) is refused."""
    folder = Path(path)
    for above in (folder, *folder.parents):
        if above.exists():
            if not above.is_dir():
                raise ArgumentError(f"{option} {str(folder)!r}: {str(above)!r} is a file, not a folder")
            break
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ArgumentError(f"{option} {str(folder)!r}: cannot make the folder: {err.strerror}") from err
    return folder


def output_file(folder: Path, name: str) -> Path:
    """``folder / name`` for a plain file name (no separator, no leading dot): never outside ``folder``."""
    if Path(name).name != name or name.startswith(".") or "\\" in name:
        raise SceneError(f"output file name {name!r} is not a plain file name inside {str(folder)!r}")
    return folder / name


def _press_scene(scenario: str, overrides: dict[str, Any]) -> Scene:
    """The scene of a press-release run, refused here (not mid-run) when it cannot run one."""
    scene = load_scene(scenario, overrides)
    if scene.press is None:
        raise SceneError(
            f"{scene.source}: the press-release experiment needs a [press] table (scenes with one:"
            f" {', '.join(SWEEP_SCENARIOS)})"
        )
    if scene.material.ks_shape <= 0.0:
        raise SceneError(
            f"{scene.source}: [material] ks_shape = {scene.material.ks_shape:g}: must be > 0 for this"
            " experiment, which compares the model with shape-preserving springs to the one without"
        )
    return scene


def press_release(args: argparse.Namespace, folder: Path) -> dict[str, Any]:
    """Run both models, write CSV, PNGs and the markdown table; return the JSON summary."""
    from cavity_env.experiments import plots, report, run_press_release

    overrides = _overrides(args.set)
    _press_scene(args.scenario, overrides)
    result = run_press_release(args.scenario, overrides, backend=args.backend, support=args.support, log=_log)
    name = result.setup.name + ("_support" if args.support else "")
    csv_path = report.write_timeseries_csv(result, output_file(folder, f"{name}_timeseries.csv"))
    files = {"csv": str(csv_path)}
    if not args.no_plots:
        files["curves_png"] = str(plots.plot_curves(result, output_file(folder, f"{name}_curves.png")))
        files["snapshots_png"] = str(
            plots.plot_snapshots(result, output_file(folder, f"{name}_snapshots.png"))
        )
    table = report.summary_table(result)
    header = report.setup_line(result)
    md = output_file(folder, f"{name}_summary.md")
    md.write_text(f"{header}\n\n{table}\n")
    files["table_md"] = str(md)
    print(header)
    print(table)
    summary = report.summary_json(result, overrides=overrides, files=files)
    output_file(folder, f"{name}_summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def cmd_press_release(args: argparse.Namespace) -> int:
    """``press-release``: the experiment on one scene."""
    folder = out_dir("--out", args.out)
    summary = press_release(args, folder)
    print(f"wrote {folder}/")
    if args.json:
        print(json.dumps(summary))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """``demo``: press-release on the default experiment scene, outputs to ./out/demo (or a tmp dir)."""
    started = time.perf_counter()
    if args.out:
        folder = out_dir("--out", args.out)
    else:
        try:
            folder = out_dir("--out", Path("out") / "demo")
        except ArgumentError:  # a read-only checkout, or a file named out: the demo still runs
            folder = Path(tempfile.mkdtemp(prefix="cavity-env-demo-"))
    args.scenario, args.set, args.no_plots, args.support = DEMO_SCENARIO, [], False, False
    print("The paper's experiment: press a supported sphere for 2 s, release, compare both models.")
    press_release(args, folder)
    print(f"outputs (CSV, curves and snapshot PNGs, table) in {folder.resolve()}/")
    print(f"done in {time.perf_counter() - started:.1f} s")
    return 0


def _check_forces(forces: Sequence[float]) -> None:
    from cavity_env.scene.spec import PressSpec

    limit = PressSpec.__dataclass_fields__["force_n"].metadata["le"]
    for force in forces:
        check_number("--forces", force, gt=0.0, le=limit, unit="N ([press] force_n)")


def cmd_sweep(args: argparse.Namespace) -> int:
    """``sweep``: residual shape error against force and the critical force, per scene."""
    from cavity_env.experiments import force_sweep, plots, report

    _check_forces(args.forces)
    if not 0 <= args.refine <= MAX_REFINE:
        raise ArgumentError(f"--refine {args.refine}: out of range; allowed: 0..{MAX_REFINE} bisection steps")
    overrides = _overrides(args.set)
    scenarios = args.scenario or SWEEP_SCENARIOS
    for scenario in scenarios:
        _press_scene(scenario, overrides)
    folder = out_dir("--out", args.out)
    results = []
    for scenario in scenarios:
        _log(f"sweep {scenario}: forces {args.forces} N, then {args.refine} bisection steps")
        res = force_sweep(
            scenario, args.forces, overrides, refine=args.refine, backend=args.backend, log=_log
        )
        results.append(res)
        table = report.sweep_table(res)
        print(f"\n{res.scene}: residual shape error 4 s after release against press force\n")
        print(table)
        output_file(folder, f"sweep_{res.scene}.md").write_text(table + "\n")
    critical = report.critical_table(results)
    print("\ncritical force of the plain model (smallest press after which it does not recover to 1 %)\n")
    print(critical)
    output_file(folder, "critical_forces.md").write_text(critical + "\n")
    report.write_sweep_csv(results, output_file(folder, "sweep.csv"))
    if not args.no_plots:
        plots.plot_sweep(results, output_file(folder, "sweep.png"))
    print(f"wrote {folder}/")
    if args.json:
        print(
            json.dumps(
                {
                    "scenarios": {
                        r.scene: {
                            "critical_force_n": r.critical.estimate_n,
                            "critical_bracket_n": [r.critical.below_n, r.critical.above_n],
                            "permanent_set_from_n": r.permanent_set_from_n,
                            "collapse_force_n": r.collapse_force_n,
                            "shape_preserving_fails_from_n": r.shape_preserving_critical.above_n,
                        }
                        for r in results
                    }
                }
            )
        )
    return 0


def _check_steps(dt_ms: Sequence[float], scene: Scene) -> None:
    """Each ``--dt-ms`` within the schema's ``[simulation] dt_s`` range and dividing the press."""
    from cavity_env.scene.spec import SimulationSpec

    limit_ms = SimulationSpec.__dataclass_fields__["dt_s"].metadata["le"] * 1e3
    for ms in dt_ms:
        check_number("--dt-ms", ms, gt=0.0, le=limit_ms, unit="ms ([simulation] dt_s)")
        press = scene.press
        dt = ms * 1e-3
        if press is not None and abs(round(press.press_s / dt) * dt - press.press_s) > 1e-9 * press.press_s:
            raise ArgumentError(
                f"--dt-ms {ms:g}: does not divide the press of {press.press_s:g} s ([press] press_s), so the"
                " release would fall between steps"
            )


def cmd_integrators(args: argparse.Namespace) -> int:
    """``integrators``: the experiment across integrators and steps (the paper's case for RK4)."""
    from cavity_env.experiments import integrator_study, plots, report

    overrides = _overrides(args.set)
    _check_steps(args.dt_ms, _press_scene(args.scenario, overrides))
    folder = out_dir("--out", args.out)
    dts = [ms * 1e-3 for ms in args.dt_ms]
    study = integrator_study(
        args.scenario,
        args.integrators,
        dts,
        overrides,
        variant=args.variant,
        backend=args.backend,
        log=_log,
    )
    table = report.integrator_table(study)
    print(
        f"\n{study.scene}, {study.variant} model; deviation: largest RMS vertex distance from RK4 at"
        f" {study.reference_dt_s * 1e3:g} ms, in bounding radii\n"
    )
    print(table)
    output_file(folder, f"integrators_{study.scene}.md").write_text(table + "\n")
    report.write_integrator_csv(study, output_file(folder, f"integrators_{study.scene}.csv"))
    if not args.no_plots:
        plots.plot_integrators(study, output_file(folder, f"integrators_{study.scene}.png"))
    print(f"wrote {folder}/")
    if args.json:
        rows = [
            {
                "integrator": r.integrator,
                "dt_s": r.dt_s,
                "stable_dt_s": r.stable_dt_s,
                "stable": r.summary.stable,
                "unstable_at_s": r.summary.unstable_at_s,
                "deviation": r.deviation,
            }
            for r in study.rows
        ]
        print(json.dumps({"scenario": study.scene, "variant": study.variant, "rows": rows}))
    return 0


def scene_kind(scene: Scene) -> str:
    """``"reach"`` (an RL task) or ``"experiment"`` (a scene with a ``[press]`` table): the scene's own
    ``kind`` where the schema has one, else derived from ``[press]``."""
    kind = getattr(scene, "kind", None)
    if isinstance(kind, str) and kind:
        return kind
    return "reach" if scene.press is None else "experiment"


def cmd_scenes(args: argparse.Namespace) -> int:
    """``scenes``: one line per scene: name, kind, vertex count, description."""
    from cavity_env.scene import build_mesh, list_scenarios

    rows, failed = [], 0
    for name in list_scenarios():
        try:
            scene = load_scene(name)
            vertices = f"{len(build_mesh(scene).vertices)}"
        except USER_ERRORS as err:  # a broken scene file: name it and go on with the others
            report_error("cavity-env scenes", err)
            failed += 1
            continue
        rows.append((name, scene_kind(scene), vertices, scene.description))
    width = max((len(r[0]) for r in rows), default=0)
    kind_width = max((len(r[1]) for r in rows), default=0)
    count_width = max((len(r[2]) for r in rows), default=0)
    for name, kind, vertices, description in rows:
        print(f"{name:<{width}}  {kind:<{kind_width}}  {vertices:>{count_width}} vertices  {description}")
    return 2 if failed else 0


def _toml_value(value: Any) -> str:
    from cavity_env.scene.docs import toml_value

    return toml_value(value)


def _first_sentence(doc: str) -> str:
    """``doc`` up to its first full stop followed by a capital ("e.g. x" does not end a sentence)."""
    return re.split(r"(?<=[a-z0-9)\]`])\. (?=[A-Z])", doc, maxsplit=1)[0].rstrip(".") + "." if doc else ""


def _table_rows(cls: type, obj: Any) -> list[tuple[str, str, str, str]]:
    """(key, TOML value, unit, first sentence of the doc) of each value field of a scene table."""
    from cavity_env.scene.strict import field_docs

    return [
        (d.key, _toml_value(getattr(obj, d.key)), d.unit, _first_sentence(d.doc)) for d in field_docs(cls)
    ]


def scene_tables(scene: Scene) -> list[tuple[str, list[tuple[str, str, str, str]]]]:
    """The scene's tables in file order: ``("", top-level keys)``, then ``(table name, rows)`` for each
    table that is set (a scene without ``[press]`` has none)."""
    from cavity_env.scene.strict import table_class

    hints = get_type_hints(Scene)
    tables = [("", _table_rows(Scene, scene))]
    for f in dataclasses.fields(Scene):
        cls = table_class(hints[f.name])
        value = getattr(scene, f.name)
        if cls is not None and value is not None:
            tables.append((f.name, _table_rows(cls, value)))
    return tables


def derived_figures(built: BuiltScene) -> dict[str, Any]:
    """Figures that follow from a built scene: steps, stability, mesh sizes, durations."""
    scene, model, sim = built.scene, built.model, built.scene.simulation
    stable = built.stable_dt_s
    figures: dict[str, Any] = {
        "control_period_s": sim.control_dt_s,
        "physics_step_s": sim.dt_s,
        "substeps": sim.substeps,
        "integrator": sim.integrator,
        "stable_dt_s": stable if math.isfinite(stable) else None,
        "dt_over_stable": sim.dt_s / stable if math.isfinite(stable) and stable > 0 else None,
        "omega_max_rad_s": built.top_mode.omega,
        "damping_ratio": built.top_mode.damping_ratio,
        "vertices": model.n_vertices,
        "edges": int(model.edges.shape[0]),
        "faces": int(model.faces.shape[0]),
        "pinned": int(model.pinned.sum()),
        "bounding_radius_m": model.bounding_radius,
    }
    if scene.press is None:
        figures["episode_s"] = scene.episode.max_steps * sim.control_dt_s
    else:
        figures["run_steps"] = round(scene.press.duration_s / sim.dt_s)
    return figures


def _derived_lines(built: BuiltScene) -> list[str]:
    d = derived_figures(built)
    sim = built.scene.simulation
    if d["stable_dt_s"] is None:
        stability = f"stable-step estimate of {sim.integrator}: unbounded"
    else:
        stability = (
            f"stable-step estimate of {sim.integrator}: {d['stable_dt_s']:.4g} s"
            f" (dt_s = {sim.dt_s:g} s is {d['dt_over_stable']:.2f} of it)"
        )
    lines = [
        f"control period{' (env step)' if 'episode_s' in d else ''}: {d['control_period_s']:g} s"
        f" = dt_s {sim.dt_s:g} s x substeps {sim.substeps}",
        stability,
        f"highest mode at rest: omega {d['omega_max_rad_s']:.4g} rad/s,"
        f" damping ratio {d['damping_ratio']:.3g}",
        f"mesh: {d['vertices']} vertices, {d['edges']} edges, {d['faces']} faces, {d['pinned']} pinned;"
        f" bounding radius {d['bounding_radius_m']:.4g} m",
    ]
    if "episode_s" in d:
        lines.append(f"episode: {built.scene.episode.max_steps} steps = {d['episode_s']:g} s simulated")
    else:
        lines.append(f"press-release run: {d['run_steps']} physics steps")
    return lines


def scene_text(built: BuiltScene) -> str:
    """The built scene as TOML (it loads back to the same scene), each key's unit and meaning in a
    comment, then the derived figures as comments."""
    scene = built.scene
    out = [f"# {scene.name}, built from {scene.source} (presets resolved, overrides applied)"]
    for table, rows in scene_tables(scene):
        if table:
            out += ["", f"[{table}]"]
        assignments = [f"{key} = {value}" for key, value, _, _ in rows]
        width = min(max((len(a) for a in assignments), default=0), 40)
        for assignment, (_, _, unit, doc) in zip(assignments, rows, strict=True):
            note = " ".join(part for part in (f"[{unit}]" if unit else "", doc) if part)
            out.append(f"{assignment:<{width}}  # {note}" if note else assignment)
    out += ["", "# derived", *(f"#   {line}" for line in _derived_lines(built))]
    return "\n".join(out)


def cmd_show(args: argparse.Namespace) -> int:
    """``show``: the resolved scene, key by key with units, and its derived figures."""
    from cavity_env.scene import build_scene

    built = build_scene(load_scene(args.scene, _overrides(args.set)))
    if args.json:
        units = {
            f"{table}.{key}" if table else key: unit
            for table, rows in scene_tables(built.scene)
            for key, _, unit, _ in rows
            if unit
        }
        scene = dataclasses.asdict(built.scene)
        print(json.dumps({"scene": scene, "units": units, "derived": derived_figures(built)}))
    else:
        print(scene_text(built))
    return 0


WARMUP_NOTICE = "compiling kernels, about a minute the first time; cached afterwards"

SMALL_SPHERE = {"mesh.params.subdivisions": 1, "probes.patch_radius_m": 0.06}
"""Overrides of the shipped sphere that warmup runs on: 42 vertices (compiled code does not depend on the
size), with a probe patch wide enough for its coarser edges."""


def _dispatchers() -> list[Any]:
    """Every numba function defined in the project's loaded modules."""
    from numba.core.dispatcher import Dispatcher

    found: dict[int, Any] = {}
    for name, module in list(sys.modules.items()):
        if name == "cavity_env" or name.startswith("cavity_env."):
            for value in vars(module).values():
                if isinstance(value, Dispatcher):
                    found[id(value)] = value
    return list(found.values())


def _cache_counts() -> tuple[int, int]:
    """(compiled, loaded from the on-disk cache) signatures over the project's numba functions so far."""
    compiled = cached = 0
    for dispatcher in _dispatchers():
        stats = dispatcher.stats
        compiled += sum(stats.cache_misses.values())
        cached += sum(stats.cache_hits.values())
    return compiled, cached


def warmup_variants() -> list[tuple[str, Callable[[], None]]]:
    """(label, run) of every compiled kernel variant this process can reach: the physics kernel per
    dtype and layout (the schemes share one compiled loop; each is run), the inspection pass (serial and
    threaded), the reach step's compiled arithmetic per dtype, the probe force spread and the renderer, on
    small models of the shipped sphere."""
    import numba
    import numpy as np

    from cavity_env.envs.core import new_batch, step_batch
    from cavity_env.envs.render import Renderer
    from cavity_env.envs.task import Task
    from cavity_env.physics import Control, Simulator, kernels
    from cavity_env.physics import probes as physics_probes
    from cavity_env.physics.kernels import INSPECT_PARALLEL_FROM, MIN_LANES
    from cavity_env.scene import build_scene, shipped_dir

    threads = numba.get_num_threads()
    batches = sorted({1, threads, max(64, MIN_LANES * threads)})  # scalar serial, scalar threaded, lanes
    variants: list[tuple[str, Callable[[], None]]] = []
    sphere = shipped_dir() / "sphere.toml"
    built = {
        dtype: build_scene(load_scene(sphere, {**SMALL_SPHERE, "simulation.dtype": dtype}))
        for dtype in ("float64", "float32")
    }
    for dtype, scene in built.items():
        model = scene.model
        for size in batches:
            layout, chunks, _ = kernels.layout(model, size, threads)
            envs = "one env" if size == 1 else f"{size} envs"
            if size > 1 and min(chunks, threads) > 1:
                envs += f" over {min(chunks, threads)} threads"

            def advance(model: Any = model, size: int = size) -> None:
                state = model.state(size)
                push = Control(np.full((size, model.n_vertices, 3), 1e-3))
                for integrator in kernels.SCHEMES:
                    sim = Simulator(model, dt_s=1e-4, substeps=2, integrator=integrator, backend="numba")
                    sim.advance(sim.advance(state), push)

            variants.append(
                (f"advance {dtype}, {layout} layout, {envs} ({', '.join(kernels.SCHEMES)})", advance)
            )
        for size in sorted({1, max(INSPECT_PARALLEL_FROM, threads)} if threads > 1 else {1}):
            mode = "serial" if size < INSPECT_PARALLEL_FROM or threads == 1 else "threaded"

            def inspect(model: Any = model, size: int = size) -> None:
                Simulator(model, dt_s=1e-4, backend="numba").inspect(model.state(size))

            variants.append(
                (f"inspect {dtype}, {mode}, {'one env' if size == 1 else f'{size} envs'}", inspect)
            )

    task = Task.from_built(built["float64"])

    def probe_spread() -> None:
        batch = new_batch(task, 1)
        physics_probes.vertex_forces(batch.weights, np.ones((1, task.n_probes, 3)))

    def draw() -> None:
        Renderer(task, 64, 64).draw(new_batch(task, 1), 0, step=0)

    for dtype, scene in built.items():

        def reach_step(scene: Any = scene) -> None:
            task = Task.from_built(scene)
            batch = new_batch(task, 1)
            step_batch(task, batch, *task.check_action(np.zeros((1, task.action_dim)), batch=1))

        variants.append((f"reach step {dtype} (action check, probe forces, observation, reward)", reach_step))
    variants += [("probe force spread", probe_spread), ("render frame", draw)]
    return variants


def cmd_warmup(args: argparse.Namespace) -> int:
    """``warmup``: compile (or load from numba's cache) every kernel variant, with progress on stderr."""
    from cavity_env.physics.kernels import _notice

    _log(WARMUP_NOTICE)
    _notice.already_said()  # the physics layer's own first-compile notice would repeat ours
    started = time.perf_counter()
    variants = warmup_variants()
    for i, (label, run) in enumerate(variants, 1):
        before, t0 = _cache_counts(), time.perf_counter()
        run()
        after = _cache_counts()
        compiled, cached = after[0] - before[0], after[1] - before[1]
        status = "compiled" if compiled else "from the cache" if cached else "already loaded"
        _log(f"[{i}/{len(variants)}] {label}: {time.perf_counter() - t0:.1f} s, {status}")
    compiled, cached = _cache_counts()
    paths = [str(d.stats.cache_path) for d in _dispatchers() if d.stats.cache_path]
    where = f"; cache under {os.path.commonpath(paths)}" if paths else ""
    print(
        f"warmup: {len(variants)} kernel variants ready in {time.perf_counter() - started:.1f} s"
        f" ({compiled} functions compiled, {cached} loaded from the cache{where})"
    )
    return 0


def _common(p: argparse.ArgumentParser, out: str | None) -> None:
    p.add_argument("--out", default=out, help=f"output folder (default {out or './out/demo'})")
    p.add_argument(
        "--backend",
        choices=("auto", "numpy", "numba", "torch"),
        default=None,
        help="override the scene's backend (torch: the cavity-env[torch] extra)",
    )
    p.add_argument("--json", action="store_true", help="print a JSON summary as the last line of stdout")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``cavity-env``."""
    from cavity_env.experiments.press_release import SHAPE_PRESERVING, VARIANTS
    from cavity_env.experiments.studies import DEFAULT_DTS_S, DEFAULT_FORCES_N, registered_integrators

    parser = ArgumentParser(
        prog="cavity-env",
        description="The paper's press-release experiment on both models, a force sweep, integrators;"
        " the scenes, one scene in full, and compiling the kernels ahead.",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=ArgumentParser)
    setters = {"action": "append", "default": [], "metavar": "KEY=VALUE"}
    set_help = "override a scene key, e.g. press.force_n=1.0 (repeatable)"

    p = sub.add_parser("press-release", help="press 2 s, release: both models on one scene")
    p.add_argument("--scenario", default=DEMO_SCENARIO, help="scene name in scenarios/ or a .toml path")
    p.add_argument("--set", help=set_help, **setters)  # type: ignore[arg-type]
    p.add_argument("--no-plots", action="store_true", help="skip the PNGs")
    p.add_argument(
        "--support",
        action="store_true",
        help="both models rest on a support plane under the pinned cap (the paper has none)",
    )
    _common(p, "out/press_release")
    p.set_defaults(func=cmd_press_release)

    p = sub.add_parser("demo", help=f"press-release on {DEMO_SCENARIO}, outputs in ./out/demo")
    _common(p, None)
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("sweep", help="residual shape error against press force; the critical force")
    p.add_argument(
        "--scenario", action="append", help=f"scene (repeatable; default {', '.join(SWEEP_SCENARIOS)})"
    )
    p.add_argument("--forces", type=float, nargs="+", default=list(DEFAULT_FORCES_N), help="press forces, N")
    p.add_argument(
        "--refine", type=int, default=4, help=f"bisection steps on the critical force (0..{MAX_REFINE})"
    )
    p.add_argument("--set", help=set_help, **setters)  # type: ignore[arg-type]
    p.add_argument("--no-plots", action="store_true", help="skip the PNG")
    _common(p, "out/sweep")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("integrators", help="the experiment across integrators and steps")
    p.add_argument("--scenario", default=DEMO_SCENARIO, help="scene name in scenarios/ or a .toml path")
    p.add_argument(
        "--dt-ms", type=float, nargs="+", default=[dt * 1e3 for dt in DEFAULT_DTS_S], help="steps, ms"
    )
    p.add_argument(
        "--integrators",
        nargs="+",
        default=None,
        choices=registered_integrators(),
        help="integrators (default: all registered)",
    )
    p.add_argument("--variant", choices=VARIANTS, default=SHAPE_PRESERVING, help="which model")
    p.add_argument("--set", help=set_help, **setters)  # type: ignore[arg-type]
    p.add_argument("--no-plots", action="store_true", help="skip the PNG")
    _common(p, "out/integrators")
    p.set_defaults(func=cmd_integrators)

    p = sub.add_parser("scenes", help="list the scenes: name, kind, vertex count, description")
    p.set_defaults(func=cmd_scenes)

    p = sub.add_parser("show", help="a scene as built: every key with its unit, and derived figures")
    p.add_argument("scene", help="scene name in scenarios/ or a .toml path")
    p.add_argument("--set", help=set_help, **setters)  # type: ignore[arg-type]
    p.add_argument("--json", action="store_true", help="print one JSON object instead of annotated TOML")
    p.set_defaults(func=cmd_show)

    p = sub.add_parser("warmup", help="compile every numba kernel variant now (cached for later runs)")
    p.set_defaults(func=cmd_warmup)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``cavity-env`` console script and of ``python -m cavity_env``."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except USER_ERRORS as err:  # a bad scene, override, mesh file or argument: the user's to fix
        return report_error("cavity-env", err)
    except ImportError as err:  # an optional extra that is not installed, named by its message
        if "cavity-env[" not in str(err):
            raise
        return report_error("cavity-env", err)

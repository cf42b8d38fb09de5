"""The ``cavity-env`` command: the paper's press-release experiment, its force sweep and integrator table.

A thin argparse layer over :mod:`cavity_env.experiments`: it parses arguments, runs the experiment,
prints tables on stdout (progress on stderr) and writes CSV, PNG and markdown files. With ``--json``
the last line of stdout is one JSON object of summary figures.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

DEMO_SCENARIO = "press_sphere"
"""The default experiment scene (the demo's)."""

SWEEP_SCENARIOS = ("press_sphere", "press_stomach")


def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _overrides(pairs: Sequence[str]) -> dict[str, Any]:
    """``KEY=VALUE`` pairs, the value read as a TOML value (a bare word is taken as a string)."""
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key:
            raise SystemExit(f"--set {pair!r}: expected KEY=VALUE, e.g. press.force_n=1.0")
        try:
            out[key] = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            out[key] = text
    return out


def _stem(scenario: str) -> str:
    return Path(scenario).stem


def press_release(args: argparse.Namespace, out_dir: Path) -> dict[str, Any]:
    """Run both models, write CSV, PNGs and the markdown table; return the JSON summary."""
    from cavity_env.experiments import plots, report, run_press_release

    overrides = _overrides(args.set)
    result = run_press_release(args.scenario, overrides, backend=args.backend, log=_log)
    name = result.setup.name
    csv_path = report.write_timeseries_csv(result, out_dir / f"{name}_timeseries.csv")
    files = {"csv": str(csv_path)}
    if not args.no_plots:
        files["curves_png"] = str(plots.plot_curves(result, out_dir / f"{name}_curves.png"))
        files["snapshots_png"] = str(plots.plot_snapshots(result, out_dir / f"{name}_snapshots.png"))
    table = report.summary_table(result)
    header = report.setup_line(result)
    md = out_dir / f"{name}_summary.md"
    md.write_text(f"{header}\n\n{table}\n")
    files["table_md"] = str(md)
    print(header)
    print(table)
    summary = report.summary_json(result, overrides=overrides, files=files)
    (out_dir / f"{name}_summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def cmd_press_release(args: argparse.Namespace) -> int:
    """``press-release``: the experiment on one scene."""
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = press_release(args, out_dir)
    print(f"wrote {out_dir}/")
    if args.json:
        print(json.dumps(summary))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """``demo``: press-release on the default experiment scene, outputs to ./out/demo (or a tmp dir)."""
    started = time.perf_counter()
    out_dir = Path(args.out) if args.out else Path("out") / "demo"
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError:
        out_dir = Path(tempfile.mkdtemp(prefix="cavity-env-demo-"))
    args.scenario, args.set, args.no_plots = DEMO_SCENARIO, [], False
    print("The paper's experiment: press a supported sphere for 2 s, release, compare both models.")
    press_release(args, out_dir)
    print(f"outputs (CSV, curves and snapshot PNGs, table) in {out_dir.resolve()}/")
    print(f"done in {time.perf_counter() - started:.1f} s")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    """``sweep``: residual shape error against force and the critical force, per scene."""
    from cavity_env.experiments import force_sweep, plots, report

    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    overrides = _overrides(args.set)
    results = []
    for scenario in args.scenario or SWEEP_SCENARIOS:
        _log(f"sweep {scenario}: forces {args.forces} N, then {args.refine} bisection steps")
        res = force_sweep(
            scenario, args.forces, overrides, refine=args.refine, backend=args.backend, log=_log
        )
        results.append(res)
        table = report.sweep_table(res)
        print(f"\n{res.scene}: residual shape error 4 s after release against press force\n")
        print(table)
        (out_dir / f"sweep_{res.scene}.md").write_text(table + "\n")
    critical = report.critical_table(results)
    print("\ncritical force of the plain model (smallest press after which it does not recover to 1 %)\n")
    print(critical)
    (out_dir / "critical_forces.md").write_text(critical + "\n")
    report.write_sweep_csv(results, out_dir / "sweep.csv")
    if not args.no_plots:
        plots.plot_sweep(results, out_dir / "sweep.png")
    print(f"wrote {out_dir}/")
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


def cmd_integrators(args: argparse.Namespace) -> int:
    """``integrators``: the experiment across integrators and steps (the paper's case for RK4)."""
    from cavity_env.experiments import integrator_study, plots, report

    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    overrides = _overrides(args.set)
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
    (out_dir / f"integrators_{study.scene}.md").write_text(table + "\n")
    report.write_integrator_csv(study, out_dir / f"integrators_{study.scene}.csv")
    if not args.no_plots:
        plots.plot_integrators(study, out_dir / f"integrators_{study.scene}.png")
    print(f"wrote {out_dir}/")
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


def _common(p: argparse.ArgumentParser, out: str | None) -> None:
    p.add_argument("--out", default=out, help=f"output folder (default {out or './out/demo'})")
    p.add_argument(
        "--backend", choices=("auto", "numpy", "numba"), default=None, help="override the scene's backend"
    )
    p.add_argument("--json", action="store_true", help="print a JSON summary as the last line of stdout")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``cavity-env``."""
    from cavity_env.experiments.press_release import SHAPE_PRESERVING, VARIANTS
    from cavity_env.experiments.studies import DEFAULT_DTS_S, DEFAULT_FORCES_N

    parser = argparse.ArgumentParser(
        prog="cavity-env",
        description="The paper's press-release experiment on both models, a force sweep, integrators.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    setters = {"action": "append", "default": [], "metavar": "KEY=VALUE"}
    set_help = "override a scene key, e.g. press.force_n=1.0 (repeatable)"

    p = sub.add_parser("press-release", help="press 2 s, release: both models on one scene")
    p.add_argument("--scenario", default=DEMO_SCENARIO, help="scene name in scenarios/ or a .toml path")
    p.add_argument("--set", help=set_help, **setters)  # type: ignore[arg-type]
    p.add_argument("--no-plots", action="store_true", help="skip the PNGs")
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
    p.add_argument("--refine", type=int, default=4, help="bisection steps on the critical force")
    p.add_argument("--set", help=set_help, **setters)  # type: ignore[arg-type]
    p.add_argument("--no-plots", action="store_true", help="skip the PNG")
    _common(p, "out/sweep")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("integrators", help="the experiment across integrators and steps")
    p.add_argument("--scenario", default=DEMO_SCENARIO, help="scene name in scenarios/ or a .toml path")
    p.add_argument(
        "--dt-ms", type=float, nargs="+", default=[dt * 1e3 for dt in DEFAULT_DTS_S], help="steps, ms"
    )
    p.add_argument("--integrators", nargs="+", default=None, help="integrators (default: all registered)")
    p.add_argument("--variant", choices=VARIANTS, default=SHAPE_PRESERVING, help="which model")
    p.add_argument("--set", help=set_help, **setters)  # type: ignore[arg-type]
    p.add_argument("--no-plots", action="store_true", help="skip the PNG")
    _common(p, "out/integrators")
    p.set_defaults(func=cmd_integrators)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``cavity-env`` console script and of ``python -m cavity_env``."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except ValueError as err:
        # A bad scene, override or argument (SceneError is one) is the user's to fix: no traceback.
        print(f"cavity-env: {err}", file=sys.stderr)
        return 2

"""Every benchmark's ``--quick`` mode runs, so none can rot: tiny sizes, results under ``--out`` only.

Each test runs the command's ``main`` in this process (the imports are shared with the rest of the
suite); :func:`test_every_command_starts` runs each ``python -m`` entry point, and the old names the
README quotes, through ``runpy`` as the interpreter would.
"""

from __future__ import annotations

import csv
import json
import re
import runpy
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import pytest

from benchmarks.common import ROOT, has_mujoco, output_dir

COMMITTED = (ROOT / "benchmarks" / "results", ROOT / "benchmarks" / "press_release")


def _snapshot() -> dict[Path, float]:
    return {p: p.stat().st_mtime for d in COMMITTED for p in d.iterdir()}


@pytest.fixture(scope="module")
def committed() -> dict[Path, float]:
    """The committed results before the quick runs: checked unchanged at the end of the module."""
    return _snapshot()


def _quick(main: Callable[[Sequence[str]], int], out: Path, *args: str) -> Path:
    assert main(["--quick", "--out", str(out), *args]) == 0
    return out


def _csv(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def test_physics_quick(tmp_path: Path, committed: dict[Path, float]) -> None:
    """Kernel, NumPy reference, the integrators without a kernel, MuJoCo (when importable)."""
    from benchmarks.physics.cli import main

    out = _quick(main, tmp_path)
    md = (out / "physics.md").read_text()
    assert "## Kernel against the NumPy reference" in md and "## Denormals" in md
    rows = _csv(out / "physics.csv")
    assert {"numba", "numpy"} <= {r["backend"] for r in rows}
    assert {"implicit_euler", "adaptive_rk"} <= {r["integrator"] for r in rows if r["backend"] == "numpy"}
    assert any(r["backend"] == "mujoco" for r in rows) == has_mujoco()
    assert all(float(r["best_us_per_step"]) > 0 for r in rows if not r["note"].startswith("not timed"))


def test_physics_device_quick(tmp_path: Path, committed: dict[Path, float]) -> None:
    """The torch backend beside the kernel on the CPU; the gradient rollout with and without checkpoints."""
    pytest.importorskip("torch")
    from benchmarks.physics.device import main

    out = _quick(main, tmp_path, "--device", "cpu")
    rows = _csv(out / "physics_device.csv")
    assert {r["backend"] for r in rows} == {"numba", "torch"}
    assert all(float(r["env_substeps_per_s"]) > 0 for r in rows)
    md = (out / "physics_device.md").read_text()
    assert "## Gradients" in md and "not measured here" in md


def test_physics_contact_quick(tmp_path: Path, committed: dict[Path, float]) -> None:
    """The contact cost rows: no contact, tools clear, pressed (held, sliding), support and far planes."""
    from benchmarks.physics.contact import main

    out = _quick(main, tmp_path)
    rows = _csv(out / "physics_contact.csv")
    assert len(rows) == 6 and rows[0]["case"] == "no contact" and float(rows[0]["over_no_contact"]) == 1.0
    assert all(float(r["cpu_us_per_substep"]) > 0 for r in rows)
    assert float(rows[2]["penetration_mm"]) > 0 and "Target:" in (out / "physics_contact.md").read_text()


def test_tradeoff_contact_quick(tmp_path: Path, committed: dict[Path, float]) -> None:
    """Contact stiffness x step x integrator, the friction table and the plot."""
    from benchmarks.tradeoff.contact import main

    out = _quick(main, tmp_path)
    rows = _csv(out / "tradeoff_contact.csv")
    assert {r["integrator"] for r in rows} == {"explicit_euler", "semi_implicit_euler", "rk4"}
    assert all(float(r["ref_penetration_mm"]) > 0 for r in rows)
    assert (out / "tradeoff_contact.png").stat().st_size > 0
    assert "## Friction and the step" in (out / "tradeoff_contact.md").read_text()


@pytest.mark.slow  # 9-21 s: SubprocVecEnv's two workers each import SB3 and torch
def test_envs_quick(tmp_path: Path, committed: dict[Path, float]) -> None:
    """Every configuration (single, SB3's two, native and its variants), the ceiling and the profile."""
    from benchmarks.envs.cli import main
    from benchmarks.envs.runners import BUILDERS

    out = _quick(main, tmp_path)
    rows = _csv(out / "envs.csv")
    assert {r["config"] for r in rows} == set(BUILDERS)
    assert all(float(r["best_env_steps_per_s"]) > 0 and float(r["cpu_env_steps_per_s"]) > 0 for r in rows)
    md = (out / "envs.md").read_text()
    assert "Physics ceiling" in md and "physics layer" in md


def test_envs_single_quick(tmp_path: Path, committed: dict[Path, float]) -> None:
    """The single-env study on its two scenes."""
    from benchmarks.envs.cli import main

    out = _quick(main, tmp_path, "--single")
    rows = _csv(out / "envs_single.csv")
    assert [r["scenario"] for r in rows] == ["sphere", "stomach"]
    assert all(r["config"] == "single" and float(r["cpu_env_steps_per_s"]) > 0 for r in rows)

    assert "| sphere | 162 |" in (out / "envs_single.md").read_text()


def test_envs_overhead_quick(tmp_path: Path, committed: dict[Path, float]) -> None:
    """The overhead study (this tree against itself): step, physics and their difference per tree."""
    import json

    from benchmarks.envs.overhead import main

    out = _quick(main, tmp_path)
    best = json.loads((out / "envs_overhead.json").read_text())["best"]
    for tree in ("before", "after"):
        r = best[tree]["sphere"]
        # Both timings measured and finite; no order between them: at 50 steps in one round the
        # machine's noise exceeds the ~60 us the step adds to its physics (timings belong in benchmarks).
        assert 0.0 < r["physics_s"] < 1.0 and 0.0 < r["step_s"] < 1.0
    md = (out / "envs_overhead.md").read_text()
    assert "overhead this tree / this tree" in md and md.count("| sphere | this tree |") == 2


def test_tradeoff_quick(tmp_path: Path, committed: dict[Path, float]) -> None:
    """Every integrator of ours (and MuJoCo's when importable), limits, speed, tables and the plot."""
    from benchmarks.tradeoff.cli import main

    out = _quick(main, tmp_path)
    for name in ("tradeoff.md", "stability_limits.md", "tradeoff_pareto.png"):
        assert (out / name).stat().st_size > 0, name
    rows = _csv(out / "tradeoff.csv")
    ours = {"explicit_euler", "semi_implicit_euler", "rk4", "implicit_euler", "adaptive_rk"}
    integrators = {r["integrator"] for r in rows}
    assert ours <= integrators
    assert any(i.startswith("mujoco") for i in integrators) == has_mujoco()
    assert {r["dtype"] for r in rows} == {"float64", "float32"} and {r["workload"] for r in rows} == {
        "press",
        "reach",
    }


def test_paper_quick(tmp_path: Path, committed: dict[Path, float]) -> None:
    """press-release, sweep and integrators on press_sphere, then RESULTS.md from their tables."""
    from benchmarks.paper.cli import main

    out = _quick(main, tmp_path)
    results = (out / "RESULTS.md").read_text()
    assert "### press_sphere" in results and "critical force" in results.lower()
    assert (out / "press_sphere_summary.json").exists() and (out / "sweep.csv").exists()


def test_agents_quick(tmp_path: Path, committed: dict[Path, float]) -> None:
    """A tiny PPO run and the report over it and the reference policies."""
    from benchmarks.agents.run_benchmark import main

    out = _quick(main, tmp_path)
    assert (out / "runs" / "sphere" / "seed0" / "metadata.json").exists()
    assert "| expert |" in (out / "agents.md").read_text()


def test_planner_quick(tmp_path: Path, committed: dict[Path, float]) -> None:
    """The reach planners plan and hold two sphere episodes each; the tool planner, its first guess and
    the scripted expert run one sphere_tool episode."""
    pytest.importorskip("torch")
    from benchmarks.agents.planner import main

    md = (_quick(main, tmp_path) / "planner.md").read_text()
    assert "| expert (least squares) |" in md and "| gradient (L-BFGS-B, torch) |" in md
    assert "## Results: sphere_tool" in md and "| gradient (L-BFGS-B, torch contact) |" in md
    assert "| scripted expert (feedback) |" in md and "| first guess only (no gradient) |" in md


def test_shac_quick(tmp_path: Path, committed: dict[Path, float]) -> None:
    """The first-order learner trains one sphere seed briefly, tests it and writes its four files,
    PPO's row beside it."""
    pytest.importorskip("torch")
    from benchmarks.agents.shac import main

    out = _quick(main, tmp_path)
    md = (out / "shac.md").read_text()
    assert "| first-order (APG, 1 seeds) |" in md and "| PPO (3 seeds, agents.json) |" in md
    rows = _csv(out / "shac.csv")
    assert [float(r["timesteps"]) for r in rows] == [0.0, 160.0, 320.0]
    assert (out / "shac.json").stat().st_size > 0 and (out / "shac.png").stat().st_size > 0


def test_time_to_success_quick(tmp_path: Path, committed: dict[Path, float]) -> None:
    """One tiny first-order seed trains with its early stop armed, is tested and reported with a
    verdict."""
    pytest.importorskip("torch")
    from benchmarks.agents.time_to_success import main

    out = _quick(main, tmp_path)
    md = (out / "time_to_success.md").read_text()
    assert "| seed | reached 80% (validation) |" in md and "Target: every seed at 80%" in md
    record = json.loads((out / "time_to_success.json").read_text())
    (seed,) = record["seeds"]
    curve = seed["curve"]
    # it stopped at the first evaluation at 80 % or ran its whole budget
    assert seed["reached"] == (curve[-1]["success_rate"] >= 0.8)
    assert all(row["success_rate"] < 0.8 for row in curve[:-1])
    assert seed["reached"] or seed["env_steps"] == seed["config"]["env_steps"]


def test_sac_her_quick(tmp_path: Path, committed: dict[Path, float]) -> None:
    """Two tiny SAC + HER seeds train in subprocesses, are evaluated and reported beside PPO's sphere row."""
    pytest.importorskip("yaml")
    from benchmarks.agents.sac_her import main

    out = _quick(main, tmp_path)
    assert (out / "runs" / "sphere" / "seed1" / "test_eval.json").exists()
    md = (out / "sac_her.md").read_text()
    assert "| SAC + HER seed 0 |" in md and "| **SAC + HER (2 seeds)** |" in md
    assert "the sphere's criterion (benchmarks/results/agents.md)" in md and "| PPO (3 seeds" in md
    assert (out / "sac_her.json").exists() and (out / "sac_her_curve.png").exists()


def test_sac_her_quick_other_scene(tmp_path: Path, committed: dict[Path, float]) -> None:
    """``--scenario``: a tool scene's seed trains under ``runs/<scene>``; the results take the scene's file
    names and text, and the tool scenes' PPO row (one process, one seed)."""
    pytest.importorskip("yaml")
    from benchmarks.agents.sac_her import main

    out = _quick(main, tmp_path, "--scenario", "sphere_tool", "--seeds", "0", "--jobs", "1")
    assert (out / "runs" / "sphere_tool" / "seed0" / "test_eval.json").exists()
    assert not (out / "sac_her.md").exists() and not (out / "runs" / "sphere").exists()
    md = (out / "sac_her_sphere_tool.md").read_text()
    assert md.startswith("# SAC + HER beside PPO: sphere_tool") and "| **SAC + HER (1 seeds)** |" in md
    assert "the sphere_tool's criterion (benchmarks/results/agents_tools/agents.md)" in md
    assert "| PPO (3 seeds" in md and "CavityToolReach-Sphere-v0" in md
    assert "](sac_her_sphere_tool_curve.png)" in md and (out / "sac_her_sphere_tool_curve.png").exists()
    assert not re.search(r"\bsphere\b", md)  # no word of the default scene's left in the text
    record = json.loads((out / "sac_her_sphere_tool.json").read_text())
    assert record["scenario"] == "sphere_tool" and record["timesteps"] == 300


def test_sac_her_scenes_and_names(capsys: pytest.CaptureFixture[str]) -> None:
    """Every scene ``--scenario`` takes has a sized budget and a ``sac.yml`` entry; another scene is refused
    by the parser; a scene without a committed PPO run says so."""
    pytest.importorskip("yaml")
    from agents.sac_her import hyperparameters
    from benchmarks.agents.compare import ppo_entry
    from benchmarks.agents.sac_her import SCENARIOS, main, ppo_note, ppo_results, result_stem

    assert {"sphere", "stomach", "colon", "balloon", "sphere_tool"} <= set(SCENARIOS)
    for scene in SCENARIOS:
        assert hyperparameters(scene)["env_id"]
    assert result_stem("sphere") == "sac_her" and result_stem("colon") == "sac_her_colon"
    assert ppo_entry("stomach_tools", ppo_results("stomach_tools")) is None
    assert "No PPO row" in ppo_note("stomach_tools", None)
    with pytest.raises(SystemExit):
        main(["--quick", "--scenario", "press_sphere"])
    assert "invalid choice" in capsys.readouterr().err


def test_goals_quick(tmp_path: Path, committed: dict[Path, float]) -> None:
    """The criterion study: one scene's row; doing nothing reaches no goal under the scene's criterion."""
    from benchmarks.agents.goals import main

    out = _quick(main, tmp_path)
    assert (
        "| sphere | 1 mm and 0.25 x the goal; goals under 1 mm drawn again |"
        in (out / "goals.md").read_text()
    )
    (row,) = _csv(out / "goals.csv")
    assert float(row["zero_success"]) == 0.0 and float(row["goal_p5_mm"]) >= float(row["min_goal_mm"])


def test_quick_refuses_committed_results(tmp_path: Path) -> None:
    """--quick into a committed results folder is an error; elsewhere it writes where it is told."""
    import argparse

    for folder in COMMITTED:
        with pytest.raises(SystemExit, match="committed"):
            output_dir(argparse.Namespace(quick=True, out=folder / "sub"), folder, "x")
    assert output_dir(argparse.Namespace(quick=True, out=tmp_path / "a"), COMMITTED[0], "x") == tmp_path / "a"
    temporary = output_dir(argparse.Namespace(quick=True, out=None), COMMITTED[0], "x")
    assert temporary.is_dir() and not any(temporary.iterdir())
    temporary.rmdir()


def test_material_quick(tmp_path: Path, committed: dict[Path, float]) -> None:
    """The refinement study on two meshes (raw and per-unit) and the anchor cost, both anchors."""
    from benchmarks.material.cli import main

    out = _quick(main, tmp_path)
    assert "## Dent under refinement" in (out / "material.md").read_text()
    rows = _csv(out / "material_refinement.csv")
    assert {r["constants"] for r in rows} == {"raw", "per_unit"} and all(
        float(r["dent_mm"]) > 0 for r in rows
    )
    cost = _csv(out / "material_anchor.csv")
    assert [r["anchor"] for r in cost] == ["world", "shape_matched"]
    assert (out / "material_refinement.png").stat().st_size > 0


ENTRY_POINTS = (
    "benchmarks.physics",
    "benchmarks.physics.device",
    "benchmarks.physics.contact",
    "benchmarks.tradeoff.contact",
    "benchmarks.envs",
    "benchmarks.envs.overhead",
    "benchmarks.tradeoff",
    "benchmarks.paper",
    "benchmarks.material",
    "benchmarks.agents.run_benchmark",
    "benchmarks.agents.planner",
    "benchmarks.agents.shac",
    "benchmarks.agents.goals",
    "benchmarks.agents.sac_her",
    "benchmarks.agents.time_to_success",
    "benchmarks.bench_physics",
    "benchmarks.bench_envs",
)


def test_every_command_starts(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    """``python -m <module> --help`` of every command (and ``benchmarks/reproduce_paper.py --help``)."""
    for module in ENTRY_POINTS:
        monkeypatch.setattr(sys, "argv", [module, "--help"])
        monkeypatch.delitem(sys.modules, module, raising=False)  # imported by a test above: run it afresh
        with pytest.raises(SystemExit) as exit_:
            runpy.run_module(module, run_name="__main__", alter_sys=True)
        assert exit_.value.code == 0, module
        assert "--quick" in capsys.readouterr().out, module
    monkeypatch.setattr(sys, "argv", ["reproduce_paper.py", "--help"])
    with pytest.raises(SystemExit) as exit_:
        runpy.run_path(str(ROOT / "benchmarks" / "reproduce_paper.py"), run_name="__main__")
    assert exit_.value.code == 0 and "--quick" in capsys.readouterr().out


def test_committed_results_untouched(committed: dict[Path, float]) -> None:
    """No quick run above wrote into the committed results (this test runs after them)."""
    assert _snapshot() == committed

"""The paper's press-release experiment: its physics claims, conservation, stability, and the CLI's JSON.

The main claims run on the real ``press_sphere`` scene at full length (press 2 s, run 6 s), because the
claims are about 1 s and 4 s after release; the fast kernel makes that about a second per model.

What "conserved" means here. Pinned vertices are held by the support and the shape-preserving springs
pull towards fixed virtual nodes: both are external forces, and node damping is drag against a fixed
medium. So linear momentum is conserved only by the plain model with no support and no node damping,
where every remaining force (edge springs and their damping) is internal and pairwise opposite; there
the press must change the momentum by exactly its impulse and nothing may change it after release.
With the support, no force does work after release except the dissipative ones (pinned vertices do
not move), so the mechanical energy of both models must not increase once unforced.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from cavity_env.cli import main
from cavity_env.experiments import (
    PLAIN,
    RECOVERY_THRESHOLD,
    SHAPE_PRESERVING,
    PressReleaseResult,
    bisect_critical,
    force_sweep,
    integrator_study,
    recovery_time,
    run_press_release,
)
from cavity_env.experiments.press_release import press_setup
from cavity_env.scene import build_scene, load_scene

SCENE = "press_sphere"


@pytest.fixture(scope="module")
def result() -> PressReleaseResult:
    """Both models through the default experiment scene, full length."""
    return run_press_release(SCENE)


def _press_window(result: PressReleaseResult) -> tuple[float, float]:
    release = result.setup.release_s
    return release - 0.5, release


def test_shape_preserving_dent_is_steady_during_the_press(result: PressReleaseResult) -> None:
    trace, summary = result.traces[SHAPE_PRESERVING], result.summaries[SHAPE_PRESERVING]
    lo, hi = _press_window(result)
    window = trace.dent_depth_m[(trace.t_s >= lo - 1e-9) & (trace.t_s <= hi + 1e-9)]
    dent = summary.dent_depth_end_of_press_m
    assert dent is not None and dent > 1e-3  # a real dent (mm), not a numerical one
    assert np.ptp(window) < 0.03 * dent  # every sample of the last 0.5 s, not only the two ends
    assert summary.dent_change_last_0_5s is not None and summary.dent_change_last_0_5s < 0.03


def test_shape_preserving_model_recovers_after_release(result: PressReleaseResult) -> None:
    summary = result.summaries[SHAPE_PRESERVING]
    assert (
        summary.shape_error_end_of_press is not None and summary.shape_error_end_of_press > RECOVERY_THRESHOLD
    )
    assert summary.recovery_time_s is not None and summary.recovery_time_s < 1.0
    assert (
        summary.residual_shape_error_1s is not None and summary.residual_shape_error_1s < RECOVERY_THRESHOLD
    )
    assert summary.residual_shape_error_4s is not None and summary.residual_shape_error_4s < 1e-6
    assert summary.min_volume_ratio is not None and summary.min_volume_ratio > 0.5


def test_plain_model_stays_deformed_and_does_not_decay(result: PressReleaseResult) -> None:
    plain, sp = result.summaries[PLAIN], result.summaries[SHAPE_PRESERVING]
    assert plain.recovery_time_s is None
    r1, r4 = plain.residual_shape_error_1s, plain.residual_shape_error_4s
    assert r1 is not None and r4 is not None and sp.residual_shape_error_1s is not None
    assert r1 >= 10 * RECOVERY_THRESHOLD
    assert r1 >= 10 * sp.residual_shape_error_1s
    assert r4 >= 0.9 * r1  # no decay between 1 s and 4 s after release
    trace = result.traces[PLAIN]
    after = trace.t_s >= result.setup.release_s + 1.0
    assert np.min(trace.shape_error[after]) >= 0.9 * r1


def test_both_runs_are_stable_and_finite(result: PressReleaseResult) -> None:
    for variant, trace in result.traces.items():
        assert result.summaries[variant].stable, variant
        for series in (trace.shape_error, trace.volume_ratio, trace.dent_depth_m, trace.energy_j):
            assert np.all(np.isfinite(series)), variant
        assert np.all(np.isfinite(trace.snapshots_m))
        assert trace.t_s[-1] == pytest.approx(result.setup.duration_s)


def test_energy_never_increases_once_unforced(result: PressReleaseResult) -> None:
    for variant, trace in result.traces.items():
        after = trace.t_s >= result.setup.release_s - 1e-12
        energy = trace.energy_j[after]
        rises = np.diff(energy)
        assert np.max(rises) <= 1e-9 * energy[0], variant


def test_unsupported_plain_model_conserves_momentum_except_for_the_press_impulse() -> None:
    overrides = {
        "support.pin": "none",
        "terms.node_damping": False,
        "press.press_s": 0.3,
        "press.duration_s": 0.8,
    }
    res = run_press_release(SCENE, overrides, variants=(PLAIN,))
    setup, trace = res.setup, res.traces[PLAIN]
    impulse = setup.force_n * np.minimum(trace.t_s, setup.release_s)[:, None] * setup.direction
    scale = setup.force_n * setup.release_s
    np.testing.assert_allclose(trace.momentum_kg_m_s, impulse, rtol=0, atol=1e-10 * scale)
    after = trace.t_s >= setup.release_s
    drift = trace.momentum_kg_m_s[after] - trace.momentum_kg_m_s[after][0]
    assert np.max(np.abs(drift)) <= 1e-12 * scale  # unforced: exactly conserved (to round-off)
    # Without a support the net force carries the body away: not the paper's failure mode.
    assert res.summaries[PLAIN].recovery_time_s is None


def test_shape_preserving_model_is_held_by_its_virtual_nodes_without_a_support() -> None:
    overrides = {"support.pin": "none", "press.press_s": 0.5, "press.duration_s": 2.0}
    res = run_press_release(SCENE, overrides, variants=(SHAPE_PRESERVING,))
    trace = res.traces[SHAPE_PRESERVING]
    assert res.summaries[SHAPE_PRESERVING].recovery_time_s is not None
    peak = np.max(np.linalg.norm(trace.momentum_kg_m_s, axis=1))
    assert np.linalg.norm(trace.momentum_kg_m_s[-1]) < 1e-6 * peak


def test_press_stomach_scene_is_stable_at_its_step() -> None:
    built = build_scene(load_scene("press_stomach"))
    assert built.scene.simulation.dt_s < built.stable_dt_s
    res = run_press_release("press_stomach", {"press.press_s": 0.2, "press.duration_s": 0.4})
    assert all(s.stable for s in res.summaries.values())
    assert res.setup.model.pinned.sum() > 0 and not np.any(res.setup.model.pinned[res.setup.patch])


def test_cli_json_carries_the_summary_figures(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["press-release", "--scenario", SCENE, "--json", "--out", str(tmp_path)]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    data = json.loads(last)
    assert data["scenario"] == SCENE
    keys = {
        "dent_depth_end_of_press_m",
        "residual_shape_error_1s",
        "residual_shape_error_4s",
        "min_volume_ratio",
        "recovery_time_s",
        "stable",
    }
    for variant in (PLAIN, SHAPE_PRESERVING):
        figures = data["models"][variant]
        assert keys <= set(figures)
        assert figures["stable"] is True
    assert data["models"][PLAIN]["recovery_time_s"] is None
    assert data["models"][SHAPE_PRESERVING]["recovery_time_s"] < 1.0
    for name in ("timeseries.csv", "curves.png", "snapshots.png", "summary.md"):
        assert (tmp_path / f"{SCENE}_{name}").stat().st_size > 0


def test_cli_json_matches_the_experiment(
    result: PressReleaseResult, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    main(["press-release", "--scenario", SCENE, "--json", "--no-plots", "--out", str(tmp_path)])
    data = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for variant, summary in result.summaries.items():
        assert data["models"][variant]["residual_shape_error_1s"] == summary.residual_shape_error_1s
        assert data["models"][variant]["dent_depth_end_of_press_m"] == summary.dent_depth_end_of_press_m


def test_cli_reports_a_bad_override_without_a_traceback(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["press-release", "--set", "press.force_n=-1", "--out", str(tmp_path)])
    assert code == 2
    assert "force_n" in capsys.readouterr().err


def test_recovery_time_interpolates_the_last_crossing() -> None:
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    e = np.array([0.5, 0.5, 0.03, 0.02, 0.0])  # under 0.025 between t = 2 and t = 3
    assert recovery_time(t, e, release_s=1.0, threshold=0.025) == pytest.approx(1.5)
    assert recovery_time(t, np.full(5, 0.5), release_s=1.0, threshold=0.025) is None
    assert recovery_time(t, np.zeros(5), release_s=1.0, threshold=0.025) == 0.0
    assert recovery_time(t, np.array([0.5, 0.5, 0.0, 0.5, 0.0]), 1.0, 0.025) == pytest.approx(2.95)


def test_bisection_brackets_the_first_failing_force() -> None:
    def fails(force: float) -> bool:
        return force > 0.137

    forces = [0.01, 0.1, 1.0]
    crit, extra = bisect_critical(forces, [fails(f) for f in forces], fails, refine=8)
    assert crit.below_n is not None and crit.above_n is not None and crit.monotonic
    assert crit.below_n <= 0.137 < crit.above_n
    assert crit.above_n / crit.below_n < 10 ** (1 / 2**8) + 1e-9
    assert len(extra) == 8
    none_fail, _ = bisect_critical(forces, [False] * 3, fails)
    assert none_fail.above_n is None and none_fail.estimate_n is None


def test_sweep_and_integrator_study_smoke() -> None:
    short = {"press.press_s": 0.3, "press.duration_s": 0.6}
    sweep = force_sweep(SCENE, (0.01, 1.0), short, refine=1)
    plain = dict(sweep.points[PLAIN])
    assert len(plain) == 3 and all(math.isfinite(f) for f in plain)
    assert sweep.collapse_force_n == 1.0  # the plain sphere turns inside out under 1 N
    study = integrator_study(SCENE, ("explicit_euler", "rk4"), (0.5e-3, 2e-3), short)
    by = {(r.integrator, r.dt_s): r for r in study.rows}
    # Past its stable-step estimate (about 1 ms) explicit Euler diverges; RK4 at 2 ms tracks the reference.
    assert not by["explicit_euler", 2e-3].summary.stable
    assert by["rk4", 2e-3].summary.stable
    deviation = by["rk4", 2e-3].deviation
    assert deviation is not None and deviation < 1e-3


def test_a_pressure_press_is_the_same_load_on_any_mesh() -> None:
    """``[press] load = "pressure"``: each patch vertex carries the pressure times its area (the total is
    the pressure times the patch's area on that mesh); the default shares force_n equally."""
    from cavity_env.scene.build import vertex_areas

    pressure = 100.0
    for level in (2, 3):
        overrides = {"mesh.params.subdivisions": level, "press.load": "pressure", "press.pressure_pa": 100.0}
        built = build_scene(load_scene("press_sphere", overrides))
        setup = press_setup(built)
        area = vertex_areas(built.mesh)[setup.patch]
        f = setup.f_ext()[0]
        np.testing.assert_allclose(f[setup.patch] @ setup.direction, pressure * area, rtol=1e-12)
        assert np.all(np.delete(f, setup.patch, axis=0) == 0.0)
        assert setup.force_n == pytest.approx(pressure * area.sum())
    plain = press_setup(build_scene(load_scene("press_sphere")))
    f = plain.f_ext()[0]
    assert np.all(f[plain.patch] @ plain.direction == plain.force_n / len(plain.patch))

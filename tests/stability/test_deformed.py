"""The stable step from deformed states: every shipped scene at its largest admissible deformation.

A reach scene's largest admissible deformation is every probe at its largest force (normal push, and
the friction cone's edge where it has tangential components; a grasp probe also pulls), held for a
whole episode; an experiment's is its press held for ``press_s``. Each runs at the scene's own step and
must stay stable, and the step must be within the limit of the model linearised at the state reached
(:func:`cavity_env.physics.stable_step.stable_dt_at`) and that limit above
:data:`~cavity_env.physics.stable_step.DEFORMED_MARGIN` of the rest estimate (what ``build_scene``
relies on, through ``accepted_dt``).
"""

from __future__ import annotations

import numpy as np
import pytest

from cavity_env.envs.reach import CavityReachEnv
from cavity_env.experiments.press_release import press_setup
from cavity_env.physics import Control, Simulator, guard
from cavity_env.physics.stable_step import (
    DEFORMED_MARGIN,
    accepted_dt,
    deformed_top_mode,
    stable_dt,
    stable_dt_at,
    top_mode,
)
from cavity_env.scene import SceneError, build_scene, load_scene
from tests.conftest import sphere_model

REACH = ("sphere", "stomach", "colon", "balloon", "stomach_inclusion", "stomach_on_table")
EXPERIMENTS = ("press_sphere", "press_stomach")


def _largest_actions(env: CavityReachEnv) -> list[np.ndarray]:
    probes = env.task.scene.probes
    per = env.action_space.shape[0] // probes.count
    out = []
    for sign in (1.0, -1.0) if probes.mode == "grasp" else (1.0,):
        a = np.zeros(env.action_space.shape, dtype=np.float32)
        a[::per] = sign
        if per == 3:
            a[1::per] = 1.0  # the tangential part at the edge of the friction cone
        out.append(a)
    return out


@pytest.mark.parametrize("name", REACH)
def test_reach_scene_stays_stable_with_its_probes_at_their_largest_force(name: str) -> None:
    env = CavityReachEnv(name)
    scene, model = env.task.scene, env.task.model
    rest = stable_dt(model, scene.simulation.integrator)
    for seed in (0, 1):
        for action in _largest_actions(env):
            env.reset(seed=seed)
            for _ in range(scene.episode.max_steps):
                _, _, terminated, _, info = env.step(action)
                assert not info["unstable"]
                if terminated:
                    break
            x = env.batch.physics.x[0]
            assert float(env.batch.shape_error[0]) > 0.03  # it is deformed
            limit = stable_dt_at(model, scene.simulation.integrator, x)
            assert scene.simulation.dt_s <= limit
            assert limit >= DEFORMED_MARGIN * rest


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_experiment_stays_stable_with_its_press_held(name: str) -> None:
    built = build_scene(load_scene(name))
    setup = press_setup(built)
    model, sim = built.model, built.scene.simulation
    run = Simulator(model, dt_s=sim.dt_s, substeps=setup.press_steps, integrator=sim.integrator)
    state = run.advance(model.state(), Control(setup.f_ext()))
    assert not guard.unstable_mask(model, state.x, state.v)[0]
    limit = stable_dt_at(model, sim.integrator, state.x[0])
    assert sim.dt_s <= limit and limit >= DEFORMED_MARGIN * built.stable_dt_s


def test_deformed_mode_at_rest_is_the_rest_mode() -> None:
    model = sphere_model(2, pinned=[0, 3], kd_shape=0.0)
    at_rest, mode = deformed_top_mode(model, model.rest_positions), top_mode(model)
    assert at_rest.omega == pytest.approx(mode.omega, rel=1e-9)
    assert at_rest.damping_rate == pytest.approx(mode.damping_rate, rel=1e-6)


def test_stretched_springs_stiffen_the_top_mode() -> None:
    """Inflated by 30 %, each spring adds ks (1 - r / L) across itself: the limit falls below rest's."""
    model = sphere_model(2, ks_shape=0.0, gamma=0.0, kd=0.0)
    inflated = 1.3 * model.rest_positions
    assert deformed_top_mode(model, inflated).omega > 1.03 * top_mode(model).omega
    assert stable_dt_at(model, "rk4", inflated) < stable_dt(model, "rk4")


def test_build_refuses_a_step_past_the_margin() -> None:
    built = build_scene(load_scene("sphere"))
    dt = 0.95 * built.stable_dt_s
    with pytest.raises(SceneError, match=r"less the margin kept for deformed states"):
        build_scene(load_scene("sphere", {"simulation.dt_s": dt}))
    allowed = {"simulation.dt_s": dt, "simulation.allow_unstable_dt": True}
    assert build_scene(load_scene("sphere", allowed)).scene.simulation.dt_s == dt
    accepted = accepted_dt(built.model, "rk4")
    assert accepted == pytest.approx(DEFORMED_MARGIN * built.stable_dt_s, rel=0.03)  # lightly damped
    assert build_scene(load_scene("sphere", {"simulation.dt_s": accepted}))

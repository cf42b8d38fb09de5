"""How users reach the envs: ids per scene, scene kinds, overrides, unknown keywords, reset options."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import cavity_env
from cavity_env.envs import CavityReachEnv, CavityReachVectorEnv
from cavity_env.scene import SceneError, list_scenarios, load_scene


def test_every_shipped_rl_scene_has_its_own_id_and_experiments_none() -> None:
    """``RL_SCENES`` is exactly the shipped scenes of kind 'reach'; each id makes its scene."""
    kinds = {name: load_scene(name).kind for name in list_scenarios()}
    assert set(cavity_env.RL_SCENES) == {n for n, k in kinds.items() if k == "reach"}
    assert {n for n, k in kinds.items() if k == "experiment"} == {"press_sphere", "press_stomach"}
    for name in cavity_env.RL_SCENES:
        env = gym.make(cavity_env.REACH_IDS[name])
        assert env.unwrapped.task.scene.name == name  # type: ignore[attr-defined]
        assert env.spec is not None and env.spec.max_episode_steps == load_scene(name).episode.max_steps
    vec = gym.make_vec("CavityReach-Colon-v0", num_envs=2, vectorization_mode="vector_entry_point")
    assert isinstance(vec, CavityReachVectorEnv) and vec.task.scene.name == "colon"


@pytest.mark.parametrize("name", ["press_sphere", "press_stomach"])
def test_an_experiment_scene_given_to_an_env_says_so(name: str) -> None:
    """Not a message about some key it lacks: the scene is an experiment, and how to run it."""
    with pytest.raises(SceneError, match=rf"is an experiment .*cavity-env press-release --scenario {name}"):
        gym.make("CavityReach-v0", scenario=name)
    with pytest.raises(SceneError, match="is an experiment"):
        CavityReachVectorEnv(2, scenario=name)


def test_overrides_argument_dotted_shorthand_and_unknown_keywords() -> None:
    """``overrides={...}`` and dotted keywords set scene keys; any other keyword is a TypeError (as
    TorchRL's GymEnv probing ``frameskip`` expects), and a key given twice is refused."""
    env = gym.make("CavityReach-v0", overrides={"material.ks": 80.0}, **{"probes.count": 3})
    scene = env.unwrapped.task.scene  # type: ignore[attr-defined]
    assert scene.material.ks == 80.0 and scene.probes.count == 3
    with pytest.raises(TypeError, match="unexpected keyword argument 'frameskip'"):
        gym.make("CavityReach-v0", frameskip=4)
    with pytest.raises(TypeError, match="unexpected keyword argument 'frameskip'"):
        CavityReachVectorEnv(2, frameskip=4)
    with pytest.raises(TypeError, match="both in overrides"):
        CavityReachEnv(overrides={"material.ks": 80.0}, **{"material.ks": 90.0})
    with pytest.raises(TypeError, match="overrides must be a mapping"):
        CavityReachEnv(overrides=[("material.ks", 80.0)])  # type: ignore[arg-type]
    with pytest.raises(SceneError, match="unknown key"):
        CavityReachEnv(overrides={"material.kss": 80.0})


def test_reset_options_choose_sites_and_scale_the_material() -> None:
    """``sites`` fixes the probe sites of the episode; ``material_scale`` stiffens the material for the
    episode (a stiffer body settles to smaller goals), and the next plain reset returns to the scene's."""
    env = CavityReachEnv("sphere")
    sites = env.task.candidates[[3, 40]]
    env.reset(seed=0, options={"sites": sites})
    assert env.batch.sites[0].tolist() == sites.tolist()
    env.reset(seed=0)
    soft_goal = np.abs(env.batch.desired[0]).max()
    # 3x: at 4x the sphere's step is 0.94 of the stiffer model's estimate, past DEFORMED_MARGIN
    env.reset(seed=0, options={"material_scale": 3.0})
    assert env.task.scene.material.ks == 3.0 * load_scene("sphere").material.ks
    assert np.abs(env.batch.desired[0]).max() < 0.5 * soft_goal
    env.step(env.action_space.sample())
    env.reset(seed=0)
    assert env.task.scene.material.ks == load_scene("sphere").material.ks
    assert np.abs(env.batch.desired[0]).max() == soft_goal


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"site": [1, 2]}, "unknown key.*'site'"),
        ({"sites": [1]}, "must be 2 vertex indices"),
        ({"sites": [0, 0]}, "not probe candidates|distinct"),
        ({"sites": [1.5, 2.0]}, "vertex indices"),
        ({"material_scale": 0.0}, "out of range"),
        ({"material_scale": "x"}, "must be a number"),
        ({"material_scale": 1e3}, "material_scale"),
    ],
)
def test_bad_reset_options_are_clear_errors_that_change_nothing(options: dict, match: str) -> None:
    """Each bad option names itself; the env's state, generator and task are as before."""
    env = CavityReachEnv("sphere")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    before = (
        env.batch.physics.x.copy(),
        env.batch.desired.copy(),
        env.np_random.bit_generator.state,
        env.task,
    )
    with pytest.raises(ValueError, match=match):
        env.reset(options=options)
    after = (env.batch.physics.x, env.batch.desired, env.np_random.bit_generator.state, env.task)
    assert np.array_equal(before[0], after[0]) and np.array_equal(before[1], after[1])
    assert before[2] == after[2] and before[3] is after[3]
    env.step(env.action_space.sample())  # the episode goes on


def test_vector_reset_options() -> None:
    """Sites for the envs reset; a material scale only with every env reset (the model is shared)."""
    vec = CavityReachVectorEnv(3, "sphere")
    sites = vec.task.candidates[[3, 40]]
    vec.reset(seed=0, options={"sites": sites})
    assert (vec.batch.sites == sites).all()
    vec.reset(seed=0, options={"material_scale": 2.0})
    assert vec.task.scene.material.ks == 2.0 * load_scene("sphere").material.ks
    with pytest.raises(ValueError, match="reset all envs"):
        vec.reset(options={"material_scale": 3.0, "reset_mask": np.array([True, False, False])})
    with pytest.raises(ValueError, match="unknown key"):
        vec.reset(options={"mask": np.ones(3, dtype=bool)})

"""cavity-env: a Gymnasium environment for contact manipulation of hollow soft organs.

Importing the package registers the environment ids; it does no other work.

``CavityReach-v0`` is registered without a ``max_episode_steps``: its entry point
(:func:`cavity_env.envs.reach.make_reach_env`) wraps the env in Gymnasium's ``TimeLimit`` with the
loaded scene's ``[episode] max_steps``, so every scene (and an ``episode.max_steps`` override) gets
its own limit. Each shipped RL scene has its own id too (``CavityReach-Stomach-v0``, ...:
:data:`RL_SCENES`). Its vector entry point (:class:`cavity_env.envs.vector.CavityReachVectorEnv`) steps
``num_envs`` envs in one batched physics call: ``gymnasium.make_vec("CavityReach-v0", num_envs=B,
vectorization_mode="vector_entry_point", scenario=..., overrides={...})``.
"""

import gymnasium

__version__ = "0.1.0"

RL_SCENES = ("sphere", "stomach", "colon", "balloon", "stomach_inclusion")
"""The shipped RL scenes (``kind = "reach"``), each also registered as ``CavityReach-<Name>-v0``."""

gymnasium.register(
    id="CavityReach-v0",
    entry_point="cavity_env.envs.reach:make_reach_env",
    vector_entry_point="cavity_env.envs.vector:CavityReachVectorEnv",
    max_episode_steps=None,
)
for _scene in RL_SCENES:
    gymnasium.register(
        id=f"CavityReach-{_scene.capitalize()}-v0",
        entry_point="cavity_env.envs.reach:make_reach_env",
        vector_entry_point="cavity_env.envs.vector:CavityReachVectorEnv",
        max_episode_steps=None,
        kwargs={"scenario": _scene},
    )

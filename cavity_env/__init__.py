"""cavity-env: a Gymnasium environment for contact manipulation of hollow soft organs.

Importing the package registers the environment ids; it does no other work.

``CavityReach-v0`` is registered without a ``max_episode_steps``: its entry point
(:func:`cavity_env.envs.reach.make_reach_env`) wraps the env in Gymnasium's ``TimeLimit`` with the
loaded scene's ``[episode] max_steps``, so every scene (and an ``episode.max_steps`` override) gets
its own limit. Each shipped RL scene has its own id too (``CavityReach-Stomach-v0``, ...:
:data:`RL_SCENES`). Its vector entry point (:class:`cavity_env.envs.vector.CavityReachVectorEnv`) steps
``num_envs`` envs in one batched physics call: ``gymnasium.make_vec("CavityReach-v0", num_envs=B,
vectorization_mode="vector_entry_point", scenario=..., overrides={...})``.

``CavityToolReach-v0`` (:mod:`cavity_env.envs.tool_reach`) is the tool task, registered the same
way: rigid tools the agent moves, forces from contact (:data:`TOOL_SCENES`).
"""

import gymnasium

__version__ = "0.1.0"

RL_SCENES = ("sphere", "stomach", "colon", "balloon", "stomach_inclusion", "stomach_on_table")
"""The shipped RL scenes (``kind = "reach"``), each also registered as ``CavityReach-<Name>-v0``."""

TOOL_SCENES = ("sphere_tool", "stomach_tools", "stomach_plane")
"""The shipped tool scenes (``kind = "tool_reach"``), each also registered by name:
``CavityToolReach-Sphere-v0``, ``CavityToolReach-Stomach-v0``, ``CavityToolReach-StomachPlane-v0``."""

TOOL_IDS = {
    "sphere_tool": "CavityToolReach-Sphere-v0",
    "stomach_tools": "CavityToolReach-Stomach-v0",
    "stomach_plane": "CavityToolReach-StomachPlane-v0",
}
"""The id of each shipped tool scene (``CavityToolReach-v0`` is the first, ``sphere_tool``)."""

gymnasium.register(
    id="CavityReach-v0",
    entry_point="cavity_env.envs.reach:make_reach_env",
    vector_entry_point="cavity_env.envs.vector:CavityReachVectorEnv",
    max_episode_steps=None,
)
REACH_IDS = {
    scene: "CavityReach-" + "".join(w.capitalize() for w in scene.split("_")) + "-v0" for scene in RL_SCENES
}
"""The id of each shipped reach scene: ``stomach_on_table`` is ``CavityReach-StomachOnTable-v0``."""

for _scene, _reach_id in REACH_IDS.items():
    gymnasium.register(
        id=_reach_id,
        entry_point="cavity_env.envs.reach:make_reach_env",
        vector_entry_point="cavity_env.envs.vector:CavityReachVectorEnv",
        max_episode_steps=None,
        kwargs={"scenario": _scene},
    )
gymnasium.register(
    id="CavityToolReach-v0",
    entry_point="cavity_env.envs.tool_reach:make_tool_reach_env",
    vector_entry_point="cavity_env.envs.tool_reach:CavityToolReachVectorEnv",
    max_episode_steps=None,
)
for _scene, _id in TOOL_IDS.items():
    gymnasium.register(
        id=_id,
        entry_point="cavity_env.envs.tool_reach:make_tool_reach_env",
        vector_entry_point="cavity_env.envs.tool_reach:CavityToolReachVectorEnv",
        max_episode_steps=None,
        kwargs={"scenario": _scene},
    )

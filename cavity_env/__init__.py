"""cavity-env: a Gymnasium environment for contact manipulation of hollow soft organs.

Importing the package registers the environment ids; it does no other work.

``CavityReach-v0`` is registered without a ``max_episode_steps``: its entry point
(:func:`cavity_env.envs.reach.make_reach_env`) wraps the env in Gymnasium's ``TimeLimit`` with the
loaded scene's ``[episode] max_steps``, so every scene (and an ``episode.max_steps`` override) gets
its own limit.
"""

import gymnasium

__version__ = "0.1.0"

gymnasium.register(
    id="CavityReach-v0",
    entry_point="cavity_env.envs.reach:make_reach_env",
    max_episode_steps=None,
)

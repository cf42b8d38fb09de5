"""Envs layer: the reach task's batched core, the Gymnasium env, the native vector env, rendering (lazily)."""

from cavity_env.envs.core import Batch, new_batch, reset, step_batch
from cavity_env.envs.loading import load_task
from cavity_env.envs.reach import CavityReachEnv, make_reach_env
from cavity_env.envs.task import (
    REWARD_TERMS,
    Episodes,
    Evaluation,
    Task,
    action_space,
    observation_layout,
    observation_space,
)
from cavity_env.envs.vector import CavityReachVectorEnv, StepArrays

__all__ = [
    "REWARD_TERMS",
    "Batch",
    "CavityReachEnv",
    "CavityReachVectorEnv",
    "Episodes",
    "Evaluation",
    "StepArrays",
    "Task",
    "action_space",
    "load_task",
    "make_reach_env",
    "new_batch",
    "observation_layout",
    "observation_space",
    "reset",
    "step_batch",
]

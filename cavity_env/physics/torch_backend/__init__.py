"""The torch backend of the batched physics: the same model on ``(B, N, 3)`` tensors, with gradients.

Everything the NumPy reference computes - the force terms of :mod:`cavity_env.physics.forces`, the
tool and plane contact of :mod:`cavity_env.physics.contact`, the fixed-step explicit integrators - on
torch tensors in float64 or float32, on the CPU or a CUDA device, equal to the reference to round-off
in float64 and differentiable by autograd. Importing this package imports torch (install the
``torch`` extra: ``pip install "cavity-env[torch]"``); nothing else in :mod:`cavity_env` does.

- :class:`TorchModel`: a :class:`~cavity_env.physics.model.Model` as tensors, with the material
  constants as (differentiable) tensors.
- :func:`advance`, :func:`sense`, :func:`rollout`: one control period, the tool force sensor, and a
  differentiable multi-period rollout with gradient checkpointing.
- :func:`identify_material`: recover ``ks`` and ``ks_shape`` from observed marker trajectories.

``Simulator(model, ..., backend="torch")`` runs the envs on this backend unchanged (NumPy in and out).
"""

try:
    import torch  # noqa: F401
except ImportError as err:  # torch is an optional extra
    raise ImportError(
        "the torch backend needs torch, which cavity-env does not install by default:"
        ' pip install "cavity-env[torch]"'
    ) from err

from cavity_env.physics.torch_backend.contact import TorchToolContact, plane_contact, tool_contact
from cavity_env.physics.torch_backend.forces import acceleration, enclosed_volume, total_force
from cavity_env.physics.torch_backend.identify import (
    Experiment,
    Identified,
    identify_material,
    press_release_experiment,
)
from cavity_env.physics.torch_backend.model import PARAMETERS, TorchModel, resolve_device, torch_dtype
from cavity_env.physics.torch_backend.simulate import STEPPERS, Rollout, advance, dynamics, rollout, sense

__all__ = [
    "PARAMETERS",
    "STEPPERS",
    "Experiment",
    "Identified",
    "Rollout",
    "TorchModel",
    "TorchToolContact",
    "acceleration",
    "advance",
    "dynamics",
    "enclosed_volume",
    "identify_material",
    "plane_contact",
    "press_release_experiment",
    "resolve_device",
    "rollout",
    "sense",
    "tool_contact",
    "torch_dtype",
    "total_force",
]

"""Material identification: recover material constants from observed marker trajectories by gradients.

The sim-to-real use of the differentiable rollout: given where some surface points (markers) were at
the end of each control period while known forces acted, find the constants (``ks``, ``ks_shape``,
any of :data:`~cavity_env.physics.torch_backend.model.PARAMETERS`) whose simulated markers match.
The loss is the mean squared marker error over the trajectory, in units of the observed motion's RMS
(so its scale does not depend on the experiment); the unknowns are the logarithms of the constants
relative to the initial guess (positive, and of order one whatever their units), fitted by L-BFGS
with a strong-Wolfe line search (:class:`torch.optim.LBFGS`): a handful of parameters and a smooth,
deterministic loss are what quasi-Newton methods are for, with no learning rate to tune.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import torch

from cavity_env.physics.torch_backend.model import PARAMETERS, TorchModel
from cavity_env.physics.torch_backend.simulate import rollout

Tensor = torch.Tensor


@dataclass(frozen=True)
class Experiment:
    """What was done to the body and where its markers were observed; tensors of the model's dtype."""

    x0: Tensor
    """Start positions, (B, N, 3), m."""
    v0: Tensor
    """Start velocities, (B, N, 3), m/s."""
    markers: Tensor
    """Observed vertex indices, (M,), int64."""
    dt_s: float
    """Physics step, s."""
    substeps: int
    """Steps per control period."""
    periods: int
    """Control periods K."""
    f_ext: Tensor | None = None
    """Per-vertex forces of each period, (K, B, N, 3), N."""
    tool_position: Tensor | None = None
    """Tool tips at the start of each period, (K, B, T, 3), m."""
    tool_velocity: Tensor | None = None
    """Tool velocities over each period, (K, B, T, 3), m/s."""
    integrator: str = "rk4"
    checkpoint_every: int | None = None
    """Steps per checkpointed run of the rollout (long experiments; see ``rollout``)."""

    def markers_of(self, tm: TorchModel) -> Tensor:
        """The simulated markers of ``tm`` over the experiment, (K + 1, B, M, 3), m."""
        out = rollout(
            tm,
            self.x0,
            self.v0,
            self.dt_s,
            self.substeps,
            self.periods,
            integrator=self.integrator,
            f_ext=self.f_ext,
            tool_position=self.tool_position,
            tool_velocity=self.tool_velocity,
            checkpoint_every=self.checkpoint_every,
        )
        return out.x[:, :, self.markers]


@dataclass(frozen=True)
class Identified:
    """The result of :func:`identify_material`."""

    params: dict[str, float]
    """The fitted constants, in the model's units (N/m for ks, ks_shape)."""
    loss: float
    """Final loss: mean squared marker error over the observed motion's mean square."""
    rms_error_m: float
    """Final RMS marker error, m."""
    evaluations: int
    """Rollouts run (forward and backward)."""
    history: list[dict[str, float]] = field(default_factory=list)
    """Loss and constants at every evaluation."""


def identify_material(
    tm: TorchModel,
    experiment: Experiment,
    observed: Tensor,
    initial: Mapping[str, float],
    *,
    max_evaluations: int = 60,
    tolerance: float = 1e-12,
) -> Identified:
    """Fit the constants named in ``initial`` (starting there) so that ``experiment`` run on ``tm``
    reproduces the ``observed`` marker positions (K + 1, B, M, 3), m.

    The other constants stay those of ``tm``. Stops after ``max_evaluations`` rollouts or when the loss
    changes by less than ``tolerance`` between iterations.
    """
    names: Sequence[str] = list(initial)
    unknown = sorted(set(names) - set(PARAMETERS))
    if unknown or not names:
        raise ValueError(f"initial: {unknown or 'nothing'} to fit; allowed: {list(PARAMETERS)}")
    for name in names:
        if not (math.isfinite(initial[name]) and initial[name] > 0):
            raise ValueError(f"initial[{name!r}] = {initial[name]!r} must be finite and > 0")
    want = (experiment.periods + 1, experiment.x0.shape[0], experiment.markers.shape[0], 3)
    if tuple(observed.shape) != want:
        raise ValueError(f"observed: shape {tuple(observed.shape)}, expected {want} (K + 1, B, M, 3)")
    observed = observed.to(tm.dtype)
    motion = observed - observed[:1]
    scale = float((motion**2).mean())
    if not scale > 0:
        raise ValueError("observed: the markers never move, so no constant can be identified")
    start = torch.tensor([math.log(initial[n]) for n in names], dtype=tm.dtype, device=tm.device)
    theta = torch.zeros(len(names), dtype=tm.dtype, device=tm.device, requires_grad=True)
    history: list[dict[str, float]] = []

    def constants() -> dict[str, Tensor]:
        values = torch.exp(start + theta)
        return {n: values[i] for i, n in enumerate(names)}

    def closure() -> Tensor:
        optimizer.zero_grad()
        params = constants()
        error = experiment.markers_of(tm.replace(**params)) - observed
        loss = (error**2).mean() / scale
        loss.backward()
        history.append({"loss": float(loss.detach()), **{n: float(p.detach()) for n, p in params.items()}})
        return loss

    optimizer = torch.optim.LBFGS(
        [theta],
        lr=1.0,
        max_iter=max_evaluations,
        max_eval=max_evaluations,
        tolerance_grad=1e-14,
        tolerance_change=tolerance,
        history_size=10,
        line_search_fn="strong_wolfe",
    )
    optimizer.step(closure)
    with torch.no_grad():
        params = constants()
        error = experiment.markers_of(tm.replace(**params)) - observed
        loss = float((error**2).mean() / scale)
        rms = float(torch.sqrt((error**2).sum(-1).mean()))
    return Identified({n: float(p) for n, p in params.items()}, loss, rms, len(history), history)


def press_release_experiment(
    tm: TorchModel,
    *,
    force_n: float = 0.3,
    press_periods: int = 10,
    release_periods: int = 10,
    substeps: int = 10,
    dt_s: float = 2e-3,
    markers: int = 16,
    cap_fraction: float = 0.2,
) -> Experiment:
    """A press and a release from rest: ``force_n`` N in total, spread evenly over the vertices of the
    top cap (the ``cap_fraction`` of the height below the highest vertex), pointing down and a little
    sideways, held for ``press_periods`` control periods, then ``release_periods`` without it; B = 1.
    ``markers`` free vertices, evenly spread over the vertex order, are observed."""
    x0, v0 = tm.state(1)
    z = tm.rest_positions[:, 2]
    top = z >= z.max() - cap_fraction * (z.max() - z.min())
    direction = torch.tensor([0.3, 0.0, -1.0], dtype=tm.dtype, device=tm.device)
    per_vertex = force_n * direction / torch.linalg.norm(direction) / top.sum()
    press = torch.where(top[:, None], per_vertex, torch.zeros_like(per_vertex))
    periods = press_periods + release_periods
    f_ext = torch.zeros((periods, 1, tm.n_vertices, 3), dtype=tm.dtype, device=tm.device)
    f_ext[:press_periods, 0] = press
    free = torch.nonzero(tm.inv_mass > 0)[:, 0]
    chosen = free[torch.linspace(0, free.shape[0] - 1, markers, device=tm.device).round().long()]
    return Experiment(x0, v0, chosen, dt_s, substeps, periods, f_ext=f_ext)

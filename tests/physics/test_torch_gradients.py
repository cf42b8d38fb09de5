"""Gradients of rollouts by autograd equal central finite differences (float64, 42-vertex sphere, every
force term on, bending included): with respect to per-vertex forces, tool positions and velocities, the
initial state and the material constants, through tool and plane contact and through the eq. 3
damping's small-|dx| branch; gradient checkpointing changes the memory, not the gradients."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from cavity_env.physics import Model, Terms  # noqa: E402
from cavity_env.physics.contact import ContactLaw, Planes, Tools  # noqa: E402
from cavity_env.physics.torch_backend import TorchModel, rollout  # noqa: E402
from tests.conftest import sphere_model  # noqa: E402

R = 0.05
PINNED = [0, 7]
REL = 1e-6
X_STEP = 1e-7  # m: the finite-difference step in positions (see assert_matches_finite_differences)
MATERIALS = ("ks", "kd", "ks_shape", "kd_shape", "gamma", "bulk_modulus_pa", "bending_rigidity")
Loss = Callable[[dict[str, "torch.Tensor"]], "torch.Tensor"]


def _model(**params: object) -> Model:
    base = {"kd_shape": 0.02, "bulk_modulus_pa": 2e3, "target_volume_ratio": 1.1, "bending_rigidity": 2e-4}
    terms = Terms(gravity=True, volume=True, bending=True)
    return sphere_model(1, radius_m=R, pinned=PINNED, terms=terms, **{**base, **params})


def assert_matches_finite_differences(
    loss: Loss, inputs: dict[str, torch.Tensor], steps: dict[str, float] | None = None, seed: int = 0
) -> None:
    """For every input, the autograd directional derivative along a random direction ``d`` equals the
    finite difference to ``REL``: central differences ``D(h) = (L(p + h d) - L(p - h d)) / 2h`` at
    ``h`` and ``h / 2``, Richardson-extrapolated (``(4 D(h/2) - D(h)) / 3``, error O(h^4)). ``h`` is
    1e-4 of the input's largest magnitude unless ``steps`` names it.

    Why the extrapolation and the small position steps: a vertex swinging past its virtual node turns
    the eq. 3 damping's direction ``dx / |dx|`` within microns, so a rollout's curvature in the state
    is large (a plain central difference in ``x0`` was off by 5e-4 at h = 1e-6 m, 5.5e-6 at 1e-7 m),
    while a step small enough for the plain difference leaves round-off of ~1e-6 in the derivatives
    of weak parameters (``ks_shape`` here).
    """
    leaves = {k: t.detach().clone().requires_grad_(True) for k, t in inputs.items()}
    value = loss(leaves)
    grads = torch.autograd.grad(value, list(leaves.values()))
    gen = torch.Generator().manual_seed(seed)
    for (name, t), g in zip(inputs.items(), grads, strict=True):
        assert torch.all(torch.isfinite(g)), f"{name}: non-finite gradient"
        d = torch.randn(t.shape, generator=gen, dtype=t.dtype)
        h = (steps or {}).get(name, 1e-4 * max(float(t.abs().max()), 1e-3))

        def central(step: float, t: torch.Tensor = t, d: torch.Tensor = d, name: str = name) -> float:
            with torch.no_grad():
                plus = loss({**inputs, name: t + step * d})
                minus = loss({**inputs, name: t - step * d})
            return float((plus - minus) / (2 * step))

        fd = (4 * central(h / 2) - central(h)) / 3
        ad = float((g * d).sum())
        assert fd != 0.0, f"{name}: the loss does not depend on it (a test that cannot fail)"
        assert abs(ad - fd) <= REL * abs(fd), f"{name}: autograd {ad:.12g} vs finite differences {fd:.12g}"


@pytest.mark.parametrize("integrator", ["rk4", "semi_implicit_euler", "explicit_euler"])
def test_gradients_without_contact(integrator: str) -> None:
    """Goal error and kinetic energy after 3 periods w.r.t. forces, initial state and every constant."""
    model = _model()
    tm = TorchModel.from_model(model)
    rng = np.random.default_rng(0)
    b, k = 2, 3
    x0 = tm.rest_positions + 1e-3 * torch.tensor(rng.standard_normal((b, tm.n_vertices, 3)))
    v0 = 0.05 * torch.tensor(rng.standard_normal((b, tm.n_vertices, 3)))
    f_ext = 0.02 * torch.tensor(rng.standard_normal((k, b, tm.n_vertices, 3)))
    goal = tm.rest_positions + 2e-3 * torch.tensor(rng.standard_normal((tm.n_vertices, 3)))
    dt = 5e-4 if integrator == "explicit_euler" else 1e-3

    def loss(p: dict[str, torch.Tensor]) -> torch.Tensor:
        materials = {name: p[name] for name in MATERIALS}
        out = rollout(
            tm.replace(**materials), p["x0"], p["v0"], dt, 4, k, integrator=integrator, f_ext=p["f_ext"]
        )
        goal_error = ((out.x[-1] - goal) ** 2).sum()
        kinetic = 0.5 * (tm.mass[:, None] * out.v[-1] ** 2).sum()
        return goal_error / R**2 + kinetic / 1e-4

    params = {name: getattr(tm, name) for name in MATERIALS}
    assert_matches_finite_differences(loss, {"x0": x0, "v0": v0, "f_ext": f_ext, **params}, {"x0": X_STEP})


def _contact_model() -> Model:
    """Two tools (a ball, a capsule), damping and friction, and a tilted plane under the sphere."""
    law = ContactLaw(5e3, damping=0.5, friction=0.3, slip_velocity=0.5)
    tools = Tools([0.006, 0.008], [0.0, 0.03], [[0.0, 0.0, 1.0], [1.0, 0.2, 0.3]], law)
    plane = Planes([[0.0, 0.0, -0.98 * R]], [[0.05, 0.0, 1.0]], ContactLaw(3e3, damping=1.0, friction=0.2))
    return _model(tools=tools, planes=plane)


def test_gradients_through_tool_and_plane_contact() -> None:
    """Contact force on the tools, goal error and energy w.r.t. tool poses, velocities, forces and state."""
    model = _contact_model()
    tm = TorchModel.from_model(model)
    rng = np.random.default_rng(1)
    b, k, n = 2, 2, tm.n_vertices
    x0 = tm.rest_positions + 3e-4 * torch.tensor(rng.standard_normal((b, n, 3)))
    x0[:, PINNED] = tm.rest_positions[PINNED]
    v0 = 0.02 * torch.tensor(rng.standard_normal((b, n, 3)))
    v0[:, PINNED] = 0.0
    top = tm.rest_positions[int(torch.argmax(tm.rest_positions[:, 2]))]
    side = tm.rest_positions[int(torch.argmax(tm.rest_positions[:, 0]))]
    tip0 = torch.stack([top * (1 + (0.006 - 0.0015) / R), side * (1 + (0.008 - 0.001) / R)])
    tips = tip0 + 2e-4 * torch.tensor(rng.standard_normal((k, b, 2, 3)))
    tool_v = torch.tensor([[0.0, 0.0, -0.2], [-0.2, 0.0, 0.0]]) * (
        1 + 0.2 * torch.tensor(rng.standard_normal((k, b, 2, 1)))
    )
    f_ext = 0.01 * torch.tensor(rng.standard_normal((k, b, n, 3)))
    goal = tm.rest_positions + 1e-3 * torch.tensor(rng.standard_normal((n, 3)))

    def loss(p: dict[str, torch.Tensor]) -> torch.Tensor:
        out = rollout(
            tm.replace(ks=p["ks"]),
            p["x0"],
            v0,
            2e-4,
            5,
            k,
            f_ext=p["f_ext"],
            tool_position=p["tips"],
            tool_velocity=p["tool_v"],
        )
        assert out.tool_force is not None
        pressing = out.tool_force[..., 2].sum() - out.tool_force[..., 0].sum()
        kinetic = 0.5 * (tm.mass[:, None] * out.v[-1] ** 2).sum()
        return pressing + ((out.x[-1] - goal) ** 2).sum() / R**2 + kinetic / 1e-4

    with torch.no_grad():
        out = rollout(tm, x0, v0, 2e-4, 5, k, f_ext=f_ext, tool_position=tips, tool_velocity=tool_v)
        assert out.tool_force is not None
        assert bool(torch.all(out.tool_force.norm(dim=-1) > 0.01)), "every tool must be in contact"
    inputs = {"tips": tips, "tool_v": tool_v, "f_ext": f_ext, "x0": x0, "ks": tm.ks}
    assert_matches_finite_differences(loss, inputs, {"x0": X_STEP, "tips": X_STEP})


def test_gradients_through_the_shape_damping_branch_at_rest() -> None:
    """From the rest shape (|dx| = 0: the eq. 3 damping's small-|dx| branch at the first stage) with
    moving vertices: finite gradients that equal finite differences w.r.t. v0, kd_shape and forces."""
    model = _model(kd_shape=0.5)
    tm = TorchModel.from_model(model)
    rng = np.random.default_rng(2)
    b, k = 2, 2
    x0, _ = tm.state(b)
    v0 = 0.1 * torch.tensor(rng.standard_normal(x0.shape))
    v0[:, PINNED] = 0.0
    f_ext = 0.02 * torch.tensor(rng.standard_normal((k, b, tm.n_vertices, 3)))
    goal = tm.rest_positions + 1e-3 * torch.tensor(rng.standard_normal((tm.n_vertices, 3)))

    def loss(p: dict[str, torch.Tensor]) -> torch.Tensor:
        out = rollout(tm.replace(kd_shape=p["kd_shape"]), x0, p["v0"], 1e-3, 3, k, f_ext=p["f_ext"])
        return ((out.x[-1] - goal) ** 2).sum() / R**2 + 0.5 * (tm.mass[:, None] * out.v[-1] ** 2).sum() / 1e-4

    assert_matches_finite_differences(loss, {"v0": v0, "kd_shape": tm.kd_shape, "f_ext": f_ext})
    # the branch is what the first stage reads: with x0 at rest its damping force is exactly 0
    from cavity_env.physics.torch_backend.forces import shape_spring_force

    assert bool(torch.all(shape_spring_force(tm, x0, v0) == 0))


def _saved_bytes(fn: Callable[[], torch.Tensor]) -> tuple[int, torch.Tensor]:
    """Bytes of the distinct storages autograd keeps for the backward pass of ``fn()``."""
    storages: dict[int, int] = {}

    def pack(t: torch.Tensor) -> torch.Tensor:
        s = t.untyped_storage()
        storages[s.data_ptr()] = s.nbytes()
        return t

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        value = fn()
    return sum(storages.values()), value


def test_checkpointing_keeps_the_gradients_and_cuts_the_memory() -> None:
    model = _model()
    tm = TorchModel.from_model(model)
    rng = np.random.default_rng(3)
    x0, v0 = tm.state(2)
    k, substeps = 6, 10
    f = (0.02 * torch.tensor(rng.standard_normal((k, 2, tm.n_vertices, 3)))).requires_grad_(True)
    ks = tm.ks.clone().requires_grad_(True)
    grads, memory = {}, {}
    for every in (None, 5):

        def run(every: int | None = every) -> torch.Tensor:
            out = rollout(tm.replace(ks=ks), x0, v0, 1e-3, substeps, k, f_ext=f, checkpoint_every=every)
            return (out.x[-1] ** 2).sum()

        memory[every], value = _saved_bytes(run)
        grads[every] = torch.autograd.grad(value, [f, ks])
    for plain, ckpt in zip(grads[None], grads[5], strict=True):
        torch.testing.assert_close(ckpt, plain, rtol=1e-13, atol=0.0)
    assert memory[5] * 10 < memory[None], memory

"""The torch backend equals the NumPy reference to round-off: every force term, the contact queries and
law, the fixed-step integrators, the Simulator's advance and sensor; float32 runs in float32."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from cavity_env.physics import Control, Model, Simulator, State, Terms, forces  # noqa: E402
from cavity_env.physics import contact as C  # noqa: E402
from cavity_env.physics.simulator import resolve_backend  # noqa: E402
from cavity_env.physics.torch_backend import TorchModel, advance, plane_contact, tool_contact  # noqa: E402
from cavity_env.physics.torch_backend import total_force as torch_force  # noqa: E402
from cavity_env.physics.torch_backend.model import contact_tensors  # noqa: E402
from tests.physics.test_contact import CAPSULES, LAW, patch, patch_points, random_contacts  # noqa: E402
from tests.physics.test_contact_sim import kernel_case  # noqa: E402
from tests.physics.test_kernels import PINNED, TERM_NAMES, _assert_close, _model, _state  # noqa: E402

INTEGRATORS = ("explicit_euler", "semi_implicit_euler", "rk4")
CPU = torch.device("cpu")


def _t(a: np.ndarray) -> torch.Tensor:
    return torch.tensor(a)


def _forces(model: Model, x: np.ndarray, v: np.ndarray, f: np.ndarray | None = None, **tools) -> np.ndarray:
    tm = TorchModel.from_model(model)
    tips = {k: None if a is None else _t(np.asarray(a, np.float64)) for k, a in tools.items()}
    out = torch_force(tm, _t(x), _t(v), None if f is None else _t(f), tips.get("tips"), tips.get("tool_v"))
    return out.numpy()


@pytest.mark.parametrize("on", list(itertools.product((False, True), repeat=len(TERM_NAMES))))
def test_force_equals_reference_for_every_term_combination(on: tuple[bool, ...], rng) -> None:
    model = _model(Terms(**dict(zip(TERM_NAMES, on, strict=True))))
    x, v = _state(model, rng)
    f_ext = 0.01 * rng.standard_normal(x.shape)
    for f in (None, f_ext):
        _assert_close(_forces(model, x, v, f), forces.total_force(model, x, v, f), 1e-12)


def test_force_at_and_near_rest_with_shape_damping(rng) -> None:
    """dx = 0 and dx = 1e-300 (the eq. 3 damping's small-|dx| branch) stay finite and equal the reference."""
    model = _model(Terms(volume=True, gravity=True), kd_shape=0.5)
    x, v = _state(model, rng, batch=2)
    x[0, 1:5] = model.rest_positions[1:5]
    x[1, 3] = model.rest_positions[3]
    x[1, 3, 0] += 1e-300
    v[:, 1:5] = rng.standard_normal((2, 4, 3))
    actual = _forces(model, x, v)
    assert np.all(np.isfinite(actual))
    _assert_close(actual, forces.total_force(model, x, v), 1e-12)


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_force_is_exactly_zero_at_rest(dtype: str) -> None:
    model = _model(Terms(gravity=False), dtype=dtype, kd_shape=0.5)
    tm = TorchModel.from_model(model)
    x, v = tm.state(2)
    out = torch_force(tm, x, v)
    assert out.dtype == tm.dtype and bool(torch.all(out == 0))


@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_advance_equals_numpy_reference(integrator: str, rng) -> None:
    model = _model(Terms(gravity=True, volume=True))
    x, v = _state(model, rng)
    f = 0.01 * rng.standard_normal(x.shape)
    ref = Simulator(model, dt_s=2e-4, substeps=20, integrator=integrator, backend="numpy")
    out = Simulator(model, dt_s=2e-4, substeps=20, integrator=integrator, backend="torch")
    want, got = (sim.advance(State(x, v), Control(f)) for sim in (ref, out))
    assert got.x.dtype == np.float64
    _assert_close(got.x - x, want.x - x, 1e-12)
    _assert_close(got.v, want.v, 1e-12)
    assert np.array_equal(got.x[:, PINNED], x[:, PINNED])
    assert np.array_equal(got.v[:, PINNED], np.zeros_like(v[:, PINNED]))


@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_float32_runs_in_float32_and_agrees_with_the_reference(integrator: str, rng) -> None:
    m32 = _model(Terms(gravity=True), dtype="float32")
    x, v = _state(m32, rng, batch=1)
    sims = {
        b: Simulator(m32, dt_s=2e-4, substeps=20, integrator=integrator, backend=b)
        for b in ("numpy", "torch")
    }
    ref, got = (sim.advance(State(x, v)) for sim in sims.values())
    assert got.x.dtype == np.float32 and got.v.dtype == np.float32
    _assert_close(got.x, ref.x, 1e-6)
    _assert_close(got.v, ref.v, 1e-5)


# ------------------------------------------------------------------------------------------ contact


def _torch_query(topo: C.ContactTopology, tools: C.Tools, *arrays: np.ndarray) -> C.ToolContact:
    out = tool_contact(contact_tensors(topo, tools, None, CPU), *(_t(a) for a in arrays))
    return C.ToolContact(*(a.numpy() for a in out))


def _same(a: C.ToolContact, b: C.ToolContact, rtol: float) -> None:
    for name in ("vertex_force", "tool_force", "tool_torque", "penetration"):
        u, w = getattr(a, name), getattr(b, name)
        assert u.dtype == w.dtype and u.shape == w.shape, name
        np.testing.assert_allclose(u, w, rtol=rtol, atol=rtol * max(np.abs(w).max(), 1e-300), err_msg=name)


def test_tool_contact_equals_reference_float64_and_float32() -> None:
    """Spheres and capsules in a jittered 162-vertex sphere, with damping and friction (the kernel's case)."""
    rng = np.random.default_rng(7)
    x, v, faces, tools, tip, tool_v = random_contacts(rng, batch=16)
    topo = C.contact_topology(faces, x.shape[1])
    ref = C.tool_contact(topo, tools, x, v, tip, tool_v)
    assert np.count_nonzero(ref.penetration) >= 40
    _same(_torch_query(topo, tools, x, v, tip, tool_v), ref, 1e-12)
    f32 = [a.astype(np.float32) for a in (x, v, tip, tool_v)]
    got32 = _torch_query(topo, tools, *f32)
    assert got32.vertex_force.dtype == np.float32
    _same(got32, C.tool_contact(topo, tools, *f32), 1e-6)


def test_tool_contact_equals_reference_on_line_contacts_and_patch_features() -> None:
    """Line contacts (pieces and seams), every named patch point, centres exactly on the surface."""
    x, faces = patch()
    topo = C.contact_topology(faces, x.shape[0])
    r, delta = 0.003, 0.0004
    cases = [
        (C.Tools([r], [length], [axis], LAW), (px, py, r - delta))
        for axis, (px, py), length in CAPSULES.values()
    ]
    for px, py in patch_points().values():
        cases += [(C.Tools.spheres([0.004], LAW), (px, py, z)) for z in (0.0035, 0.0, 0.004 * (1 + 1e-12))]
        cases.append((C.Tools([0.004], [0.02], [(0.3, 0.1, 1.0)], LAW), (px, py, -0.002)))  # piercing
    for tools, tip in cases:
        tips = np.array([[tip]])
        args = (x[None], np.zeros((1, *x.shape)), tips, np.zeros_like(tips))
        got, want = _torch_query(topo, tools, *args), C.tool_contact(topo, tools, *args)
        assert all(np.all(np.isfinite(a)) for a in vars(got).values())
        _same(got, want, 1e-12)


def test_plane_contact_equals_reference() -> None:
    law = C.ContactLaw(stiffness=500.0, damping=1.0, friction=0.4, slip_velocity=1e-3)
    planes = C.Planes([[0.0, 0.0, 0.01], [0.2, 0.0, 0.0]], [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]], law)
    rng = np.random.default_rng(6)
    xs = rng.uniform([-0.1, -0.1, 0.0], [0.3, 0.1, 0.02], (4, 50, 3))
    vs = 0.1 * rng.standard_normal(xs.shape)
    x0, faces = patch()
    c = contact_tensors(C.contact_topology(faces, x0.shape[0]), None, planes, CPU)
    ref = C.plane_contact(planes, xs[:, :49], vs[:, :49])
    got = plane_contact(c, _t(xs[:, :49]), _t(vs[:, :49])).numpy()
    assert np.count_nonzero(ref) > 10
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


def test_force_with_contact_equals_reference() -> None:
    model, x, v, control, _ = kernel_case()
    tips, velocity = control.tool_position, control.tool_velocity
    assert np.count_nonzero(forces.contact_force(model, x, v, tips, velocity)) > 10
    expected = forces.total_force(model, x, v, None, tips, velocity)
    _assert_close(_forces(model, x, v, tips=tips, tool_v=velocity), expected, 1e-12)


@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_simulator_with_contact_equals_reference(integrator: str) -> None:
    """20 steps with moving tools, friction and a plane: positions, velocities and the sensor."""
    from cavity_env.physics import stable_dt

    model, x, v, control, dt = kernel_case()
    if integrator != "rk4":
        dt = 0.5 * stable_dt(model, integrator)
    out = {}
    for backend in ("numpy", "torch"):
        sim = Simulator(model, dt_s=dt, substeps=20, integrator=integrator, backend=backend)
        state = sim.advance(State(x=x, v=v), control)
        out[backend] = (state, sim.sense(state, control))
    (ref, ref_sense), (got, got_sense) = out["numpy"], out["torch"]
    assert np.count_nonzero(ref_sense.penetration) >= 4
    _assert_close(got.x - x, ref.x - x, 1e-12)
    _assert_close(got.v, ref.v, 1e-12)
    for name in ("tool_force", "tool_torque", "penetration", "vertex_force"):
        _assert_close(getattr(got_sense, name), getattr(ref_sense, name), 1e-12)


def test_simulator_with_contact_in_float32() -> None:
    model, x, v, control, dt = kernel_case("float32")
    sims = {b: Simulator(model, dt_s=dt, substeps=10, backend=b) for b in ("numpy", "torch")}
    ref, got = (sim.advance(State(x=x, v=v), control) for sim in sims.values())
    assert got.x.dtype == np.float32
    _assert_close(got.x - x, ref.x - x, 1e-3)
    _assert_close(got.v, ref.v, 1e-3)


# ---------------------------------------------------------------------------------------- the wiring


def test_backend_resolution_and_refusals() -> None:
    model = _model()
    assert resolve_backend("rk4", "torch") == "torch"
    for name in ("implicit_euler", "adaptive_rk"):
        with pytest.raises(ValueError, match=f"{name}' has no torch path"):
            Simulator(model, dt_s=1e-3, integrator=name, backend="torch")
    with pytest.raises(ValueError, match="device"):
        Simulator(model, dt_s=1e-3, backend="numpy", device="cpu")
    with pytest.raises(ValueError, match="has no torch path"):
        advance(
            TorchModel.from_model(model), *TorchModel.from_model(model).state(1), 1e-3, 1, "implicit_euler"
        )
    with pytest.raises(ValueError, match="tool_position"):
        model_tools, x, v, _, _ = kernel_case()
        Simulator(model_tools, dt_s=1e-4, backend="torch").advance(State(x, v), Control())


def test_model_parameters_replace_and_validate() -> None:
    tm = TorchModel.from_model(_model())
    with pytest.raises(ValueError, match="unknown parameter"):
        tm.replace(stiffness=1.0)
    with pytest.raises(ValueError, match="ks: shape"):
        tm.replace(ks=torch.ones(3))
    per_edge = tm.replace(ks=torch.full((tm.n_edges,), 50.0, dtype=torch.float64))
    x, v = tm.state(1)
    x = x + 1e-3
    torch.testing.assert_close(torch_force(per_edge, x, v), torch_force(tm, x, v), rtol=1e-14, atol=0.0)
    with pytest.raises(ValueError, match="dtype"):
        TorchModel.from_model(_model(), dtype="float16")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_equals_cpu() -> None:
    model, x, v, control, dt = kernel_case()
    sims = [Simulator(model, dt_s=dt, substeps=10, backend="torch", device=d) for d in ("cpu", "cuda")]
    cpu, gpu = (sim.advance(State(x=x, v=v), control) for sim in sims)
    _assert_close(gpu.x - x, cpu.x - x, 1e-12)
    _assert_close(gpu.v, cpu.v, 1e-12)


def test_a_missing_cuda_device_is_refused() -> None:
    if torch.cuda.is_available():
        pytest.skip("a CUDA device is present")
    with pytest.raises(ValueError, match="no CUDA device"):
        TorchModel.from_model(_model(), device="cuda")


def test_torch_backend_refuses_the_material_features_it_lacks() -> None:
    """Shape-matched anchors and per-item constants are refused by name, not silently dropped."""
    from cavity_env.scene import build_scene, load_scene

    for overrides, word in (
        ({"material.anchor": "shape_matched"}, "shape_matched"),
        ({"material.constants": "per_unit"}, "per-"),
    ):
        model = build_scene(load_scene("sphere", overrides)).model
        with pytest.raises(ValueError, match=word):
            TorchModel.from_model(model)

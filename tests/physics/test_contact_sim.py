"""Contact as physics through the integrators: kinematic tools and planes in every stage's force.

Equilibrium under a pressed tool (the sensor reads minus the vertex forces and balances the springs),
energy over a press-and-release path, no tunnelling at the stated speed limit, a body resting on a
plane under its weight, kernel == reference with contact on, batched == singles, a model without
contact on the code it ran before, the stable step with contact, the stage times the integrators pass
and the compile notice.
"""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numba
import numpy as np
import pytest
import trimesh

from cavity_env.physics import (
    Control,
    Dynamics,
    Model,
    Simulator,
    State,
    Terms,
    forces,
    kernels,
    stable_dt,
    total_energy,
)
from cavity_env.physics.adaptive import _C as DOPRI_NODES
from cavity_env.physics.contact import ContactLaw, Planes, Tools, plane_contact
from cavity_env.physics.integrators import make_integrator
from cavity_env.physics.kernels import _core, _notice
from cavity_env.physics.stable_step import (
    contact_coefficients,
    max_tool_speed,
    reference_penetration,
    top_mode,
)
from tests.conftest import sphere_model

R = 0.05  # sphere radius, m
DT = 2e-3  # the default scene's step (scenarios/sphere.toml), s
LAW = ContactLaw(5e3, damping=0.5)  # Hunt-Crossley: ~0.5 N at 2 mm
MATERIAL = {"ks": 50.0, "kd": 0.05, "ks_shape": 5.0, "gamma": 0.02}  # the default scene's
KERNEL_SCHEMES = ("explicit_euler", "semi_implicit_euler", "rk4")


def base_pinned() -> np.ndarray:
    """The pinned base of the 162-vertex sphere: vertices below -0.7 R."""
    vertices = trimesh.creation.icosphere(subdivisions=2, radius=R).vertices
    return np.nonzero(vertices[:, 2] < -0.7 * R)[0]


def pinned_sphere(**params: object) -> Model:
    """The default scene's sphere (162 vertices, base pinned, its material), with ``params`` on top."""
    return sphere_model(2, radius_m=R, pinned=base_pinned(), **{**MATERIAL, **params})


def tools2(law: ContactLaw = LAW) -> Tools:
    """A 3 mm and an 8 mm sphere probe."""
    return Tools.spheres([0.003, 0.008], law)


def above(model: Model, direction: np.ndarray, height: float) -> np.ndarray:
    """A point ``height`` m above the rest surface along the outward unit ``direction`` from the centre."""
    d = direction / np.linalg.norm(direction)
    radial = float(np.max(model.rest_positions @ d))
    return d * (radial + height)


# ------------------------------------------------------------------------------------ API and refusals


def test_contact_geometry_is_optional_and_lazy() -> None:
    model = pinned_sphere()
    assert model.tools is None and model.planes is None and not model.has_contact and model.n_tools == 0
    sim = Simulator(model, dt_s=DT, substeps=2)
    sim.advance(model.state(1))
    assert "contact_topology" not in vars(model)  # never built without tools
    with_tools = model.replace(tools=tools2())
    assert with_tools.has_contact and with_tools.n_tools == 2 and with_tools.ks == model.ks
    assert with_tools.contact_topology.n_vertices == model.n_vertices
    with pytest.raises(ValueError, match=r"Model\.tools"):
        model.replace(tools="probe")
    with pytest.raises(ValueError, match=r"Model\.planes"):
        model.replace(planes=tools2())
    assert kernels.Prepared(model).contact_tuple(None, None, DT, 1, 1) is None


def test_tool_poses_are_required_and_refused_where_they_must_be() -> None:
    model = pinned_sphere(tools=tools2())
    state = model.state(2)
    for backend in ("numpy", "numba"):
        with pytest.raises(ValueError, match="tool_position"):
            Simulator(model, dt_s=DT, backend=backend).advance(state, Control())
    with pytest.raises(ValueError, match="does not broadcast"):
        Simulator(model, dt_s=DT).advance(state, Control(tool_position=np.zeros((2, 3, 3))))
    with pytest.raises(ValueError, match="no tools"):
        Simulator(pinned_sphere(), dt_s=DT).advance(state, Control(tool_position=np.zeros((2, 2, 3))))
    plane = Planes([[0.0, 0.0, -R]], [[0.0, 0.0, 1.0]], LAW)
    for contact in ({"tools": tools2()}, {"planes": plane}):
        with pytest.raises(ValueError, match="no contact Jacobian"):
            Simulator(pinned_sphere(**contact), dt_s=DT, integrator="implicit_euler")
    sensed = Simulator(pinned_sphere(), dt_s=DT).sense(state)
    assert sensed.tool_force.shape == (2, 0, 3) and not np.any(sensed.vertex_force)


def test_every_integrator_passes_its_stage_times() -> None:
    """RK4 0, h/2, h/2, h; the Euler schemes 0; Dormand-Prince its nodes; shifted adds the origin; an
    autonomous accel(x, v) still works."""
    seen: list[float] = []

    def accel(x: np.ndarray, v: np.ndarray, t: float) -> np.ndarray:
        seen.append(t)
        return np.zeros_like(x)

    h, x = 0.01, np.zeros((1, 2, 3))
    expected = {
        "rk4": [0.0, h / 2, h / 2, h],
        "explicit_euler": [0.0],
        "semi_implicit_euler": [0.0],
        "adaptive_rk": [c * h for c in DOPRI_NODES],  # zero error: one step, FSAL's 7th stage at h
    }
    for name, times in expected.items():
        seen.clear()
        make_integrator(name)(Dynamics(accel), x, x, h)
        assert seen == times, name
    seen.clear()
    make_integrator("rk4")(Dynamics(accel).shifted(3 * h), x, x, h)
    assert seen == [3 * h, 3 * h + h / 2, 3 * h + h / 2, 4 * h]
    out = make_integrator("rk4")(Dynamics(lambda x, v: np.ones_like(x)), x, x, h)
    np.testing.assert_allclose(out[1], h)


# ------------------------------------------------------------------------------- kernel == reference


def kernel_case(dtype: str = "float64") -> tuple[Model, np.ndarray, np.ndarray, Control, float]:
    """Two tools (a ball and a capsule) moving into a perturbed pinned sphere lying on a plane, with
    damping and friction, three environments; the step at half the estimate."""
    law = ContactLaw(5e3, damping=0.5, friction=0.3, slip_velocity=0.5)
    tools = Tools([0.004, 0.006], [0.0, 0.03], [[0.0, 0.0, 1.0], [1.0, 0.2, 0.3]], law)
    plane = Planes([[0.0, 0.0, -0.8 * R]], [[0.05, 0.0, 1.0]], ContactLaw(3e3, damping=1.0, friction=0.2))
    model = pinned_sphere(tools=tools, planes=plane, kd_shape=0.02, dtype=dtype)
    rng = np.random.default_rng(3)
    b = 3
    x = model.rest_positions + 1e-3 * rng.standard_normal((b, model.n_vertices, 3))
    v = 0.05 * rng.standard_normal(x.shape)
    x[:, model.pinned], v[:, model.pinned] = model.rest_positions[model.pinned], 0.0
    tips = np.stack(
        [above(model, np.array([0.2, 0.1, 1.0]), 0.004 - 0.001), above(model, tools.axis[1], 0.004)]
    )
    tips = tips + 1e-3 * rng.standard_normal((b, 2, 3))
    velocity = np.array([[-0.1, 0.05, -0.3], [-0.2, -0.05, -0.06]]) * (
        1.0 + 0.2 * rng.standard_normal((b, 2, 1))
    )
    dt = 0.5 * stable_dt(model, "rk4")
    return model, x.astype(dtype), v.astype(dtype), Control(tool_position=tips, tool_velocity=velocity), dt


def close(actual: np.ndarray, expected: np.ndarray, rel: float) -> None:
    """|actual - expected| <= rel * max|expected| (round-off relative to the array's scale)."""
    scale = float(np.max(np.abs(expected)))
    err = float(np.max(np.abs(np.asarray(actual, np.float64) - np.asarray(expected, np.float64))))
    assert err <= rel * scale, f"max error {err:.3g} > {rel:g} * {scale:.3g}"


def test_kernel_force_equals_reference_with_contact() -> None:
    model, x, v, control, _ = kernel_case()
    tips, velocity = control.tool_position, control.tool_velocity
    expected = forces.total_force(model, x, v, None, tips, velocity)
    assert np.count_nonzero(forces.contact_force(model, x, v, tips, velocity)) > 10
    close(kernels.forces(model, x, v, tool_position=tips, tool_velocity=velocity), expected, 1e-12)


@pytest.mark.parametrize("integrator", KERNEL_SCHEMES)
def test_kernel_advance_equals_reference_with_contact(integrator: str) -> None:
    """20 steps with moving tools, friction and a plane: positions, velocities and the sensor."""
    model, x, v, control, dt = kernel_case()
    if integrator != "rk4":
        dt = 0.5 * stable_dt(model, integrator)
    start = Control(tool_position=control.tool_position, tool_velocity=control.tool_velocity)
    out = {}
    for backend in ("numpy", "numba"):
        sim = Simulator(model, dt_s=dt, substeps=20, integrator=integrator, backend=backend)
        state = sim.advance(State(x=x, v=v), start)
        out[backend] = (state, sim.sense(state, start))
    (ref, ref_sense), (ker, ker_sense) = out["numpy"], out["numba"]
    assert np.count_nonzero(ref_sense.penetration) >= 4
    close(ker.x - x, ref.x - x, 1e-12)
    close(ker.v, ref.v, 1e-12)
    for name in ("tool_force", "tool_torque", "penetration", "vertex_force"):
        close(getattr(ker_sense, name), getattr(ref_sense, name), 1e-12)


def test_kernel_equals_reference_in_float32() -> None:
    model, x, v, control, dt = kernel_case("float32")
    sims = {b: Simulator(model, dt_s=dt, substeps=10, backend=b) for b in ("numpy", "numba")}
    ref, ker = (sim.advance(State(x=x, v=v), control) for sim in sims.values())
    assert ker.x.dtype == np.float32
    close(ker.x - x, ref.x - x, 1e-3)
    close(ker.v, ref.v, 1e-3)


def test_batched_equals_single_envs_bit_for_bit_with_tools() -> None:
    model, x, v, control, dt = kernel_case()
    x, v = np.concatenate([x, x[:1]]), np.concatenate([v, v[:1]])  # 4 envs: spread over the threads
    tips = np.concatenate([control.tool_position, control.tool_position[:1] + 1e-3])
    velocity = np.concatenate([control.tool_velocity, control.tool_velocity[:1]])
    sim = Simulator(model, dt_s=dt, substeps=15, backend="numba")
    batch_control = Control(tool_position=tips, tool_velocity=velocity)
    batch = sim.advance(State(x=x, v=v), batch_control)
    sensed = sim.sense(batch, batch_control)
    for b in range(x.shape[0]):
        one = Control(tool_position=tips[b : b + 1], tool_velocity=velocity[b : b + 1])
        single = sim.advance(State(x=x[b : b + 1], v=v[b : b + 1]), one)
        assert np.array_equal(single.x[0], batch.x[b]) and np.array_equal(single.v[0], batch.v[b])
        assert np.array_equal(sim.sense(single, one).tool_force[0], sensed.tool_force[b])


@pytest.mark.parametrize("integrator", KERNEL_SCHEMES)
def test_the_lanes_layout_with_contact_equals_single_envs_and_the_reference(integrator: str) -> None:
    """A batch large enough for the lanes layout (a spare lane in the last chunk), its tools spread from
    pressed to clear: each env equals its run alone (the one-lane layout) bit for bit, a second call
    on the warm per-env broad-phase caches equals a fresh simulator's, and the batch equals the NumPy
    reference to round-off."""
    model, x3, v3, control, dt = kernel_case()
    if integrator != "rk4":
        dt = 0.5 * stable_dt(model, integrator)
    b = kernels.MIN_LANES * numba.get_num_threads() + 3
    assert kernels.layout(model, b)[0] == "lanes" and kernels.layout(model, 1)[0] == "scalar"
    pick = np.arange(b) % 3
    lift = np.linspace(-1e-3, 8e-3, b)[:, None, None] * np.array([0.2, 0.1, 1.0])  # pressed .. clear
    tips, velocity = control.tool_position[pick] + lift, control.tool_velocity[pick]
    start, batch_control = State(x=x3[pick], v=v3[pick]), Control(tool_position=tips, tool_velocity=velocity)
    sim = Simulator(model, dt_s=dt, substeps=12, integrator=integrator, backend="numba")
    batch = sim.advance(start, batch_control)
    assert sim.sense(batch, batch_control).penetration.max(axis=1).min() == 0.0  # some envs stay clear
    again = Simulator(model, dt_s=dt, substeps=12, integrator=integrator, backend="numba")
    fresh = again.advance(start, batch_control)
    warm = sim.advance(start, batch_control)
    assert np.array_equal(fresh.x, warm.x) and np.array_equal(fresh.v, warm.v)
    assert np.array_equal(fresh.x, batch.x) and np.array_equal(fresh.v, batch.v)
    touching = 0
    for e in range(b):
        one = Control(tool_position=tips[e : e + 1], tool_velocity=velocity[e : e + 1])
        single = sim.advance(State(x=start.x[e : e + 1], v=start.v[e : e + 1]), one)
        assert np.array_equal(single.x[0], batch.x[e]) and np.array_equal(single.v[0], batch.v[e])
        touching += int(sim.sense(single, one).penetration.max() > 0.0)
    assert 3 <= touching < b
    ref = Simulator(model, dt_s=dt, substeps=12, integrator=integrator, backend="numpy").advance(
        start, batch_control
    )
    close(batch.x - start.x, ref.x - start.x, 1e-12)
    close(batch.v, ref.v, 1e-12)


def test_a_model_without_contact_runs_the_kernel_it_ran_before() -> None:
    """No contact: the kernel gets ``None`` (numba prunes every contact branch); a plane that never
    touches changes no bit (the contact path shares the arithmetic). The seeded rollouts of every scene
    are pinned bit for bit in tests/test_pinned.py."""
    model = pinned_sphere()
    rng = np.random.default_rng(4)
    x = (model.rest_positions + 1e-3 * rng.standard_normal((2, model.n_vertices, 3))).astype(np.float64)
    x[:, model.pinned] = model.rest_positions[model.pinned]
    plain = Simulator(model, dt_s=DT, substeps=30, backend="numba").advance(State(x=x, v=0 * x))
    assert any(sig[-1] == numba.types.none for sig in _core.run_serial.signatures)
    far = model.replace(planes=Planes([[0.0, 0.0, -10.0]], [[0.0, 0.0, 1.0]], LAW))
    shifted = Simulator(far, dt_s=DT, substeps=30, backend="numba").advance(State(x=x, v=0 * x))
    assert np.array_equal(plain.x, shifted.x) and np.array_equal(plain.v, shifted.v)


# ---------------------------------------------------------------------------------------- equilibrium


def test_a_pressed_tool_reaches_a_static_equilibrium_the_sensor_reads() -> None:
    """An 8 mm ball pressed 4 mm into the sphere's top and held: at rest, the sensed force is minus the
    sum of the vertex contact forces and equals the springs' pull on the free vertices."""
    model = pinned_sphere(tools=tools2())
    tips = np.stack([[0.0, 0.0, 1.0], above(model, np.array([0.1, 0.0, 1.0]), 0.008 - 0.004)])[None]
    control = Control(tool_position=tips)
    sim = Simulator(model, dt_s=DT, substeps=750, backend="numba")
    state = sim.advance(model.state(1), control)
    assert np.max(np.abs(state.v)) < 1e-9  # at rest
    sensed = sim.sense(state, control)
    force = sensed.tool_force[0, 1]
    assert force[2] > 0.01 and not np.any(sensed.tool_force[0, 0])  # pushed back up; tool 0 touches nothing
    np.testing.assert_allclose(force, -sensed.vertex_force[0].sum(axis=0), rtol=1e-12, atol=1e-15)
    free = ~model.pinned
    internal = forces.total_force(model.replace(tools=None), state.x, state.v)[0]
    np.testing.assert_allclose(internal[free].sum(axis=0), force, rtol=1e-6, atol=1e-9 * abs(force[2]))
    total = forces.total_force(model, state.x, state.v, None, tips)[0]
    assert np.max(np.abs(total[free])) < 1e-6 * abs(force[2])  # every free vertex in balance
    reference = Simulator(model, dt_s=DT, backend="numpy").sense(state, control)
    close(reference.tool_force, sensed.tool_force, 1e-12)


# -------------------------------------------------------------------------------------------- energy


def press_and_release(
    model: Model, depth: float, drift: float, dt: float = 1e-3, period: float = 0.4
) -> tuple[np.ndarray, np.ndarray]:
    """An 8 mm ball moved in and out along ``p(t) = p0 + depth (1 - cos(2 pi t / period)) / 2 (-z)``
    plus a sideways ``drift``, one step per advance (constant velocity over each), then 0.2 period at
    rest. Returns the tool's work on the body (trapezoid over the sensed force) and the body's
    mechanical energy change after every step, J."""
    sim = Simulator(model, dt_s=dt, substeps=1, backend="numba")
    start = above(model, np.array([0.0, 0.0, 1.0]), 0.008 + 0.002)

    def path(t: float) -> np.ndarray:
        s = min(t, period) / period
        return start + np.array([drift * s, 0.0, -depth * (1.0 - np.cos(2 * np.pi * s)) / 2])

    state = model.state(1)
    e0 = total_energy(model, state.x, state.v)[0]
    work, last = 0.0, np.zeros(3)
    works, changes = [], []
    for k in range(round(1.2 * period / dt)):
        velocity = (path((k + 1) * dt) - path(k * dt)) / dt
        control = Control(
            tool_position=np.stack([[0.0, 0.0, 1.0], path(k * dt)])[None],
            tool_velocity=np.stack([np.zeros(3), velocity])[None],
        )
        state = sim.advance(state, control)
        force = sim.sense(state, control).tool_force[0, 1]
        work -= 0.5 * dt * float((last + force) @ velocity)  # the tool pushes with minus the sensed force
        last = force
        works.append(work)
        changes.append(total_energy(model, state.x, state.v)[0] - e0)
    return np.array(works), np.array(changes)


def test_a_tool_pressing_in_and_out_never_creates_energy() -> None:
    """Elastic only (no damping anywhere), a light press that slides over single faces: at every step
    the mechanical energy gained is at most the tool's work (the rest is contact energy, >= 0), and
    after release they agree to the quadrature of the work. With the scene's damping and the law's
    damping and friction, on a deep press, the tool pays more than the body keeps."""
    elastic = pinned_sphere(tools=tools2(ContactLaw(5e3)), kd=0.0, gamma=0.0)
    work, gain = press_and_release(elastic, depth=0.004, drift=0.01)
    scale = float(np.max(np.abs(work)))
    assert scale > 1e-7
    assert np.min(work - gain) > -1e-3 * scale
    assert abs(work[-1] - gain[-1]) < 1e-2 * scale
    damped = pinned_sphere(tools=tools2(ContactLaw(5e3, damping=0.5, friction=0.3, slip_velocity=0.5)))
    work, gain = press_and_release(damped, depth=0.012, drift=0.01)
    assert np.min(work - gain) >= 0.0 and work[-1] - gain[-1] > 0.1 * np.max(work)


@pytest.mark.xfail(
    strict=True,
    reason="known: the contact model is not conservative over concave (dented) surfaces: a face's point "
    "contact ends at the border of its prism with a finite penetration, so the force jumps. An undamped "
    "12 mm press gains 0.33 % of the tool's peak work (tolerance 0.1 %; the quadrature's own error is "
    "~0.001 %), at 1 ms and at 0.5 ms alike. Any damping hides it (the test above).",
)
def test_a_deep_undamped_press_never_creates_energy() -> None:
    elastic = pinned_sphere(tools=tools2(ContactLaw(5e3)), kd=0.0, gamma=0.0)
    work, gain = press_and_release(elastic, depth=0.012, drift=0.01, dt=5e-4)
    assert np.min(work - gain) > -1e-3 * float(np.max(np.abs(work)))


# ----------------------------------------------------------------------------------------- tunnelling


def shoot(model: Model, speed: float, hold_s: float = 0.2) -> tuple[float, float]:
    """The 3 mm ball driven at ``speed`` along minus the normal of the free face that faces
    (0.3, 0.2, 0.93), at its centre, from 2 mm off to 3 radii past the surface, then held.
    Returns the deepest penetration and the least height of the tool's centre above that face's plane
    (both over the radius; a negative height means it went through)."""
    x0, faces = model.rest_positions, model.faces
    normals = np.cross(x0[faces[:, 1]] - x0[faces[:, 0]], x0[faces[:, 2]] - x0[faces[:, 0]])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    f = int(np.argmax(normals @ np.array([0.3, 0.2, 0.93])))
    r = float(model.tools.radius_m[0]) if model.tools is not None else 0.0
    tip = x0[faces[f]].mean(axis=0) + normals[f] * (r + 0.002)
    moving_s = (0.002 + 3 * r) / speed
    sim = Simulator(model, dt_s=DT, substeps=1, backend="numba")
    state = model.state(1)
    deepest, lowest, t = 0.0, np.inf, 0.0
    parked = np.array([0.0, 0.0, 1.0])
    while t < moving_s + hold_s:
        velocity = -normals[f] * speed * min(max(moving_s - t, 0.0), DT) / DT
        control = Control(
            tool_position=np.stack([tip, parked])[None], tool_velocity=np.stack([velocity, np.zeros(3)])[None]
        )
        state = sim.advance(state, control)
        tip, t = tip + DT * velocity, t + DT
        deepest = max(deepest, float(sim.sense(state, control).penetration[0, 0]))
        xf = state.x[0, faces[f]]
        n = np.cross(xf[1] - xf[0], xf[2] - xf[0])
        lowest = min(lowest, float((tip - xf.mean(axis=0)) @ n / np.linalg.norm(n)))
    return deepest / r, lowest / r


def test_no_tunnelling_at_the_stated_tool_speed() -> None:
    """Worst case: the smallest tool at the largest speed :func:`max_tool_speed` allows at the default
    step, straight into a face centre: it dents the surface and never gets through. At three times the
    speed it does get through (the limit is within a factor 3 of the real one)."""
    model = pinned_sphere(tools=tools2())
    assert stable_dt(model, "rk4") >= DT  # the default step is stable with this contact
    speed = max_tool_speed(model, DT)
    assert 0.3 < speed < 1.0  # m/s, for this law, mesh and the 3 mm tool
    deepest, lowest = shoot(model, speed)
    assert deepest < 0.75 and lowest > 0.25
    _, lowest_fast = shoot(model, 3 * speed)
    assert lowest_fast < 0.0


# ----------------------------------------------------------------------------------------- a plane


def test_a_dropped_body_comes_to_rest_on_a_plane_under_its_weight() -> None:
    """A free sphere (edge springs only, gravity) dropped 5 mm onto a plane with friction: at rest the
    plane carries exactly its weight."""
    law = ContactLaw(2e3, damping=2.0, friction=0.2, slip_velocity=0.5)
    plane = Planes([[0.0, 0.0, -R - 0.005]], [[0.0, 0.0, 1.0]], law)
    terms = Terms(shape_springs=False, gravity=True)
    model = sphere_model(
        2, radius_m=R, ks=200.0, kd=0.05, ks_shape=0.0, gamma=0.02, terms=terms, planes=plane
    )
    dt = 0.5 * stable_dt(model, "rk4")
    sim = Simulator(model, dt_s=dt, substeps=int(2.6 / dt), backend="numba")
    state = sim.advance(model.state(1))
    assert np.max(np.abs(state.v)) < 1e-8
    support = plane_contact(plane, state.x, state.v)[0].sum(axis=0)
    weight = float(model.mass.sum()) * 9.81
    np.testing.assert_allclose(support, [0.0, 0.0, weight], rtol=1e-7, atol=1e-7 * weight)
    assert np.min(state.x[0, :, 2]) < -R - 0.005  # resting on it: the lowest vertices press in


# ------------------------------------------------------------------------------------------ stable step


def test_the_stable_step_includes_the_contact_stiffness() -> None:
    """The estimate adds the law's stiffness at the reference penetration (the smallest tool radius by
    default) and its damping (Hunt-Crossley and the friction's mu f_n / v_eps); a plane in contact with
    many vertices blows up at the estimate without contact and stays bounded at the one with it."""
    plain = pinned_sphere()
    with_tools = plain.replace(tools=tools2())
    assert reference_penetration(with_tools) == 0.003
    k, c = contact_coefficients(with_tools)
    assert k == pytest.approx(1.5 * 5e3 * 0.003**0.5) and c == pytest.approx(0.5 * 5e3 * 0.003**1.5)
    assert stable_dt(with_tools, "rk4") < stable_dt(plain, "rk4")
    assert stable_dt(with_tools, "rk4", max_penetration_m=0.006) < stable_dt(with_tools, "rk4")
    rubbing = plain.replace(tools=tools2(ContactLaw(5e3, friction=0.3, slip_velocity=0.05)))
    assert stable_dt(rubbing, "rk4") < 0.2 * stable_dt(with_tools, "rk4")  # regularised friction is stiff
    assert top_mode(rubbing).also  # its most damped mode is checked too

    plane = Planes([[0.0, 0.0, -0.02]], [[0.0, 0.0, 1.0]], ContactLaw(2e3, exponent=1.0))
    pressed = plain.replace(planes=plane)  # every free vertex below z = -2 cm starts in contact
    free_below = (plain.rest_positions[:, 2] < -0.02) & ~plain.pinned
    assert np.count_nonzero(free_below) >= 10
    for name in ("rk4", "semi_implicit_euler"):
        limit, without = stable_dt(pressed, name), stable_dt(plain, name)
        assert limit < 0.5 * without
        for dt, bounded in ((0.95 * limit, True), (without, False)):
            state = Simulator(pressed, dt_s=dt, substeps=int(0.5 / dt), integrator=name).advance(
                pressed.state(1)
            )
            assert bool(np.all(np.abs(state.x) < 1.0)) is bounded, (name, dt)


# ------------------------------------------------------------------------------------------ the notice


def test_the_compile_notice_is_printed_once_and_only_when_compiling(tmp_path: Path) -> None:
    """A fresh cache: one line on stderr for two compiled signatures; the same cache again: none. In
    this process, where the kernels are compiled or cached, an advance is silent."""
    module = tmp_path / "tiny_kernel.py"
    module.write_text(
        textwrap.dedent(
            """
            import numba

            @numba.njit(cache=True)
            def twice(a):
                return 2 * a
            """
        )
    )
    script = textwrap.dedent(
        """
        import sys
        sys.path.insert(0, sys.argv[1])
        import tiny_kernel
        from cavity_env.physics.kernels._notice import notify_compile
        for value in (1, 1.5, 2):
            notify_compile(tiny_kernel.twice, (value,), type(value))
            tiny_kernel.twice(value)
        """
    )
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    runs = [
        subprocess.run(
            [sys.executable, "-c", script, str(tmp_path)], capture_output=True, text=True, env=env, check=True
        )
        for _ in range(2)
    ]
    assert runs[0].stderr.count(_notice.MESSAGE) == 1
    assert _notice.MESSAGE not in runs[1].stderr

    model, x, v, control, dt = kernel_case()
    sim = Simulator(model, dt_s=dt, substeps=2, backend="numba")
    sim.advance(State(x=x, v=v), control)  # compiled (or loaded) now
    saved = dict(_notice._state)
    try:
        _notice._state.update(printed=False, seen=set())
        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            sim.advance(State(x=x, v=v), control)
        assert err.getvalue() == ""
    finally:
        _notice._state.update(saved)


def test_a_kernel_recompiles_when_a_file_it_calls_into_changes(tmp_path: Path) -> None:
    """numba alone re-checks only the caller's own file; the kernels' cache locators stamp every kernel
    source, so an edit to a callee in another file recompiles the caller."""
    from cavity_env.physics.kernels import _cache, _contact

    for fn in (_core.run_serial, _core.run_parallel, _contact.tool_contact_batch):
        assert isinstance(fn._cache._impl.locator, _cache.LOCATORS)
    assert {p.name for p in _cache.SOURCES} >= {"_core.py", "_coupled.py", "_contact.py", "contact.py"}
    callee = "import numba\n\n@numba.njit(cache=True)\ndef g(x):\n    return x + {}\n"
    (tmp_path / "callee.py").write_text(callee.format(1))
    (tmp_path / "caller.py").write_text(
        "import numba\nfrom callee import g\n\n@numba.njit(cache=True)\ndef f(x):\n    return 2 * g(x)\n"
    )
    script = textwrap.dedent(
        """
        import sys
        from pathlib import Path
        from cavity_env.physics.kernels import _cache
        _cache.KERNELS_DIR = Path(sys.argv[1]).resolve()
        _cache.SOURCES = tuple(sorted(_cache.KERNELS_DIR.glob("*.py")))
        sys.path.insert(0, sys.argv[1])
        import caller
        print(caller.f(1))
        """
    )
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}

    def run() -> str:
        args = [sys.executable, "-c", script, str(tmp_path)]
        return subprocess.run(args, capture_output=True, text=True, env=env, check=True).stdout.strip()

    assert run() == "4"
    assert run() == "4"  # from the cache
    (tmp_path / "callee.py").write_text(callee.format(100))
    assert run() == "202"  # numba's own locator would still print 4

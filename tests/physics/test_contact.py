"""Contact as physics: the law's force once wherever a tool touches, action = reaction, no pull, bounded
friction, dissipation over closed cycles, conservative elastic part; the kernel equals the reference."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
import trimesh

from cavity_env.physics import contact as C
from cavity_env.physics.kernels import _contact as K

H = 0.01  # grid spacing of the test patch, m
LAW = C.ContactLaw(stiffness=2000.0, exponent=1.5)
QUERIES: dict[str, Callable[..., C.ToolContact]] = {"reference": C.tool_contact, "kernel": K.tool_contact}


def patch(n: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """A flat n x n grid in z = 0 with spacing H, triangles counter-clockwise seen from +z."""
    ij = np.stack(np.meshgrid(np.arange(n), np.arange(n), indexing="ij"), -1).reshape(-1, 2)
    x = np.zeros((n * n, 3))
    x[:, :2] = ij * H
    faces = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = i * n + j, (i + 1) * n + j, (i + 1) * n + j + 1, i * n + j + 1
            faces += [[a, b, c], [a, c, d]] if (i + j) % 2 == 0 else [[a, b, d], [b, c, d]]
    return x, np.array(faces)


def rotation(rng: np.random.Generator) -> np.ndarray:
    """A random proper rotation matrix."""
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def sphere_mesh(subdivisions: int = 1, radius: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """An icosphere's vertices and outward faces."""
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)


def query(
    name: str,
    x: np.ndarray,
    faces: np.ndarray,
    tools: C.Tools,
    tip: np.ndarray,
    v: np.ndarray | None = None,
    tool_v: np.ndarray | None = None,
) -> C.ToolContact:
    """One tool query on a (B, N, 3) or (N, 3) surface and (B, T, 3) or (T, 3) tips."""
    x = x if x.ndim == 3 else x[None]
    tip = tip if tip.ndim == 3 else tip[None]
    v = np.zeros_like(x) if v is None else v
    tool_v = np.zeros_like(tip) if tool_v is None else tool_v
    return QUERIES[name](C.contact_topology(faces, x.shape[1]), tools, x, v, tip, tool_v)


def law_force(delta: float, law: C.ContactLaw = LAW) -> float:
    """The static normal force of the law at penetration delta."""
    return law.stiffness * delta**law.exponent


def patch_points() -> dict[str, tuple[float, float]]:
    """Named points over the interior of the patch: vertices, edge midpoints, face centroids, near-misses."""
    eps = 1e-12
    return {
        "vertex_valence8": (3 * H, 3 * H),
        "vertex_valence4": (3 * H, 2 * H),
        "edge_x": (3.5 * H, 3 * H),
        "edge_y": (3 * H, 2.5 * H),
        "edge_diagonal": (2.5 * H, 2.5 * H),
        "face_centre": ((3 + 2 / 3) * H, (3 + 1 / 3) * H),
        "near_vertex": (3 * H + eps, 3 * H - eps),
        "near_edge": (3.5 * H, 3 * H + eps),
        "near_diagonal": (2.5 * H + eps, 2.5 * H),
        "generic": (2.37 * H, 3.81 * H),
    }


# ------------------------------------------------------------------------------------ no double counting


@pytest.mark.parametrize("name", QUERIES)
@pytest.mark.parametrize("where", patch_points())
def test_sphere_on_flat_patch_gives_the_law_once(name: str, where: str) -> None:
    """Over a vertex, an edge or a face interior a pressed sphere gets exactly k delta^e, along +z."""
    x, faces = patch()
    r, delta = 0.004, 0.0007
    tools = C.Tools.spheres([r], LAW)
    px, py = patch_points()[where]
    out = query(name, x, faces, tools, np.array([[px, py, r - delta]]))
    want = law_force(delta)
    np.testing.assert_allclose(out.tool_force[0, 0], [0.0, 0.0, want], rtol=1e-12, atol=1e-12 * want)
    np.testing.assert_allclose(
        out.vertex_force[0].sum(axis=0), [0.0, 0.0, -want], rtol=1e-12, atol=1e-12 * want
    )
    assert out.penetration[0, 0] == pytest.approx(delta, rel=1e-12)


@pytest.mark.parametrize("name", QUERIES)
def test_sphere_on_rotated_patch_anywhere(name: str) -> None:
    """The same on a randomly rotated patch (no exact zeros), at random points and feature near-misses."""
    rng = np.random.default_rng(1)
    x, faces = patch()
    rot, shift = rotation(rng), rng.standard_normal(3) * 0.01
    r, delta = 0.003, 0.0005
    points = list(patch_points().values()) + [tuple(rng.uniform(1.5 * H, 4.5 * H, 2)) for _ in range(40)]
    tips = np.array([[[px, py, r - delta]] for px, py in points])
    xs = np.repeat((x @ rot.T + shift)[None], len(points), axis=0)
    out = query(name, xs, faces, C.Tools.spheres([r], LAW), tips @ rot.T + shift)
    want = law_force(delta) * rot[:, 2]
    np.testing.assert_allclose(
        out.tool_force[:, 0], np.broadcast_to(want, (len(points), 3)), rtol=1e-8, atol=1e-10
    )


@pytest.mark.parametrize("name", QUERIES)
def test_sphere_on_a_tented_vertex_counts_once(name: str) -> None:
    """A vertex lifted out of a flat-ish patch (a convex apex shared by six faces) pushes back once."""
    x, faces = patch()
    apex = 3 * 7 + 3
    x[apex, 2] = 1e-4
    r, delta = 0.004, 0.0006
    out = query(name, x, faces, C.Tools.spheres([r], LAW), np.array([[3 * H, 3 * H, 1e-4 + r - delta]]))
    want = law_force(delta)
    np.testing.assert_allclose(out.tool_force[0, 0], [0.0, 0.0, want], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(out.vertex_force[0, apex], [0.0, 0.0, -want], rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("name", QUERIES)
def test_small_tool_over_a_face_centre_still_contacts(name: str) -> None:
    """A tool far narrower than an edge cannot slip between vertices: the face itself pushes back."""
    x, faces = patch()
    r, delta = 0.05 * H, 0.01 * H
    px, py = patch_points()["face_centre"]
    out = query(name, x, faces, C.Tools.spheres([r], LAW), np.array([[px, py, r - delta]]))
    assert out.tool_force[0, 0, 2] == pytest.approx(law_force(delta), rel=1e-12)
    assert np.count_nonzero(np.abs(out.vertex_force[0, :, 2]) > 0) == 3  # barycentric share to one face


# ------------------------------------------------------------------------------------------- capsules

CAPSULES = {
    "along_x": ((1.0, 0.0, 0.0), (1.3 * H, 3.4 * H), 3 * H),
    "along_y_over_grid_line": ((0.0, 1.0, 0.0), (3 * H, 1.2 * H), 3 * H),
    "diagonal_over_edges": ((1.0, 1.0, 0.0), (1.0 * H, 1.0 * H), 4 * H),
    "tip_off_the_patch": ((1.0, 0.0, 0.0), (-2.0 * H, 2.7 * H), 4 * H),
}


@pytest.mark.parametrize("name", QUERIES)
@pytest.mark.parametrize("case", CAPSULES)
def test_capsule_lying_across_the_patch(name: str, case: str) -> None:
    """A shaft lying flat is one line contact: the law's force once, acting at the contact's middle."""
    x, faces = patch()
    axis, (px, py), length = CAPSULES[case]
    r, delta = 0.003, 0.0004
    tools = C.Tools([r], [length], [axis], LAW)
    tip = np.array([[px, py, r - delta]])
    out = query(name, x, faces, tools, tip)
    want = law_force(delta)
    np.testing.assert_allclose(out.tool_force[0, 0], [0, 0, want], rtol=1e-9, atol=1e-12)
    a = tools.axis[0]
    # middle of the part of the shaft over the patch [0, 6H]^2, on the surface
    s = np.linspace(0.0, length, 200001)
    over = np.all((tip[0, :2] + s[:, None] * a[:2] >= 0) & (tip[0, :2] + s[:, None] * a[:2] <= 6 * H), axis=1)
    middle = 0.5 * (s[over].min() + s[over].max())
    lever = np.array([*(middle * a[:2]), -(r - delta)])
    np.testing.assert_allclose(out.tool_torque[0, 0], np.cross(lever, [0, 0, want]), rtol=1e-4, atol=1e-12)


@pytest.mark.parametrize("name", QUERIES)
def test_capsule_lying_on_a_rotated_patch(name: str) -> None:
    """The line contact holds without exact zeros: rotated patch, shaft parallel to round-off."""
    rng = np.random.default_rng(2)
    x, faces = patch()
    rot = rotation(rng)
    r, delta, length = 0.003, 0.0004, 3 * H
    tools = C.Tools([r], [length], [rot @ [1.0, 0.3, 0.0]], LAW)
    tip = np.array([[1.3 * H, 2.2 * H, r - delta]]) @ rot.T
    out = query(name, x @ rot.T, faces, tools, tip)
    np.testing.assert_allclose(out.tool_force[0, 0], law_force(delta) * rot[:, 2], rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("name", QUERIES)
@pytest.mark.parametrize("tilt", [1e-3, -1e-3])
def test_tilted_capsule_touches_with_its_lower_end(name: str, tilt: float) -> None:
    """A slightly tilted shaft is a point contact at its lower end, with that end's penetration."""
    x, faces = patch()
    r, delta, length = 0.003, 0.0004, 3 * H
    tools = C.Tools([r], [length], [(1.0, 0.0, tilt)], LAW)
    a = tools.axis[0]
    tip = np.array([[1.3 * H, 3.4 * H, r - delta]])
    out = query(name, x, faces, tools, tip)
    lower = 0.0 if tilt > 0 else length
    depth = delta - lower * a[2]
    want = law_force(depth)
    np.testing.assert_allclose(out.tool_force[0, 0], [0, 0, want], rtol=1e-12, atol=1e-14)
    lever = np.array([lower * a[0], 0.0, lower * a[2] - (r - delta)])
    np.testing.assert_allclose(out.tool_torque[0, 0], np.cross(lever, [0, 0, want]), rtol=1e-9, atol=1e-14)


# --------------------------------------------------------------------------------------------- balance


def random_contacts(rng: np.random.Generator, batch: int, subdivisions: int = 2):  # type: ignore[no-untyped-def]
    """A jittered icosphere and tools (2 spheres, 2 capsules) pushed into it at random points."""
    x0, faces = sphere_mesh(subdivisions)
    x = x0 + 0.0003 * rng.standard_normal((batch, *x0.shape))
    v = 0.05 * rng.standard_normal(x.shape)
    radius = np.array([0.004, 0.006, 0.003, 0.005])
    length = np.array([0.0, 0.0, 0.02, 0.03])
    axis = rng.standard_normal((4, 3))
    direction = rng.standard_normal((batch, 4, 3))
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    tip = direction * (0.05 + radius[:, None] - rng.uniform(0.002, 0.004, (batch, 4, 1)))
    tool_v = 0.05 * rng.standard_normal(tip.shape)
    law = C.ContactLaw(stiffness=2000.0, exponent=1.5, damping=2.0, friction=0.4, slip_velocity=0.01)
    return x, v, faces, C.Tools(radius, length, axis, law), tip, tool_v


@pytest.mark.parametrize("name", QUERIES)
def test_action_equals_reaction(name: str) -> None:
    """Per tool: sum of vertex forces = -tool force; moment of the vertex forces about the tip = -torque."""
    rng = np.random.default_rng(3)
    x, v, faces, tools, tip, tool_v = random_contacts(rng, batch=8)
    for t in range(tools.n_tools):
        one = C.Tools(tools.radius_m[t : t + 1], tools.length_m[t : t + 1], tools.axis[t : t + 1], tools.law)
        out = query(name, x, faces, one, tip[:, t : t + 1], v, tool_v[:, t : t + 1])
        assert np.all(out.penetration > 0)
        scale = np.abs(out.tool_force).max()
        np.testing.assert_allclose(out.vertex_force.sum(axis=1), -out.tool_force[:, 0], atol=1e-12 * scale)
        moment = np.cross(x - tip[:, t : t + 1], out.vertex_force).sum(axis=1)
        np.testing.assert_allclose(moment, -out.tool_torque[:, 0], atol=1e-12 * scale)


@pytest.mark.parametrize("name", QUERIES)
def test_no_force_without_penetration(name: str) -> None:
    """Just outside the radius of a face, an edge, a vertex or a lying shaft: exactly zero."""
    x, faces = patch()
    r = 0.004
    tips = np.array([[[px, py, r * (1 + 1e-12)]] for px, py in patch_points().values()])
    xs = np.repeat(x[None], len(tips), axis=0)
    for tools in (C.Tools.spheres([r], LAW), C.Tools([r], [2 * H], [(1.0, 0.2, 0.0)], LAW)):
        out = query(name, xs, faces, tools, tips)
        for arr in (out.vertex_force, out.tool_force, out.tool_torque, out.penetration):
            assert np.all(arr == 0.0)


# -------------------------------------------------------------------------------------------- the law


def test_friction_is_bounded_and_opposes_sliding() -> None:
    """|f_t| <= mu f_n and f_t . v_t <= 0 for random slips, in the law and through the tool query."""
    rng = np.random.default_rng(4)
    law = C.ContactLaw(stiffness=2000.0, friction=0.5, slip_velocity=1e-3)
    fn = rng.uniform(0.0, 3.0, 1000)
    vt = rng.standard_normal((1000, 3)) * 10.0 ** rng.uniform(-6, 1, (1000, 1))
    ft = C.friction_force(law, fn, vt)
    assert np.all(np.linalg.norm(ft, axis=1) <= law.friction * fn * (1 + 1e-12))
    assert np.all(np.einsum("ij,ij->i", ft, vt) <= 0)
    # through the query: a sliding flat patch under a pressed sphere
    x, faces = patch()
    r, delta = 0.004, 0.0006
    tools = C.Tools.spheres(
        [r], C.ContactLaw(stiffness=2000.0, damping=1.0, friction=0.5, slip_velocity=1e-3)
    )
    batch = 32
    xs = np.repeat(x[None], batch, axis=0)
    slip = rng.standard_normal((batch, 1, 3)) * 0.01
    v = np.broadcast_to(slip, xs.shape).copy()
    tips = np.broadcast_to([[[2.4 * H, 3.3 * H, r - delta]]], (batch, 1, 3)).copy()
    for name in QUERIES:
        out = query(name, xs, faces, tools, tips, v)
        on_surface = out.vertex_force.sum(axis=1)
        normal = on_surface[:, 2:]
        tangential = on_surface.copy()
        tangential[:, 2] = 0.0
        assert np.all(np.linalg.norm(tangential, axis=1) <= 0.5 * np.abs(normal[:, 0]) * (1 + 1e-12))
        slip_t = slip[:, 0].copy()
        slip_t[:, 2] = 0.0
        assert np.all(np.einsum("ij,ij->i", tangential, slip_t) <= 0)


@pytest.mark.parametrize("name", QUERIES)
def test_creep_velocity_under_a_steady_load(name: str) -> None:
    """At v = v_eps F / sqrt((mu f_n)^2 - F^2) the regularised friction carries exactly the load F."""
    law = C.ContactLaw(stiffness=2000.0, friction=0.4, slip_velocity=2e-3)
    x, faces = patch()
    r, delta = 0.004, 0.0006
    fn = law_force(delta, law)
    loads = np.array([0.01, 0.3, 0.9, 0.999]) * law.friction * fn
    creep = law.slip_velocity * loads / np.sqrt((law.friction * fn) ** 2 - loads**2)
    v = np.zeros((len(loads), *x.shape))
    v[..., 0] = creep[:, None]
    tips = np.broadcast_to([[[3.3 * H, 2.6 * H, r - delta]]], (len(loads), 1, 3)).copy()
    out = query(name, np.repeat(x[None], len(loads), axis=0), faces, C.Tools.spheres([r], law), tips, v)
    np.testing.assert_allclose(-out.vertex_force.sum(axis=1)[:, 0], loads, rtol=1e-10)
    np.testing.assert_allclose(np.linalg.norm(C.friction_force(law, fn, v[:, 0]), axis=1), loads, rtol=1e-12)


@pytest.mark.parametrize("name", QUERIES)
def test_never_pulls(name: str) -> None:
    """A fast-withdrawing tool with damping on gets no force (clipped at zero), never a negative one."""
    law = C.ContactLaw(stiffness=2000.0, damping=5.0, friction=0.3)
    x, faces = patch()
    r, delta = 0.004, 0.0006
    speeds = np.array([-1.0, -0.1, 0.0, 0.1, 0.2, 1.0, 10.0])  # tool velocity along +z (away from the patch)
    tool_v = np.zeros((len(speeds), 1, 3))
    tool_v[:, 0, 2] = speeds
    tips = np.broadcast_to([[[3.3 * H, 2.6 * H, r - delta]]], (len(speeds), 1, 3)).copy()
    out = query(
        name, np.repeat(x[None], len(speeds), axis=0), faces, C.Tools.spheres([r], law), tips, None, tool_v
    )
    fz = out.tool_force[:, 0, 2]
    assert np.all(fz >= 0)
    np.testing.assert_allclose(
        fz, np.maximum(law_force(delta, law) * (1 - law.damping * speeds), 0), rtol=1e-12
    )
    assert np.all(out.tool_force[speeds > 0.2] == 0)


def test_hunt_crossley_law_and_stiffness() -> None:
    """f_n = k delta^e (1 + c delta_dot) clipped; k_eff = d f_n / d delta = e k delta^(e-1) by differences."""
    law = C.ContactLaw(stiffness=3000.0, exponent=1.5, damping=0.7)
    delta = np.array([1e-4, 5e-4, 2e-3])
    assert np.all(C.hunt_crossley(law, -delta, 0.0) == 0)
    assert np.all(C.hunt_crossley(law, delta, -2.0) == 0)  # 1 + c delta_dot < 0: no pull
    np.testing.assert_allclose(C.hunt_crossley(law, delta, 0.3), 3000 * delta**1.5 * 1.21, rtol=1e-14)
    h = 1e-9
    fd = (C.hunt_crossley(law, delta + h, 0.0) - C.hunt_crossley(law, delta - h, 0.0)) / (2 * h)
    np.testing.assert_allclose(C.contact_stiffness(law, delta), fd, rtol=1e-6)
    fd_rate = (C.hunt_crossley(law, delta, h) - C.hunt_crossley(law, delta, -h)) / (2 * h)
    np.testing.assert_allclose(C.contact_damping(law, delta), fd_rate, rtol=1e-6)
    assert C.contact_stiffness(law, 0.0) == 0
    assert C.contact_stiffness(C.ContactLaw(stiffness=10.0, exponent=1.0), 0.0) == 10.0


def test_law_and_tools_validate() -> None:
    """Out-of-range constants fail at construction; axes and normals are normalised."""
    for bad in (
        {"stiffness": 0.0},
        {"stiffness": 1.0, "exponent": 0.5},
        {"stiffness": 1.0, "slip_velocity": 0.0},
        {"stiffness": 1.0, "friction": -0.1},
        {"stiffness": float("nan")},
    ):
        with pytest.raises(ValueError):
            C.ContactLaw(**bad)
    tools = C.Tools([0.01], [0.02], [(0.0, 3.0, 4.0)], LAW)
    np.testing.assert_allclose(tools.axis, [[0.0, 0.6, 0.8]])
    with pytest.raises(ValueError):
        C.Tools([0.01], [0.02], [(0.0, 0.0, 0.0)], LAW)
    with pytest.raises(ValueError):
        C.Tools([-0.01], [0.02], [(0.0, 0.0, 1.0)], LAW)
    planes = C.Planes([[0.0, 0.0, 0.0]], [[0.0, 0.0, 2.0]], LAW)
    np.testing.assert_allclose(planes.normal, [[0.0, 0.0, 1.0]])


# ------------------------------------------------------------------------------------------ energy


def elastic_energy(
    name: str, x: np.ndarray, faces: np.ndarray, tools: C.Tools, tip: np.ndarray
) -> np.ndarray:
    """k delta^(e+1) / (e+1) per env (B,), for single-contact configurations (a convex surface)."""
    law = tools.law
    delta = query(name, x, faces, tools, tip).penetration[:, 0]
    return law.stiffness * delta ** (law.exponent + 1) / (law.exponent + 1)


@pytest.mark.parametrize("name", QUERIES)
@pytest.mark.parametrize("length", [0.0, 0.02])
def test_elastic_force_is_minus_the_energy_gradient(name: str, length: float) -> None:
    """Without damping and friction every vertex force and the tool force are -grad E (central
    differences), for contacts over faces, edges and vertices of a convex icosphere."""
    rng = np.random.default_rng(5)
    x0, faces = sphere_mesh(1)
    x0 = x0 @ rotation(rng).T
    tools = C.Tools([0.006], [length], [rng.standard_normal(3)], LAW)
    hstep = 1e-8
    for _ in range(6):
        d = rng.standard_normal(3)
        d /= np.linalg.norm(d)
        if length > 0 and d @ tools.axis[0] < 0.3:  # keep the shaft pointing away from the sphere
            d = d + tools.axis[0]
            d /= np.linalg.norm(d)
        tip = (d * (0.05 + 0.006 - 0.0045))[None]  # over faces, edges and vertices alike
        out = query(name, x0, faces, tools, tip)
        assert out.penetration[0, 0] > 0
        # every coordinate of every vertex and of the tip, +- h, in one batch
        n = x0.size
        xs = np.repeat(x0[None], 2 * n + 6, axis=0)
        tips = np.repeat(tip[None], 2 * n + 6, axis=0)
        flat = xs.reshape(2 * n + 6, -1)
        flat[np.arange(n), np.arange(n)] += hstep
        flat[n + np.arange(n), np.arange(n)] -= hstep
        for k in range(3):
            tips[2 * n + k, 0, k] += hstep
            tips[2 * n + 3 + k, 0, k] -= hstep
        energy = elastic_energy(name, xs, faces, tools, tips)
        grad_x = ((energy[:n] - energy[n : 2 * n]) / (2 * hstep)).reshape(x0.shape)
        grad_p = (energy[2 * n : 2 * n + 3] - energy[2 * n + 3 :]) / (2 * hstep)
        scale = np.abs(out.tool_force).max()
        np.testing.assert_allclose(out.vertex_force[0], -grad_x, atol=1e-5 * scale)
        np.testing.assert_allclose(out.tool_force[0, 0], -grad_p, atol=1e-5 * scale)


def cycle_work(name: str, law: C.ContactLaw, steps: int = 2000) -> tuple[float, float]:
    """Work of the contact on a sphere tool along a closed loop that presses into, slides over and leaves
    a static patch: (integral of F . dp, integral of |F . dp|), midpoint rule."""
    x, faces = patch()
    r = 0.004
    theta = (np.arange(steps) + 0.5) * 2 * np.pi / steps
    centre = np.array([3.1 * H, 2.9 * H, r + 0.0002])
    amp = np.array([1.7 * H, 0.6 * H, 0.0012])
    tip = centre + amp * np.stack([np.cos(theta), np.sin(2 * theta), np.sin(theta)], -1)
    dp = amp * np.stack([-np.sin(theta), 2 * np.cos(2 * theta), np.cos(theta)], -1)  # d tip / d theta
    omega = 2.0  # rad/s: the loop takes pi seconds
    out = query(
        name,
        np.repeat(x[None], steps, axis=0),
        faces,
        C.Tools.spheres([r], law),
        tip[:, None],
        None,
        (omega * dp)[:, None],
    )
    power = np.einsum("bk,bk->b", out.tool_force[:, 0], dp) * (2 * np.pi / steps)
    return float(power.sum()), float(np.abs(power).sum())


@pytest.mark.parametrize("name", QUERIES)
def test_closed_cycle_dissipates_and_never_creates_energy(name: str) -> None:
    """Elastic only: the work over a closed loop is ~0. With damping or friction it is negative (the agent
    pays), and more so with both."""
    base = {"stiffness": 2000.0, "exponent": 1.5}
    work, scale = cycle_work(name, C.ContactLaw(**base))
    assert scale > 0
    assert abs(work) < 1e-5 * scale
    damped, _ = cycle_work(name, C.ContactLaw(**base, damping=3.0))
    rubbing, _ = cycle_work(name, C.ContactLaw(**base, friction=0.5))
    both, _ = cycle_work(name, C.ContactLaw(**base, damping=3.0, friction=0.5))
    assert damped < -100 * abs(work)
    assert rubbing < -100 * abs(work)
    assert both < min(damped, rubbing)


# --------------------------------------------------------------------------------------- degenerate


@pytest.mark.parametrize("name", QUERIES)
def test_degenerate_contacts_are_finite(name: str) -> None:
    """Centre exactly on a face, an edge or a vertex; a shaft piercing the patch; a shaft lying in it."""
    x, faces = patch()
    r = 0.004
    pts = patch_points()
    spheres = C.Tools.spheres([r], LAW)
    for where in ("face_centre", "edge_x", "edge_diagonal", "vertex_valence8", "vertex_valence4"):
        out = query(name, x, faces, spheres, np.array([[*pts[where], 0.0]]))
        np.testing.assert_allclose(out.tool_force[0, 0], [0, 0, law_force(r)], rtol=1e-12, atol=1e-14)
    piercing = C.Tools([r], [2 * H], [(0.3, 0.1, 1.0)], LAW)  # tip below, shaft up through the patch
    out = query(name, x, faces, piercing, np.array([[*pts["generic"], -0.002]]))
    assert np.all(np.isfinite(out.tool_force)) and out.tool_force[0, 0, 2] > 0  # pushed back up (its side)
    lying = C.Tools([r], [2 * H], [(1.0, 0.0, 0.0)], LAW)
    out = query(name, x, faces, lying, np.array([[*pts["generic"], 0.0]]))
    np.testing.assert_allclose(out.tool_force[0, 0], [0, 0, law_force(r)], rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("name", QUERIES)
def test_concave_crease_pushes_from_both_faces(name: str) -> None:
    """In a V-groove a sphere touches both walls: two contacts, as on the real polyhedron."""
    x, faces = patch()
    x[:, 2] = 0.3 * np.abs(x[:, 0] - 3 * H)  # a groove along the line x = 3H
    r = 0.005
    out = query(name, x, faces, C.Tools.spheres([r], LAW), np.array([[3 * H, 2.5 * H, 0.0045]]))
    dist = (0.0045 - 0.0) / np.sqrt(1 + 0.3**2)  # centre to either wall
    want = 2 * law_force(r - dist) / np.sqrt(1 + 0.3**2)
    np.testing.assert_allclose(out.tool_force[0, 0], [0, 0, want], rtol=1e-9, atol=1e-12)


# ------------------------------------------------------------------------------------------- planes


def test_plane_collider() -> None:
    """A vertex below the plane gets the law's force along the normal, one above gets none; kernel = ref."""
    law = C.ContactLaw(stiffness=500.0, damping=1.0, friction=0.4, slip_velocity=1e-3)
    planes = C.Planes([[0.0, 0.0, 0.01], [0.2, 0.0, 0.0]], [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]], law)
    x = np.array([[[0.0, 0.0, 0.009], [0.0, 0.0, 0.011], [0.1, 0.1, 0.01]]])
    v = np.zeros_like(x)
    f = C.plane_contact(planes, x, v)
    np.testing.assert_allclose(f[0, 0], [0, 0, 500.0 * 0.001**1.5], rtol=1e-12)
    assert np.all(f[0, 1:] == 0)
    rng = np.random.default_rng(6)
    xs = rng.uniform([-0.1, -0.1, 0.0], [0.3, 0.1, 0.02], (4, 50, 3))
    vs = 0.1 * rng.standard_normal(xs.shape)
    ref = C.plane_contact(planes, xs, vs)
    np.testing.assert_allclose(
        K.plane_contact(planes, xs, vs), ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max()
    )
    # friction bounded by mu times the normal part, per vertex against the first plane only
    single = C.Planes([[0.0, 0.0, 0.01]], [[0.0, 0.0, 1.0]], law)
    g = C.plane_contact(single, xs, vs)
    assert np.all(np.linalg.norm(g[..., :2], axis=-1) <= 0.4 * g[..., 2] * (1 + 1e-12))
    assert np.all(np.einsum("bnk,bnk->bn", g[..., :2], vs[..., :2]) <= 0)
    assert np.all(g[..., 2] >= 0)


# ------------------------------------------------------------------------------------- kernel = reference


def assert_same(a: C.ToolContact, b: C.ToolContact, rtol: float) -> None:
    """Every output equal to rtol relative to its largest magnitude."""
    for name in ("vertex_force", "tool_force", "tool_torque", "penetration"):
        u, w = getattr(a, name), getattr(b, name)
        assert u.dtype == w.dtype and u.shape == w.shape
        np.testing.assert_allclose(u, w, rtol=rtol, atol=rtol * max(np.abs(w).max(), 1e-300), err_msg=name)


def test_kernel_equals_reference_float64_and_float32() -> None:
    """Random jittered states with sphere and capsule contacts (damping, friction) on a 162-vertex sphere."""
    rng = np.random.default_rng(7)
    x, v, faces, tools, tip, tool_v = random_contacts(rng, batch=16)
    topo = C.contact_topology(faces, x.shape[1])
    ref = C.tool_contact(topo, tools, x, v, tip, tool_v)
    assert np.count_nonzero(ref.penetration) >= 40
    assert_same(K.tool_contact(topo, tools, x, v, tip, tool_v), ref, 1e-12)
    f32 = [a.astype(np.float32) for a in (x, v, tip, tool_v)]
    ker32 = K.tool_contact(topo, tools, *f32)
    assert ker32.vertex_force.dtype == np.float32
    assert_same(ker32, C.tool_contact(topo, tools, *f32), 1e-6)
    ref64 = C.tool_contact(topo, tools, *(a.astype(np.float64) for a in f32))
    assert_same(ker32, C.ToolContact(*(np.asarray(a, np.float32) for a in vars(ref64).values())), 1e-6)


def test_kernel_equals_reference_on_line_contacts() -> None:
    """The flat-patch cases (pieces and seams) agree too."""
    x, faces = patch()
    topo = C.contact_topology(faces, x.shape[0])
    r, delta = 0.003, 0.0004
    for axis, (px, py), length in CAPSULES.values():
        tools = C.Tools([r], [length], [axis], LAW)
        tip = np.array([[[px, py, r - delta]]])
        args = (x[None], np.zeros((1, *x.shape)), tip, np.zeros_like(tip))
        assert_same(K.tool_contact(topo, tools, *args), C.tool_contact(topo, tools, *args), 1e-12)


def test_batched_equals_single_env_bit_for_bit() -> None:
    """An environment's result does not depend on the batch it sits in (kernel and reference)."""
    rng = np.random.default_rng(8)
    x, v, faces, tools, tip, tool_v = random_contacts(rng, batch=5)
    topo = C.contact_topology(faces, x.shape[1])
    for fn in QUERIES.values():
        batch = fn(topo, tools, x, v, tip, tool_v)
        for b in range(x.shape[0]):
            one = fn(topo, tools, x[b : b + 1], v[b : b + 1], tip[b : b + 1], tool_v[b : b + 1])
            for name in ("vertex_force", "tool_force", "tool_torque", "penetration"):
                assert np.array_equal(getattr(one, name)[0], getattr(batch, name)[b]), name


def test_env_kernel_adds_into_the_callers_buffer() -> None:
    """The per-env function adds vertex forces (for use inside a force evaluation) and sets the tools'."""
    rng = np.random.default_rng(9)
    x, v, faces, tools, tip, tool_v = random_contacts(rng, batch=1)
    topo = C.contact_topology(faces, x.shape[1])
    ref = C.tool_contact(topo, tools, x, v, tip, tool_v)
    out_f = np.ones(x.shape[1:])
    outs = (np.full((4, 3), 7.0), np.full((4, 3), 7.0), np.full(4, 7.0))
    K.tool_contact_env(
        x[0],
        v[0],
        tip[0],
        tool_v[0],
        K.pack_topology(topo),
        K.pack_tools(tools),
        tools.law.as_array(),
        K.make_scratch(topo),
        out_f,
        *outs,
        -1.0,  # the broad phase measures its displacement bound itself
    )
    np.testing.assert_allclose(out_f - 1.0, ref.vertex_force[0], atol=1e-12)
    np.testing.assert_allclose(outs[0], ref.tool_force[0], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(outs[2], ref.penetration[0], rtol=1e-12)


def test_topology() -> None:
    """Each edge once with its two faces; slots and CSR lists consistent; non-manifold input refused."""
    x, faces = sphere_mesh(1)
    topo = C.contact_topology(faces, x.shape[0])
    assert topo.edges.shape[0] == 3 * faces.shape[0] // 2
    assert np.all(topo.edge_faces >= 0)
    for e, (i, j) in enumerate(topo.edges):
        for f, k in zip(topo.edge_faces[e], topo.edge_slots[e], strict=True):
            assert {topo.slot_lo[f, k], topo.slot_hi[f, k]} == {i, j}
            assert topo.face_edges[f, k] == e
    assert np.all(np.diff(topo.vertex_edges_ptr) == np.bincount(topo.edges.ravel()))
    with pytest.raises(ValueError):
        C.contact_topology(np.vstack([faces, faces[:1]]), x.shape[0])

"""The contact kernel's broad phase: its exact shaft-feature distances never overestimate, and its
cached lists are tight (a clear tool is skipped outright, a pressed one lists only nearby features)."""

from __future__ import annotations

import numpy as np

from cavity_env.physics.contact import ContactLaw, Tools
from cavity_env.physics.kernels import _contact
from tests.conftest import sphere_model


def _sampled2(p0: np.ndarray, a: np.ndarray, length: float, tri: np.ndarray, n: int = 60) -> float:
    """The least squared distance over a grid of shaft points and barycentric triangle points (>= the
    true minimum)."""
    s = np.linspace(0.0, length, n if length > 0 else 1)[:, None] * a + p0
    u, w = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    keep = u + w <= 1.0
    lam = np.stack([1 - u[keep] - w[keep], u[keep], w[keep]], axis=1)
    pts = lam @ tri
    return float(np.min(np.sum((s[:, None] - pts[None]) ** 2, axis=-1)))


def test_shaft_triangle_distance_never_exceeds_a_sampled_one_and_is_close_to_it() -> None:
    """Random shafts (balls, capsules, some parallel to the face) against random triangles: the kernel's
    distance is at most the sampled minimum (a broad phase that overestimated would miss contacts) and
    within the grid's resolution of it."""
    rng = np.random.default_rng(7)
    for trial in range(300):
        tri = rng.standard_normal((3, 3))
        p0 = rng.standard_normal(3) * 1.5
        a = rng.standard_normal(3)
        if trial % 4 == 0:  # parallel to the face's plane
            nrm = np.cross(tri[1] - tri[0], tri[2] - tri[0])
            a = np.cross(nrm, a)
        a /= np.linalg.norm(a)
        length = 0.0 if trial % 3 == 0 else float(rng.uniform(0.1, 3.0))
        got = _contact._shaft_triangle2(tuple(p0), tuple(a), length, *(tuple(t) for t in tri))
        sampled = _sampled2(p0, a, length, tri)
        assert got <= sampled * (1 + 1e-12) + 1e-15, trial
        resolution = 3.0 * (np.ptp(tri, axis=0).max() + length) / 59
        assert np.sqrt(sampled) - np.sqrt(got) <= resolution, trial


def test_a_clear_tool_is_skipped_and_a_pressed_one_lists_only_its_neighbourhood() -> None:
    model = sphere_model(2, radius_m=0.05)
    tools = Tools.spheres([0.004, 0.004], ContactLaw(5e3))
    topo = model.contact_topology
    x = model.rest_positions.astype(np.float64)
    top = int(np.argmax(x[:, 2]))
    tips = np.array([x[top] + [0.0, 0.0, 0.003], x[top] * (1 + (0.004 + 0.01) / 0.05)])  # pressed, 1 cm clear
    scratch = _contact.make_scratch(topo, 2)
    packed = _contact.pack_topology(topo), _contact.pack_tools(tools), tools.law.as_array()
    outs = [np.zeros((1, *x.shape)), np.zeros((1, 2, 3)), np.zeros((1, 2, 3)), np.zeros((1, 2))]
    velocity = np.zeros((1, 2, 3))
    _contact.tool_contact_batch(x[None], 0 * x[None], tips[None], velocity, *packed, scratch, *outs)
    counts, cache = scratch[_contact.LIST_N], scratch[_contact.T_CACHE]
    assert outs[3][0, 0] > 0.0 and outs[3][0, 1] == 0.0
    assert counts[1].tolist() == [0, 0, 0] and cache[1, _contact.CLEAR] == cache[1, _contact.MARGIN]
    # pressed 1 mm onto a vertex: its ring of faces, no more (the 162-vertex sphere's valence is 5 or 6)
    assert 5 <= counts[0, 0] <= 6, counts[0]

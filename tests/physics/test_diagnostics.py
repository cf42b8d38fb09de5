"""Diagnostics as physics: enclosed volume and its gradient, energies, momentum, shape error."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cavity_env.physics import Model, Terms
from cavity_env.physics import diagnostics as dg
from cavity_env.physics import forces as fo
from tests.conftest import sphere_model

RADIUS = 0.05  # m, the conftest default


def perturbed_positions(
    model: Model, rng: np.random.Generator, batch: int = 4, scale: float = 0.1
) -> np.ndarray:
    """Rest positions plus Gaussian noise of ``scale`` bounding radii, (B, N, 3)."""
    noise = rng.standard_normal((batch, model.n_vertices, 3))
    return model.rest_positions + scale * model.bounding_radius * noise


# --- enclosed volume -----------------------------------------------------------------------------------


def test_rest_volume_converges_to_the_ball_from_below_at_second_order() -> None:
    """The inscribed icosphere's volume is below 4/3 pi r^3 and its deficit falls ~4x per subdivision."""
    ball = 4.0 / 3.0 * math.pi * RADIUS**3
    deficits = [1.0 - sphere_model(s).rest_volume / ball for s in (1, 2, 3, 4)]
    assert all(d > 0.0 for d in deficits)
    assert deficits[0] < 0.15 and deficits[2] < 0.01
    ratios = np.array(deficits[:-1]) / np.array(deficits[1:])
    assert np.all((ratios > 3.5) & (ratios < 4.5)), ratios


@pytest.mark.parametrize("subdivisions", [0, 1, 2, 3])
def test_enclosed_volume_at_rest_is_exactly_the_rest_volume(subdivisions: int) -> None:
    """enclosed_volume of the rest state equals Model.rest_volume to the bit, for every env of a batch."""
    model = sphere_model(subdivisions)
    for batch in (1, 2, 5):
        volume = dg.enclosed_volume(model, model.state(batch).x)
        np.testing.assert_array_equal(volume, model.rest_volume)
    np.testing.assert_array_equal(dg.volume_ratio(model, model.state(3).x), 1.0)


def test_enclosed_volume_is_invariant_under_rigid_motion(rng: np.random.Generator) -> None:
    """Rotating and translating a deformed surface leaves its enclosed volume unchanged."""
    model = sphere_model(2)
    x = perturbed_positions(model, rng)
    rotation = Rotation.random(random_state=7).as_matrix()
    moved = x @ rotation.T + np.array([0.3, -1.2, 0.7])
    np.testing.assert_allclose(dg.enclosed_volume(model, moved), dg.enclosed_volume(model, x), rtol=1e-12)


def test_enclosed_volume_scales_as_the_cube(rng: np.random.Generator) -> None:
    """Scaling a surface by s about any point scales its volume by s^3."""
    model = sphere_model(2)
    x = perturbed_positions(model, rng)
    centre = np.array([0.01, 0.02, -0.03])
    for s in (0.1, 0.7, 3.0):
        scaled = centre + s * (x - centre)
        np.testing.assert_allclose(
            dg.enclosed_volume(model, scaled), s**3 * dg.enclosed_volume(model, x), rtol=1e-12
        )


def test_enclosed_volume_flips_sign_when_the_surface_is_turned_inside_out(rng: np.random.Generator) -> None:
    """A mirror (one coordinate negated) or a point reflection (det -1 in 3-D) negates the volume."""
    model = sphere_model(2)
    x = perturbed_positions(model, rng)
    volume = dg.enclosed_volume(model, x)
    assert np.all(volume > 0.0)
    centroid = x.mean(axis=1, keepdims=True)
    mirrored = x * np.array([1.0, -1.0, 1.0])
    reflected = 2.0 * centroid - x
    for inverted in (mirrored, reflected):
        np.testing.assert_allclose(dg.enclosed_volume(model, inverted), -volume, rtol=1e-12)
        assert np.all(dg.volume_ratio(model, inverted) < 0.0)


def test_volume_gradient_matches_finite_differences(rng: np.random.Generator) -> None:
    """volume_gradient equals the central difference of enclosed_volume (V is linear per coordinate)."""
    model = sphere_model(1)
    x = perturbed_positions(model, rng, batch=1, scale=0.2)[0]
    n3, h = x.size, 1e-6
    steps = h * np.eye(n3).reshape(n3, *x.shape)
    fd = (dg.enclosed_volume(model, x + steps) - dg.enclosed_volume(model, x - steps)) / (2.0 * h)
    grad = fo.volume_gradient(model, x[None])[0]
    np.testing.assert_allclose(grad, fd.reshape(x.shape), rtol=1e-8, atol=1e-10 * np.abs(grad).max())


def test_volume_gradient_obeys_translation_rotation_and_euler_identities(rng: np.random.Generator) -> None:
    """sum dV/dx = 0 (translation), sum x x dV/dx = 0 (rotation), sum x . dV/dx = 3 V (V is cubic)."""
    model = sphere_model(2)
    x = perturbed_positions(model, rng, scale=0.2)
    grad = fo.volume_gradient(model, x)
    volume = dg.enclosed_volume(model, x)
    size = RADIUS**2 * model.n_vertices
    np.testing.assert_allclose(grad.sum(axis=1), 0.0, atol=1e-14 * size)
    np.testing.assert_allclose(np.cross(x, grad).sum(axis=1), 0.0, atol=1e-14 * size * RADIUS)
    np.testing.assert_allclose(np.einsum("bnk,bnk->b", x, grad), 3.0 * volume, rtol=1e-12)


# --- energies, momentum, shape error -------------------------------------------------------------------


def test_kinetic_energy_and_momentum_of_a_uniform_velocity() -> None:
    """A uniform velocity v gives kinetic energy M |v|^2 / 2 and momentum M v."""
    model = sphere_model(2, total_mass_kg=0.37)
    velocity = np.array([[0.2, -0.5, 1.5], [0.0, 0.0, 0.0], [-3.0, 1.0, 0.25]])
    v = np.broadcast_to(velocity[:, None, :], (3, model.n_vertices, 3))
    np.testing.assert_allclose(
        dg.kinetic_energy(model, v), 0.5 * 0.37 * (velocity**2).sum(axis=1), rtol=1e-12
    )
    np.testing.assert_allclose(dg.momentum(model, v), 0.37 * velocity, rtol=1e-12, atol=0.0)


def test_kinetic_energy_weights_each_vertex_by_its_mass(rng: np.random.Generator) -> None:
    """Kinetic energy is sum_i m_i |v_i|^2 / 2 for non-uniform masses and velocities."""
    model = sphere_model(1)
    mass = rng.uniform(0.001, 0.01, model.n_vertices)
    model = model.replace(mass=mass)
    v = rng.standard_normal((2, model.n_vertices, 3))
    expected = 0.5 * (mass[None, :] * (v**2).sum(axis=2)).sum(axis=1)
    np.testing.assert_allclose(dg.kinetic_energy(model, v), expected, rtol=1e-12)
    np.testing.assert_allclose(dg.momentum(model, v), (mass[None, :, None] * v).sum(axis=1), rtol=1e-12)


def test_shape_error_of_a_translation_is_its_length_over_the_radius() -> None:
    """Translating the rest shape by d gives shape error |d| / R; the rest shape gives 0."""
    model = sphere_model(2)
    d = np.array([[0.003, -0.004, 0.0], [0.0, 0.0, 0.0], [0.05, 0.05, -0.05]])
    x = model.rest_positions + d[:, None, :]
    assert model.bounding_radius == pytest.approx(RADIUS, rel=1e-12)
    np.testing.assert_allclose(dg.shape_error(model, x), np.linalg.norm(d, axis=1) / RADIUS, rtol=1e-12)


def test_shape_error_is_rms_displacement_over_the_radius(rng: np.random.Generator) -> None:
    """Shape error is sqrt(mean_i |x_i - x0_i|^2) / R for an arbitrary deformation."""
    model = sphere_model(1)
    x = perturbed_positions(model, rng)
    d2 = ((x - model.rest_positions) ** 2).sum(axis=2)
    np.testing.assert_allclose(dg.shape_error(model, x), np.sqrt(d2.mean(axis=1)) / RADIUS, rtol=1e-12)


def test_potential_energies_vanish_at_rest_and_are_positive_away() -> None:
    """Spring, shape and volume energies are 0 at rest and > 0 when deformed; gravity is 0 at rest."""
    terms = Terms(gravity=True, volume=True)
    model = sphere_model(1, bulk_modulus_pa=1e4, terms=terms)
    rest = model.state(1).x
    for energy in (dg.spring_energy, dg.shape_spring_energy, dg.volume_energy, dg.gravity_energy):
        np.testing.assert_array_equal(energy(model, rest), 0.0)
    squashed = rest * np.array([1.0, 1.0, 0.8])
    for energy in (dg.spring_energy, dg.shape_spring_energy, dg.volume_energy):
        assert energy(model, squashed)[0] > 0.0
    np.testing.assert_array_equal(dg.potential_energy(model, rest), 0.0)


def test_potential_energy_counts_only_the_terms_that_are_on(rng: np.random.Generator) -> None:
    """potential_energy sums exactly the energies of the conservative terms switched on."""
    x = perturbed_positions(sphere_model(1), rng)
    on = sphere_model(1, bulk_modulus_pa=1e4, terms=Terms(gravity=True, volume=True))
    off = on.replace(terms=Terms(shape_springs=False, gravity=False, volume=False))
    every = sum(
        e(on, x) for e in (dg.spring_energy, dg.shape_spring_energy, dg.gravity_energy, dg.volume_energy)
    )
    np.testing.assert_allclose(dg.potential_energy(on, x), every, rtol=1e-12)
    np.testing.assert_allclose(dg.potential_energy(off, x), dg.spring_energy(off, x), rtol=1e-12)
    v = rng.standard_normal(x.shape)
    np.testing.assert_allclose(
        dg.total_energy(on, x, v), dg.kinetic_energy(on, v) + dg.potential_energy(on, x), rtol=1e-12
    )

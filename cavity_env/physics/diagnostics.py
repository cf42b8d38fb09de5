"""Diagnostics of a batched state: energies, enclosed volume, shape error, momentum.

All functions are pure, take positions/velocities (B, N, 3) and return one value per environment (B,)
(or (B, 3) for momentum). Energies in J.
"""

from __future__ import annotations

import numpy as np

from cavity_env.arrays import FloatArray
from cavity_env.physics.forces import anchor_positions, enclosed_volume
from cavity_env.physics.hinges import dihedral_angles
from cavity_env.physics.model import Model

__all__ = [
    "bending_energy",
    "enclosed_volume",
    "gravity_energy",
    "kinetic_energy",
    "momentum",
    "potential_energy",
    "shape_error",
    "shape_spring_energy",
    "spring_energy",
    "total_energy",
    "volume_energy",
    "volume_ratio",
]


def kinetic_energy(model: Model, v: FloatArray) -> FloatArray:
    """Kinetic energy ``sum m v^2 / 2``, (B,), J."""
    return 0.5 * np.einsum("n,bnk,bnk->b", model.mass, v, v)


def spring_energy(model: Model, x: FloatArray) -> FloatArray:
    """Elastic energy of the surface springs, ``ks (|dx| - r)^2 / 2`` summed over edges, (B,), J."""
    dx = x[:, model.edges[:, 0]] - x[:, model.edges[:, 1]]
    stretch = np.linalg.norm(dx, axis=2) - model.rest_length
    if model.edge_scale is not None:
        return 0.5 * np.einsum("e,be,be->b", model.edge_ks, stretch, stretch)
    return 0.5 * model.ks * np.einsum("be,be->b", stretch, stretch)


def shape_spring_energy(model: Model, x: FloatArray) -> FloatArray:
    """Elastic energy of the shape-preserving springs, ``k's |x - g|^2 / 2`` summed, (B,), J.

    ``g``: the virtual nodes (:func:`cavity_env.physics.forces.anchor_positions`): the rest positions,
    or the shape-matched ones, whose energy this is too (zero under any rigid motion; see there).
    """
    dx = x - (model.rest_positions if model.anchor == "world" else anchor_positions(model, x))
    if model.vertex_scale is not None:
        return 0.5 * np.einsum("n,bnk,bnk->b", model.vertex_ks_shape, dx, dx)
    return 0.5 * model.ks_shape * np.einsum("bnk,bnk->b", dx, dx)


def gravity_energy(model: Model, x: FloatArray) -> FloatArray:
    """Gravitational potential ``-sum m g . (x - x0)``, (B,), J (zero at rest)."""
    g = np.asarray(model.gravity, dtype=x.dtype)
    return -np.einsum("n,bnk,k->b", model.mass, x - model.rest_positions, g)


def volume_energy(model: Model, x: FloatArray) -> FloatArray:
    """Energy of the volume penalty ``K (V - V_t)^2 / (2 V_t)``, (B,), J."""
    target = model.target_volume
    dv = enclosed_volume(model, x) - target
    return 0.5 * model.bulk_modulus_pa * dv * dv / target


def bending_energy(model: Model, x: FloatArray) -> FloatArray:
    """Energy of the bending hinges ``k_h (theta_h - rest theta_h)^2 / 2`` summed, (B,), J."""
    rest_angle, weight = model.hinge_rest
    angle, _ = dihedral_angles(x.astype(np.float64, copy=False), model.hinges)
    turn = angle - rest_angle
    return 0.5 * model.bending_rigidity * np.einsum("h,bh,bh->b", weight, turn, turn)


_POTENTIALS = {
    "surface_springs": spring_energy,
    "shape_springs": shape_spring_energy,
    "gravity": gravity_energy,
    "volume": volume_energy,
    "bending": bending_energy,
}


def potential_energy(model: Model, x: FloatArray) -> FloatArray:
    """Sum of the potential energies of the conservative terms that are on, (B,), J."""
    total = np.zeros(x.shape[0], dtype=np.float64)
    for name in model.terms.names():
        if name in _POTENTIALS:
            total = total + _POTENTIALS[name](model, x)
    return total


def total_energy(model: Model, x: FloatArray, v: FloatArray) -> FloatArray:
    """Kinetic plus potential energy, (B,), J."""
    return kinetic_energy(model, v) + potential_energy(model, x)


def volume_ratio(model: Model, x: FloatArray) -> FloatArray:
    """Enclosed volume over rest volume, (B,) (negative once the surface has turned inside out)."""
    return enclosed_volume(model, x) / model.rest_volume


def shape_error(model: Model, x: FloatArray) -> FloatArray:
    """RMS vertex displacement from the rest shape over the bounding radius, (B,), dimensionless."""
    dx = x - model.rest_positions
    return np.sqrt(np.einsum("bnk,bnk->b", dx, dx) / model.n_vertices) / model.bounding_radius


def momentum(model: Model, v: FloatArray) -> FloatArray:
    """Linear momentum ``sum m v``, (B, 3), kg m/s."""
    return np.einsum("n,bnk->bk", model.mass, v)

"""Hinges of a surface mesh: the dihedral angle of each interior edge's two faces and its gradient.

What the bending term (:func:`cavity_env.physics.forces.bending_force`) and its rest geometry
(``Model.hinge_rest``) share; it depends on NumPy alone, so the model and the forces both import it.
"""

from __future__ import annotations

import numpy as np

from cavity_env.arrays import FloatArray
from cavity_env.physics.contact import cross


def _hinge_frame(x: FloatArray, hinges: object) -> tuple[FloatArray, ...]:
    """Corners, edge ``e = x_j - x_i`` and the two faces' normals (twice their areas) of each hinge."""
    h = np.asarray(hinges)
    xi, xj, xk, xl = (x[:, h[:, c]] for c in range(4))
    e = xj - xi
    return xi, xj, xk, xl, e, cross(e, xk - xi), cross(xi - xj, xl - xj)


def dihedral_angles(x: FloatArray, hinges: object) -> tuple[FloatArray, FloatArray]:
    """Signed angle between the two faces' normals of each hinge ``(i, j, k, l)`` (``Model.hinges``),
    about the edge ``i -> j``, rad, and the edge length, m; both (B, H). 0 where the faces are flat."""
    _, _, _, _, e, na, nb = _hinge_frame(x, hinges)
    length = np.linalg.norm(e, axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        sine = np.where(length > 0.0, np.einsum("bhk,bhk->bh", cross(na, nb), e) / length, 0.0)
    return np.arctan2(sine, np.einsum("bhk,bhk->bh", na, nb)), length


def dihedral_gradients(x: FloatArray, hinges: object) -> tuple[FloatArray, FloatArray]:
    """The dihedral angles (B, H) of :func:`dihedral_angles` and their gradients ``dtheta / dx`` at the
    hinges' four corners ``(i, j, k, l)``, (B, 4 H, 3) in that block order (Bridson, Marino and Fedkiw
    2003): ``-|e| n_a / |n_a|^2`` at ``k``, ``-|e| n_b / |n_b|^2`` at ``l``, and the edge's ends weighted
    by where the opposite vertices project on it (the four sum to zero). Zero at a degenerate face."""
    xi, xj, xk, xl, e, na, nb = _hinge_frame(x, hinges)
    angle, length = dihedral_angles(x, hinges)
    with np.errstate(divide="ignore", invalid="ignore"):
        sa = np.einsum("bhk,bhk->bh", na, na)
        sb = np.einsum("bhk,bhk->bh", nb, nb)
        a = np.where((sa > 0.0)[..., None], na / sa[..., None], 0.0)
        b = np.where((sb > 0.0)[..., None], nb / sb[..., None], 0.0)
        inv = np.where(length > 0.0, 1.0 / length, 0.0)

    def along(p: FloatArray) -> FloatArray:
        return (np.einsum("bhk,bhk->bh", p, e) * inv)[..., None]

    g_i = -(along(xk - xj) * a + along(xl - xj) * b)
    g_j = along(xk - xi) * a + along(xl - xi) * b
    g_k = -length[..., None] * a
    g_l = -length[..., None] * b
    return angle, np.concatenate([g_i, g_j, g_k, g_l], axis=1)

"""Geometry on torch tensors that the force terms and the model share: indexing, norms, cross products
and the bending hinges' frames (no model import, so :mod:`~cavity_env.physics.torch_backend.model`
can compute its rest angles with the same arithmetic as the force)."""

from __future__ import annotations

import torch

Tensor = torch.Tensor


def rounded_sqrt(a: Tensor) -> Tensor:
    """sqrt(a), correctly rounded in float32 too.

    Why: torch's vectorised float32 sqrt on the CPU is not correctly rounded (measured: 1 ulp off on
    edge lengths of the 42-vertex sphere), so the float32 rest lengths - the edge lengths of the rounded
    rest shape, correctly rounded - would not be an exact equilibrium. The float64 root of a float32
    number rounded back to float32 is the correctly rounded float32 root.
    """
    if a.dtype == torch.float32 and a.device.type == "cpu":
        return torch.sqrt(a.double()).float()
    return torch.sqrt(a)


def safe_norm(d: Tensor) -> Tensor:
    """|d| over the last axis with a zero gradient (not nan) where d = 0."""
    sq = d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] + d[..., 2] * d[..., 2]
    positive = sq > 0
    return torch.where(positive, rounded_sqrt(torch.where(positive, sq, 1.0)), 0.0)


def take(x: Tensor, index: Tensor) -> Tensor:
    """``x[:, index]`` for a 1-D index: (B, N, 3) -> (B, K, 3).

    Why not ``x[:, index]``: torch's advanced indexing on a non-leading axis was 3x slower than
    ``index_select`` on the CPU at B = 256 (and 100x at B = 16 with two threads on a loaded machine).
    """
    return torch.index_select(x, 1, index)


def cross(a: Tensor, b: Tensor) -> Tensor:
    """Cross product over the last axis (written out, as the reference's kernels do)."""
    return torch.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        dim=-1,
    )


def over(d: Tensor, s: Tensor) -> Tensor:
    """``d / s`` (``s`` one axis shorter) where ``s > 0``, else 0 (gradient-safe)."""
    ok = s > 0
    return torch.where(ok[..., None], d / torch.where(ok, s, 1.0)[..., None], 0.0)


def hinge_frame(hinges: tuple[Tensor, ...], x: Tensor) -> tuple[Tensor, ...]:
    """Per hinge: the dihedral angle (B, H), the corners, the edge, the faces' normals, the edge's
    length and its inverse (0 for a collapsed edge)."""
    i, j, k, l = hinges  # noqa: E741
    xi, xj, xk, xl = take(x, i), take(x, j), take(x, k), take(x, l)
    e = xj - xi
    na, nb = cross(e, xk - xi), cross(xi - xj, xl - xj)
    length = safe_norm(e)
    ok = length > 0
    inv = torch.where(ok, 1.0 / torch.where(ok, length, 1.0), 0.0)
    sine = (cross(na, nb) * e).sum(-1) * inv
    return torch.atan2(sine, (na * nb).sum(-1)), xi, xj, xk, xl, e, na, nb, length, inv

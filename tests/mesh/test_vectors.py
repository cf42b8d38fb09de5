"""unit_vector: the one overflow-safe normalisation of a direction given by a person."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cavity_env.mesh import cap_vertices, icosphere, unit_vector


@pytest.mark.parametrize(
    ("vec", "unit"),
    [
        ((0.0, 0.0, -1e200), (0.0, 0.0, -1.0)),  # the plain norm overflows to inf: (0, 0, -0.0) before
        ((1e-300, 0.0, 0.0), (1.0, 0.0, 0.0)),  # the squared norm underflows to 0: "zero vector" before
        ((5e-324, 0.0, -5e-324), (math.sqrt(0.5), 0.0, -math.sqrt(0.5))),  # subnormal components
        ((1e308, 1e308, 0.0), (math.sqrt(0.5), math.sqrt(0.5), 0.0)),
        ((0.0, 3.0, 4.0), (0.0, 0.6, 0.8)),
        ([2, 0, 0], (1.0, 0.0, 0.0)),
    ],
)
def test_unit_vector_survives_extreme_lengths(vec: tuple[float, ...], unit: tuple[float, ...]) -> None:
    got = unit_vector(vec)
    assert isinstance(got, tuple) and all(isinstance(c, float) for c in got)
    assert got == pytest.approx(unit, rel=1e-15, abs=1e-15)
    assert math.fsum(c * c for c in got) == pytest.approx(1.0, rel=1e-15)


@pytest.mark.parametrize("axis", [(0.0, 0.0, -1.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0)])
def test_axis_unit_vectors_come_back_bit_for_bit(axis: tuple[float, ...]) -> None:
    """The shipped scenes' directions are unchanged, so normalising at load changes no result."""
    assert unit_vector(axis) == axis
    assert unit_vector(np.asarray(axis, dtype=np.float32)) == axis


@pytest.mark.parametrize(
    ("vec", "message"),
    [
        ((0.0, 0.0, 0.0), "must be a non-zero vector"),
        ((-0.0, 0.0, 0.0), "must be a non-zero vector"),
        ((math.nan, 0.0, 1.0), "must be a finite vector"),
        ((math.inf, 0.0, 0.0), "must be a finite vector"),
        ((1.0, 0.0), "must be 3 numbers"),
        (("x", 0.0, 1.0), "must be 3 numbers"),
    ],
)
def test_unit_vector_refuses_zero_non_finite_and_malformed(vec: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        unit_vector(vec)  # type: ignore[arg-type]


def test_cap_vertices_takes_a_huge_or_tiny_direction() -> None:
    """A direction of any finite length selects the same cap (1e200 selected every vertex before)."""
    mesh = icosphere(2)
    bottom = cap_vertices(mesh, (0.0, 0.0, -1.0), 0.1)
    assert 0 < bottom.size < mesh.n_vertices // 4
    assert np.array_equal(cap_vertices(mesh, (0.0, 0.0, -1e200), 0.1), bottom)
    assert np.array_equal(cap_vertices(mesh, (0.0, 0.0, -1e-300), 0.1), bottom)
    with pytest.raises(ValueError, match="not all zero"):
        cap_vertices(mesh, (0.0, 0.0, 0.0), 0.1)

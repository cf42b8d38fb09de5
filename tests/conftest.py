"""Shared fixtures: small models built straight from trimesh icospheres (independent of the mesh layer)."""

from __future__ import annotations

import os

# Many small eigen-solves (stable-step estimates) and matrix products: BLAS threads only fight the
# test processes for the two CI cores. Set before numpy is imported.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import trimesh

from cavity_env.physics import Model


def sphere_model(
    subdivisions: int = 1,
    radius_m: float = 0.05,
    total_mass_kg: float = 0.1,
    pinned: Any = None,
    **params: Any,
) -> Model:
    """A model on an icosphere with uniform lumped masses (tests only)."""
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius_m)
    edges = np.asarray(mesh.edges_unique, dtype=np.int64)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    n = len(vertices)
    mask = np.zeros(n, dtype=bool)
    if pinned is not None:
        mask[pinned] = True
    topo = SimpleNamespace(
        vertices=vertices,
        faces=np.asarray(mesh.faces, dtype=np.int64),
        edges=edges,
        rest_length=np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1),
        mass=np.full(n, total_mass_kg / n),
        pinned=mask,
    )
    return Model.from_topology(topo, **params)


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator: every test run sees the same random states."""
    return np.random.default_rng(12345)


def assert_refused(
    capsys: pytest.CaptureFixture[str], main: Any, args: list[str], prefix: str, *parts: str
) -> str:
    """Run a command's ``main(args)``: status 2 and one line on stderr that starts with ``prefix`` and
    holds every part, no traceback (argparse's own usage errors included)."""
    try:
        code = main(args)
    except SystemExit as exit_:
        code = int(exit_.code or 0)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith(prefix) and err.count("\n") == 1 and "Traceback" not in err, err
    for part in parts:
        assert part in err, f"{part!r} not in {err!r}"
    return err

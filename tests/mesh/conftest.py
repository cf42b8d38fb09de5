"""Raw (vertices, faces) arrays shared by the mesh tests."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh


@pytest.fixture
def sphere() -> tuple[np.ndarray, np.ndarray]:
    """A 42-vertex, 80-face unit icosphere as writable raw arrays."""
    made = trimesh.creation.icosphere(subdivisions=1, radius=1.0)
    return np.array(made.vertices), np.array(made.faces)

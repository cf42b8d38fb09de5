"""Mesh layer: closed surface meshes from primitives or files, their validation, topology and selections.

It imports nothing from the rest of `cavity_env`; the physics layer builds on `Topology`.
"""

from .errors import MeshError
from .io import SUPPORTED_SUFFIXES, load_mesh
from .primitives import PRIMITIVES, capsule, ellipsoid, icosphere, primitive, stomach, tube
from .select import cap_vertices, vertex_normals, vertices_within
from .surface import SurfaceMesh
from .topology import Topology, build_topology
from .validate import validate_mesh
from .vectors import unit_vector

__all__ = [
    "PRIMITIVES",
    "SUPPORTED_SUFFIXES",
    "MeshError",
    "SurfaceMesh",
    "Topology",
    "build_topology",
    "cap_vertices",
    "capsule",
    "ellipsoid",
    "icosphere",
    "load_mesh",
    "primitive",
    "stomach",
    "tube",
    "unit_vector",
    "validate_mesh",
    "vertex_normals",
    "vertices_within",
]

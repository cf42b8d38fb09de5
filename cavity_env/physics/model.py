"""The frozen physical model of a cavity and its mutable batched state.

A :class:`Model` holds everything that does not change during a simulation: topology, rest lengths,
lumped masses, pinned vertices, the material constants of the paper (eq. 1-3) with optional per-edge
and per-vertex factors on them (a mesh-independent or heterogeneous material), which force terms are
on, the virtual-node anchors of the shape-preserving springs (the rest positions, fixed in the world
or following the best-fit rigid motion of the current shape: :data:`ANCHORS`) and the static
contact geometry (the kinematic tools' shapes and the planes; their motion is per-step
:class:`~cavity_env.physics.simulator.Control`). A
:class:`State` holds node positions and velocities for a batch of ``B`` environments that share one
model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from functools import cached_property
from typing import Any, Protocol

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from cavity_env.arrays import FloatArray, IntArray
from cavity_env.physics.contact import ContactTopology, Planes, Tools, contact_topology
from cavity_env.physics.hinges import dihedral_angles

_DTYPES: dict[str, type[np.floating[Any]]] = {"float64": np.float64, "float32": np.float32}

ANCHORS = ("world", "shape_matched")
"""Where the virtual nodes of eq. 3 sit: "world" (the paper: fixed at the rest positions) or
"shape_matched" (Mueller et al. 2005: the rest shape moved by the best-fit rigid motion of the current
shape, so a rigid motion of the whole organ costs nothing; see
:func:`cavity_env.physics.forces.anchor_positions`)."""


class TopologyLike(Protocol):
    """Anything with the topology arrays of :class:`cavity_env.mesh.Topology`."""

    @property
    def vertices(self) -> FloatArray: ...
    @property
    def faces(self) -> IntArray: ...
    @property
    def edges(self) -> IntArray: ...
    @property
    def rest_length(self) -> FloatArray: ...
    @property
    def mass(self) -> FloatArray: ...
    @property
    def pinned(self) -> NDArray[np.bool_]: ...


@dataclass(frozen=True)
class Terms:
    """Which force terms are computed. A term that is off costs nothing."""

    surface_springs: bool = True
    """Damped edge springs, eq. 2."""
    shape_springs: bool = True
    """Zero-rest-length springs to each vertex's virtual node, eq. 3."""
    node_damping: bool = True
    """Velocity damping ``-gamma v`` of eq. 1."""
    gravity: bool = False
    """Uniform gravity ``m g``."""
    volume: bool = False
    """Enclosed-volume penalty ``E = K (V - V_t)^2 / (2 V_t)`` (the paper's future work)."""
    bending: bool = False
    """Bending stiffness of the wall: the discrete-shells hinge energy ``E = D/2 sum_e 3 |e|^2 / A_e
    (theta_e - rest theta_e)^2`` over the interior edges (Grinspun et al. 2003; ``Model.bending_rigidity``
    D). On the NumPy reference and the torch backend; the fast kernel refuses it."""

    def names(self) -> tuple[str, ...]:
        """Names of the terms that are on."""
        return tuple(f.name for f in fields(self) if getattr(self, f.name))


def signed_volume(x: FloatArray, faces: IntArray) -> FloatArray:
    """Signed enclosed volume of each surface ``x`` (B, N, 3) by the divergence theorem, (B,), m^3.

    Per-face triple products are summed along the face axis on their own, so an environment's volume is
    the same to the bit whatever batch it sits in (a single ``einsum`` over faces and batch is not).
    """
    a, b, c = (x[:, faces[:, k]] for k in range(3))
    return np.einsum("bfk,bfk->bf", a, np.cross(b, c)).sum(axis=1) / 6.0


def _rest_length_in(dtype: Any, rest: FloatArray, edges: IntArray, rest_length: FloatArray) -> FloatArray:
    """Rest lengths in a narrower ``dtype`` such that the rounded rest shape is exactly at rest.

    Rounding the float64 lengths would leave every spring off by up to half an ulp of the rounded
    positions (forces of ~1e-7 N in float32, which a large step amplifies). Instead each length is the
    edge length of the rounded positions, computed in ``dtype`` in the kernel's order, plus whatever
    the given length differs from the float64 edge length (zero for a mesh's own lengths, which this
    keeps exact; a deliberate pre-stress survives).
    """
    low = rest.astype(dtype)
    d = low[edges[:, 0]] - low[edges[:, 1]]
    length_low = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
    d64 = rest[edges[:, 0]] - rest[edges[:, 1]]
    length64 = np.sqrt(d64[:, 0] * d64[:, 0] + d64[:, 1] * d64[:, 1] + d64[:, 2] * d64[:, 2])
    out: FloatArray = (length_low.astype(np.float64) + (rest_length - length64)).astype(dtype)
    return out


def _frozen(array: NDArray[Any], dtype: Any) -> NDArray[Any]:
    out = np.array(array, dtype=dtype, copy=True)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class Model:
    """Frozen description of one cavity: topology, material and active force terms.

    All lengths in m, masses in kg, times in s, forces in N.
    """

    rest_positions: FloatArray
    """Initial vertex positions = virtual-node anchors of eq. 3, (N, 3), m."""
    faces: IntArray
    """Triangles with outward winding, (F, 3), int64."""
    edges: IntArray
    """Unique undirected edges ``(i, j)``, (E, 2), int64."""
    rest_length: FloatArray
    """Edge rest lengths r of eq. 2, (E,), m."""
    mass: FloatArray
    """Lumped vertex masses m_i of eq. 1, (N,), kg."""
    pinned: NDArray[np.bool_]
    """Vertices held fixed at their rest position (the support), (N,), bool."""
    ks: float = 50.0
    """Surface spring stiffness of eq. 2, N/m."""
    kd: float = 0.05
    """Surface spring damping of eq. 2, N s/m."""
    ks_shape: float = 5.0
    """Shape-preserving spring stiffness k's of eq. 3, N/m."""
    kd_shape: float = 0.0
    """Shape-preserving spring damping k'd of eq. 3, N s/m."""
    gamma: float = 0.02
    """Node damping gamma of eq. 1, N s/m."""
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    """Gravitational acceleration, m/s^2 (used only when ``terms.gravity``)."""
    bulk_modulus_pa: float = 0.0
    """Volume penalty stiffness K, Pa (used only when ``terms.volume``)."""
    target_volume_ratio: float = 1.0
    """Target enclosed volume over rest volume (>1 inflates a balloon)."""
    bending_rigidity: float = 0.0
    """Bending rigidity D of the wall, N m (used only when ``terms.bending``): a plate of modulus E,
    thickness t and Poisson ratio nu has ``E t^3 / (12 (1 - nu^2))``."""
    terms: Terms = field(default_factory=Terms)
    """Which force terms are on."""
    dtype: str = "float64"
    """Floating-point precision of the simulation: "float64" (default) or "float32"."""
    tools: Tools | None = None
    """Rigid kinematic tools in contact with the surface (shapes and contact law), or None. Their pose
    is not part of the model: :class:`~cavity_env.physics.simulator.Control` moves them each advance."""
    planes: Planes | None = None
    """Static half-space colliders in contact with every vertex (e.g. a table, the support), or None."""
    edge_scale: FloatArray | None = None
    """Per-edge factors on ``ks`` and ``kd`` (columns), (E, 2), >= 0; None = 1 everywhere (the paper's
    one constant per edge, and exactly its arithmetic)."""
    vertex_scale: FloatArray | None = None
    """Per-vertex factors on ``ks_shape``, ``kd_shape`` and ``gamma`` (columns), (N, 3), >= 0; None = 1
    everywhere. Column 0 also weighs the vertices in the shape-matching fit."""
    anchor: str = "world"
    """Virtual nodes of eq. 3: one of :data:`ANCHORS`."""
    start_positions: FloatArray | None = None
    """Positions every state starts from (:meth:`state`), (N, 3), m, e.g. the shape settled under
    gravity on a support; None: the rest positions. The anchors of eq. 3 stay the rest positions."""

    def __post_init__(self) -> None:
        if self.dtype not in _DTYPES:
            raise ValueError(f"Model.dtype: {self.dtype!r} is not one of {sorted(_DTYPES)}")
        fdt = _DTYPES[self.dtype]
        n = np.asarray(self.rest_positions).shape[0]
        checks = {
            "rest_positions": (self.rest_positions, (n, 3)),
            "faces": (self.faces, (np.asarray(self.faces).shape[0], 3)),
            "edges": (self.edges, (np.asarray(self.edges).shape[0], 2)),
            "mass": (self.mass, (n,)),
            "pinned": (self.pinned, (n,)),
            "rest_length": (self.rest_length, (np.asarray(self.edges).shape[0],)),
        }
        if self.edge_scale is not None:
            checks["edge_scale"] = (self.edge_scale, (np.asarray(self.edges).shape[0], 2))
        if self.vertex_scale is not None:
            checks["vertex_scale"] = (self.vertex_scale, (n, 3))
        if self.start_positions is not None:
            checks["start_positions"] = (self.start_positions, (n, 3))
        for name, (arr, shape) in checks.items():
            if np.asarray(arr).shape != shape:
                raise ValueError(f"Model.{name}: shape {np.asarray(arr).shape}, expected {shape}")
        for name in ("ks", "kd", "ks_shape", "kd_shape", "gamma", "bulk_modulus_pa", "bending_rigidity"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"Model.{name}: {value!r} must be finite and >= 0")
        if not (math.isfinite(self.target_volume_ratio) and self.target_volume_ratio > 0.0):
            raise ValueError(f"Model.target_volume_ratio: {self.target_volume_ratio!r} must be > 0")
        if self.anchor not in ANCHORS:
            raise ValueError(f"Model.anchor: {self.anchor!r} is not one of {list(ANCHORS)}")
        for name in ("edge_scale", "vertex_scale"):
            scale = getattr(self, name)
            if scale is None:
                continue
            scale = np.asarray(scale, dtype=np.float64)
            if not (np.all(np.isfinite(scale)) and np.all(scale >= 0.0)):
                raise ValueError(f"Model.{name}: every factor must be finite and >= 0")
            object.__setattr__(self, name, _frozen(scale, np.float64))
        if self.vertex_scale is not None and not np.sum(self.vertex_scale[:, 0]) > 0.0:
            raise ValueError("Model.vertex_scale: the ks_shape factors (column 0) must not all be 0")
        mass = np.asarray(self.mass, dtype=np.float64)
        if not (np.all(np.isfinite(mass)) and np.all(mass > 0.0)):
            raise ValueError("Model.mass: every vertex mass must be finite and > 0")
        rest64 = np.asarray(self.rest_positions, dtype=np.float64)
        object.__setattr__(self, "rest_positions", _frozen(self.rest_positions, fdt))
        if self.start_positions is not None:
            if not np.all(np.isfinite(np.asarray(self.start_positions, dtype=np.float64))):
                raise ValueError("Model.start_positions: every position must be finite")
            object.__setattr__(self, "start_positions", _frozen(self.start_positions, fdt))
        object.__setattr__(self, "faces", _frozen(self.faces, np.int64))
        object.__setattr__(self, "edges", _frozen(self.edges, np.int64))
        rest_length: FloatArray = np.asarray(self.rest_length, dtype=np.float64)
        if fdt is not np.float64:
            rest_length = _rest_length_in(fdt, rest64, np.asarray(self.edges), rest_length)
        object.__setattr__(self, "rest_length", _frozen(rest_length, fdt))
        object.__setattr__(self, "mass", _frozen(self.mass, fdt))
        object.__setattr__(self, "pinned", _frozen(self.pinned, np.bool_))
        object.__setattr__(self, "gravity", tuple(float(g) for g in self.gravity))
        if self.tools is not None and not isinstance(self.tools, Tools):
            raise ValueError(f"Model.tools: {type(self.tools).__name__} is not a contact.Tools (or None)")
        if self.planes is not None and not isinstance(self.planes, Planes):
            raise ValueError(f"Model.planes: {type(self.planes).__name__} is not a contact.Planes (or None)")

    @classmethod
    def from_topology(cls, topology: TopologyLike, **params: Any) -> Model:
        """Build a model from mesh topology arrays and material parameters."""
        return cls(
            rest_positions=topology.vertices,
            faces=topology.faces,
            edges=topology.edges,
            rest_length=topology.rest_length,
            mass=topology.mass,
            pinned=topology.pinned,
            **params,
        )

    def replace(self, **changes: Any) -> Model:
        """A copy with some fields changed (e.g. ``terms``, ``ks_shape``)."""
        return replace(self, **changes)

    @property
    def n_vertices(self) -> int:
        """Number of vertices N."""
        return int(self.rest_positions.shape[0])

    @property
    def n_edges(self) -> int:
        """Number of unique edges E."""
        return int(self.edges.shape[0])

    @property
    def n_tools(self) -> int:
        """Number of kinematic tools T (0 without tools)."""
        return 0 if self.tools is None else self.tools.n_tools

    @property
    def has_contact(self) -> bool:
        """True when the model has tools or planes (contact is then part of every force evaluation)."""
        return self.tools is not None or self.planes is not None

    @cached_property
    def contact_topology(self) -> ContactTopology:
        """Feature adjacency of the surface for the tool-contact query (built on first use: only
        models with tools ever need it)."""
        return contact_topology(self.faces, self.n_vertices)

    @property
    def float_dtype(self) -> type[np.floating[Any]]:
        """The numpy float type of every state array."""
        return _DTYPES[self.dtype]

    def _per_item(self, value: float, scale: FloatArray | None, column: int) -> float | FloatArray:
        if scale is None:
            return value
        out = (value * scale[:, column]).astype(self.float_dtype)
        out.setflags(write=False)
        return out

    @cached_property
    def edge_ks(self) -> float | FloatArray:
        """Surface spring stiffness of each edge, N/m: ``ks`` itself (a float) without ``edge_scale``,
        else (E,) in the model dtype. Broadcasts against per-edge arrays either way."""
        return self._per_item(self.ks, self.edge_scale, 0)

    @cached_property
    def edge_kd(self) -> float | FloatArray:
        """Surface spring damping of each edge, N s/m (as :attr:`edge_ks`)."""
        return self._per_item(self.kd, self.edge_scale, 1)

    @cached_property
    def vertex_ks_shape(self) -> float | FloatArray:
        """Shape-spring stiffness k's of each vertex, N/m: ``ks_shape`` without ``vertex_scale``, else
        (N,) in the model dtype."""
        return self._per_item(self.ks_shape, self.vertex_scale, 0)

    @cached_property
    def vertex_kd_shape(self) -> float | FloatArray:
        """Shape-spring damping k'd of each vertex, N s/m (as :attr:`vertex_ks_shape`)."""
        return self._per_item(self.kd_shape, self.vertex_scale, 1)

    @cached_property
    def vertex_gamma(self) -> float | FloatArray:
        """Node damping gamma of each vertex, N s/m (as :attr:`vertex_ks_shape`)."""
        return self._per_item(self.gamma, self.vertex_scale, 2)

    @property
    def per_item(self) -> bool:
        """True when some constant varies over edges or vertices (``edge_scale`` or ``vertex_scale``)."""
        return self.edge_scale is not None or self.vertex_scale is not None

    @cached_property
    def anchor_weights(self) -> FloatArray:
        """Weights w_i of the shape-matching fit, (N,), float64: the ks_shape factors (1 without
        ``vertex_scale``), so the fit weighs each vertex as its shape spring does (what makes the
        shape-matched force conservative; :func:`cavity_env.physics.forces.anchor_positions`)."""
        w = np.ones(self.n_vertices) if self.vertex_scale is None else self.vertex_scale[:, 0].copy()
        w.setflags(write=False)
        return w

    @cached_property
    def rest_centroid(self) -> FloatArray:
        """Weighted centroid c0 of the rest shape (weights :attr:`anchor_weights`), (3,), float64, m."""
        w = self.anchor_weights
        c = (w @ self.rest_positions.astype(np.float64)) / w.sum()
        c.setflags(write=False)
        return c

    @cached_property
    def rest_offsets(self) -> FloatArray:
        """Rest positions about :attr:`rest_centroid`, ``x0 - c0``, (N, 3), float64, m."""
        p = self.rest_positions.astype(np.float64) - self.rest_centroid
        p.setflags(write=False)
        return p

    @cached_property
    def inv_mass(self) -> FloatArray:
        """1 / m_i, and 0 at pinned vertices so they never accelerate, (N,), 1/kg."""
        inv = np.where(self.pinned, 0.0, 1.0 / self.mass.astype(np.float64)).astype(self.float_dtype)
        inv.setflags(write=False)
        return inv

    @cached_property
    def rest_volume(self) -> float:
        """Enclosed volume of the rest shape, m^3 (the arithmetic of ``enclosed_volume``: exact at rest)."""
        return float(signed_volume(self.rest_positions[None].astype(np.float64), self.faces)[0])

    @property
    def target_volume(self) -> float:
        """Target volume V_t of the volume term, m^3."""
        return self.rest_volume * self.target_volume_ratio

    @cached_property
    def bounding_radius(self) -> float:
        """Largest distance of a rest vertex from the rest centroid, m (the unit of shape error)."""
        p = self.rest_positions.astype(np.float64)
        return float(np.max(np.linalg.norm(p - p.mean(axis=0), axis=1)))

    @cached_property
    def edge_incidence(self) -> sp.csr_matrix:
        """Sparse (N, E) matrix with +1 at (i, e) and -1 at (j, e): scatters edge forces to nodes."""
        e = self.n_edges
        rows = np.concatenate([self.edges[:, 0], self.edges[:, 1]])
        cols = np.concatenate([np.arange(e), np.arange(e)])
        vals = np.concatenate([np.ones(e), -np.ones(e)]).astype(self.float_dtype)
        return sp.csr_matrix((vals, (rows, cols)), shape=(self.n_vertices, e))

    @cached_property
    def hinges(self) -> IntArray:
        """The interior edges as hinges ``(i, j, k, l)``, (H, 4), int64: the edge ``i -> j`` as its first
        face ``(i, j, k)`` runs it, ``l`` the opposite vertex of the other face (which runs ``j -> i``).
        An edge without two such faces (a boundary, or faces of opposite orientation) has no hinge."""
        directed: dict[tuple[int, int], int] = {}
        for a, b, c in self.faces.tolist():
            directed[(a, b)], directed[(b, c)], directed[(c, a)] = c, a, b
        rows = [(i, j, k, directed[(j, i)]) for (i, j), k in directed.items() if i < j and (j, i) in directed]
        out = np.array(rows, dtype=np.int64).reshape(-1, 4)
        out.setflags(write=False)
        return out

    @cached_property
    def hinge_rest(self) -> tuple[FloatArray, FloatArray]:
        """Rest dihedral angle (rad) and weight ``3 |e|^2 / A_e`` of each hinge, (H,) each, float64
        (``A_e`` the rest area of its two triangles; 0 where they are degenerate): a hinge's stiffness
        is ``bending_rigidity`` times its weight, N m."""
        x = self.rest_positions[None].astype(np.float64)
        h = self.hinges
        angle, _ = dihedral_angles(x, h)
        xi, xj, xk, xl = (x[0, h[:, c]] for c in range(4))
        e = xj - xi
        area_a = np.linalg.norm(np.cross(e, xk - xi), axis=1)
        area = 0.5 * (area_a + np.linalg.norm(np.cross(xi - xj, xl - xj), axis=1))
        with np.errstate(divide="ignore", invalid="ignore"):
            weight = np.where(area > 0.0, 3.0 * np.einsum("hk,hk->h", e, e) / area, 0.0)
        angle = angle[0]
        angle.setflags(write=False)
        weight.setflags(write=False)
        return angle, weight

    @cached_property
    def hinge_incidence(self) -> sp.csr_matrix:
        """Sparse (N, 4H) 0/1 matrix: scatters per-hinge-corner vectors (i, j, k, l blocks) to vertices."""
        h = self.hinges.shape[0]
        rows = self.hinges.T.reshape(-1)
        vals = np.ones(4 * h, dtype=self.float_dtype)
        return sp.csr_matrix((vals, (rows, np.arange(4 * h))), shape=(self.n_vertices, 4 * h))

    @cached_property
    def corner_incidence(self) -> sp.csr_matrix:
        """Sparse (N, 3F) 0/1 matrix: scatters per-face-corner vectors to their vertices."""
        f = self.faces.shape[0]
        rows = self.faces.reshape(-1)
        cols = np.arange(3 * f)
        vals = np.ones(3 * f, dtype=self.float_dtype)
        return sp.csr_matrix((vals, (rows, cols)), shape=(self.n_vertices, 3 * f))

    @property
    def start(self) -> FloatArray:
        """The positions every state starts from, (N, 3): ``start_positions``, else the rest positions."""
        return self.rest_positions if self.start_positions is None else self.start_positions

    def state(self, batch_size: int = 1) -> State:
        """The start state for ``batch_size`` environments (:attr:`start`, zero velocity)."""
        if batch_size < 1:
            raise ValueError(f"batch_size: {batch_size} must be >= 1")
        x = np.broadcast_to(self.start, (batch_size, *self.rest_positions.shape)).copy()
        return State(x=x, v=np.zeros_like(x))


@dataclass
class State:
    """Mutable batched simulation state."""

    x: FloatArray
    """Node positions, (B, N, 3), m."""
    v: FloatArray
    """Node velocities, (B, N, 3), m/s."""

    @property
    def batch_size(self) -> int:
        """Number of environments B."""
        return int(self.x.shape[0])

    def copy(self) -> State:
        """A deep copy."""
        return State(x=self.x.copy(), v=self.v.copy())

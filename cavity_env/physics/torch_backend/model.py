"""The model as torch tensors: :class:`TorchModel`, on one device and dtype, with tensor parameters.

A :class:`~cavity_env.physics.model.Model` is frozen NumPy; the torch backend reads the same fields as
tensors. The material constants (``ks``, ``kd``, ``ks_shape``, ``kd_shape``, ``gamma``,
``bulk_modulus_pa``) are tensors too, so :meth:`TorchModel.replace` can put in ones that require
gradients (material identification differentiates through them). Each is 0-d, or per edge ``(E,)``
(``ks``, ``kd``) or per vertex ``(N,)`` (``ks_shape``, ``kd_shape``, ``gamma``). The topology, the term
switches, the pinned set and the contact geometry stay fixed: they are the model's structure.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch

from cavity_env.physics.contact import ContactTopology, Planes, Tools
from cavity_env.physics.model import Model
from cavity_env.physics.torch_backend.geometry import hinge_frame

Tensor = torch.Tensor

PARAMETERS = ("ks", "kd", "ks_shape", "kd_shape", "gamma", "bulk_modulus_pa", "bending_rigidity")
"""The material constants a :class:`TorchModel` holds as (differentiable) tensors."""

_DTYPES = {"float64": torch.float64, "float32": torch.float32}


def torch_dtype(dtype: str | torch.dtype) -> torch.dtype:
    """``"float64"`` / ``"float32"`` (or a torch float dtype) as a torch dtype; others are refused."""
    if isinstance(dtype, torch.dtype):
        if dtype not in _DTYPES.values():
            raise ValueError(f"dtype: {dtype} is not one of torch.float64, torch.float32")
        return dtype
    if dtype not in _DTYPES:
        raise ValueError(f"dtype: {dtype!r} is not one of {sorted(_DTYPES)}")
    return _DTYPES[dtype]


def resolve_device(device: str | torch.device | None) -> torch.device:
    """``device`` as a torch device (None: the CPU); a CUDA device that is not there is refused."""
    dev = torch.device("cpu" if device is None else device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device: {str(dev)!r} requested but torch finds no CUDA device")
    return dev


@dataclass(frozen=True, eq=False)
class TorchContact:
    """The contact geometry as tensors (float64, like all contact arithmetic) and padded index tables."""

    faces: Tensor
    """(F, 3) int64."""
    slot_lo: Tensor
    """(F, 3) int64: lower vertex of each face slot's edge."""
    slot_hi: Tensor
    """(F, 3) int64: its higher vertex."""
    face_edges: Tensor
    """(F, 3) int64: edge of each face slot."""
    edges: Tensor
    """(E, 2) int64, i < j."""
    edge_face_a: Tensor
    """(E,) first face of each edge."""
    edge_slot_a: Tensor
    """(E,) the edge's slot in that face."""
    edge_face_b: Tensor
    """(E,) second face (0 where there is none; see ``has_b``)."""
    edge_slot_b: Tensor
    """(E,) the edge's slot in the second face (0 where none)."""
    has_b: Tensor
    """(E,) bool: the edge has a second face."""
    nbr: Tensor
    """(N, D) neighbours of each vertex, padded with the vertex itself."""
    nbr_edge: Tensor
    """(N, D) the edges to them, padded with 0 (masked by ``nbr_valid``)."""
    nbr_valid: Tensor
    """(N, D) bool."""
    vface: Tensor
    """(N, D') faces of each vertex, padded with 0 (masked by ``vface_valid``)."""
    vface_valid: Tensor
    """(N, D') bool."""
    tools: Tools | None
    """The tools' static description (radius, length, axis, law), or None."""
    radius: Tensor | None
    """(T,) float64, m."""
    length: Tensor | None
    """(T,) float64, m."""
    axis: Tensor | None
    """(T, 3) float64 unit axes."""
    planes: Planes | None
    """The planes, or None."""
    plane_point: Tensor | None
    """(P, 3) float64, m."""
    plane_normal: Tensor | None
    """(P, 3) float64 unit normals."""


def _padded(ptr: np.ndarray, values: np.ndarray, fill: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A CSR list as a padded (N, D) table and its validity mask; pads take ``fill[row]``."""
    counts = np.diff(ptr)
    width = int(counts.max())
    col = np.arange(width)
    valid = col[None, :] < counts[:, None]
    index = np.minimum(ptr[:-1, None] + col[None, :], max(len(values) - 1, 0))
    table = np.where(valid, values[index], fill[:, None])
    return table, valid


def contact_tensors(
    topo: ContactTopology, tools: Tools | None, planes: Planes | None, device: torch.device
) -> TorchContact:
    """The tensors of :class:`TorchContact` for a surface's topology, its tools and its planes."""

    def ints(a: np.ndarray) -> Tensor:
        return torch.tensor(np.asarray(a, np.int64), device=device)

    def floats(a: np.ndarray) -> Tensor:
        return torch.tensor(np.asarray(a, np.float64), device=device)

    n = topo.n_vertices
    own = np.arange(n)
    nbr, nbr_valid = _padded(topo.vertex_edges_ptr, topo.vertex_nbrs, own)
    nbr_edge, _ = _padded(topo.vertex_edges_ptr, topo.vertex_edges, np.zeros(n, np.int64))
    vface, vface_valid = _padded(topo.vertex_faces_ptr, topo.vertex_faces, np.zeros(n, np.int64))
    has_b = topo.edge_faces[:, 1] >= 0
    return TorchContact(
        faces=ints(topo.faces),
        slot_lo=ints(topo.slot_lo),
        slot_hi=ints(topo.slot_hi),
        face_edges=ints(topo.face_edges),
        edges=ints(topo.edges),
        edge_face_a=ints(topo.edge_faces[:, 0]),
        edge_slot_a=ints(topo.edge_slots[:, 0]),
        edge_face_b=ints(np.where(has_b, topo.edge_faces[:, 1], 0)),
        edge_slot_b=ints(np.where(has_b, topo.edge_slots[:, 1], 0)),
        has_b=torch.as_tensor(has_b, device=device),
        nbr=ints(nbr),
        nbr_edge=ints(nbr_edge),
        nbr_valid=torch.as_tensor(nbr_valid, device=device),
        vface=ints(vface),
        vface_valid=torch.as_tensor(vface_valid, device=device),
        tools=tools,
        radius=None if tools is None else floats(tools.radius_m),
        length=None if tools is None else floats(tools.length_m),
        axis=None if tools is None else floats(tools.axis),
        planes=planes,
        plane_point=None if planes is None else floats(planes.point_m),
        plane_normal=None if planes is None else floats(planes.normal),
    )


@dataclass(frozen=True, eq=False)
class TorchModel:
    """A :class:`~cavity_env.physics.model.Model` as tensors on ``device`` in ``dtype``.

    Build it with :meth:`from_model`; swap material constants with :meth:`replace` (e.g. a ``ks``
    tensor that requires grad). Array fields as in the NumPy model: lengths m, masses kg.
    """

    model: Model
    """The NumPy model it was built from (structure, term switches, contact geometry)."""
    device: torch.device
    dtype: torch.dtype
    rest_positions: Tensor
    """Virtual-node anchors of eq. 3, (N, 3), m."""
    edges: Tensor
    """(E, 2) int64."""
    rest_length: Tensor
    """(E,), m."""
    faces: Tensor
    """(F, 3) int64."""
    edge_i: Tensor
    """(E,) int64, contiguous: the first vertex of each edge."""
    edge_j: Tensor
    """(E,) int64, contiguous: the second vertex."""
    corners: tuple[Tensor, Tensor, Tensor]
    """The faces' first, second and third vertices, (F,) int64 each, contiguous."""
    mass: Tensor
    """(N,), kg."""
    inv_mass: Tensor
    """(N,), 1/kg, 0 at pinned vertices."""
    gravity: Tensor
    """(3,), m/s^2."""
    ks: Tensor
    kd: Tensor
    ks_shape: Tensor
    kd_shape: Tensor
    gamma: Tensor
    bulk_modulus_pa: Tensor
    target_volume: float
    """V_t of the volume term, m^3 (from the rest shape; fixed)."""
    shape_eps: float
    """Below ``|dx|`` of this many m the eq. 3 damping is 0 (SHAPE_DAMPING_EPS x bounding radius)."""
    contact: TorchContact | None
    """Contact geometry, or None for a model without tools or planes."""
    shape_damping: bool
    """Whether the eq. 3 damping is evaluated (the model's ``kd_shape > 0``, or a replaced ``kd_shape``)."""
    bending_rigidity: Tensor
    """D of the bending term, N m (0-d)."""
    hinges: tuple[Tensor, Tensor, Tensor, Tensor] | None
    """The hinges' ``i, j, k, l`` columns (``Model.hinges``), (H,) int64 each; None without bending."""
    hinge_rest: tuple[Tensor, Tensor] | None
    """Rest dihedral angles (rad) and weights of the hinges (``Model.hinge_rest``), (H,) each."""

    @classmethod
    def from_model(
        cls, model: Model, device: str | torch.device | None = None, dtype: str | torch.dtype | None = None
    ) -> TorchModel:
        """``model`` on ``device`` (default CPU) in ``dtype`` (default the model's own).

        The backend has the paper's model: world anchors and one constant per term. A model with
        shape-matched anchors or per-edge/per-vertex factors (``[material] anchor``, ``constants =
        "per_unit"``, ``[material.regions]``) is refused, never run with those features dropped.
        """
        from cavity_env.physics.forces import SHAPE_DAMPING_EPS

        unsupported = [
            name
            for name, on in (
                ("anchor = 'shape_matched'", model.anchor != "world"),
                ("per-edge constants (per_unit or regions)", model.edge_scale is not None),
                ("per-vertex constants (per_unit or regions)", model.vertex_scale is not None),
            )
            if on
        ]
        if unsupported:
            raise ValueError(
                f"backend 'torch': the model has {', '.join(unsupported)}, which the torch backend does not"
                " implement yet; use backend 'numba' or 'numpy' for this scene"
            )

        dev = resolve_device(device)
        tdt = torch_dtype(model.dtype if dtype is None else dtype)
        np_dt = np.float64 if tdt == torch.float64 else np.float32
        if np_dt != model.float_dtype:
            model = model.replace(dtype="float64" if np_dt is np.float64 else "float32")

        def floats(a: Any) -> Tensor:
            return torch.tensor(np.asarray(a, np_dt), device=dev)

        contact = None
        if model.has_contact:
            topo = model.contact_topology
            contact = contact_tensors(topo, model.tools, model.planes, dev)
        out = cls(
            model=model,
            device=dev,
            dtype=tdt,
            rest_positions=floats(model.rest_positions),
            edges=torch.tensor(model.edges, device=dev),
            rest_length=floats(model.rest_length),
            faces=torch.tensor(model.faces, device=dev),
            edge_i=torch.tensor(model.edges[:, 0], device=dev),
            edge_j=torch.tensor(model.edges[:, 1], device=dev),
            corners=(
                torch.tensor(model.faces[:, 0], device=dev),
                torch.tensor(model.faces[:, 1], device=dev),
                torch.tensor(model.faces[:, 2], device=dev),
            ),
            mass=floats(model.mass),
            inv_mass=floats(model.inv_mass),
            gravity=floats(model.gravity),
            **{name: floats(getattr(model, name)) for name in PARAMETERS},
            target_volume=model.target_volume,
            shape_eps=SHAPE_DAMPING_EPS * model.bounding_radius,
            contact=contact,
            shape_damping=model.kd_shape > 0.0,
            hinges=tuple(torch.tensor(np.ascontiguousarray(c), device=dev) for c in model.hinges.T)  # type: ignore[arg-type]
            if model.terms.bending
            else None,
            hinge_rest=tuple(floats(a) for a in model.hinge_rest) if model.terms.bending else None,  # type: ignore[arg-type]
        )
        if out.hinges is not None and out.hinge_rest is not None:
            rest_angle = hinge_frame(out.hinges, out.rest_positions[None])[0][0]
            out = replace(out, hinge_rest=(rest_angle, out.hinge_rest[1]))
        return out

    def replace(self, **params: Any) -> TorchModel:
        """A copy with material constants replaced by tensors (or numbers) of :data:`PARAMETERS`."""
        unknown = sorted(set(params) - set(PARAMETERS))
        if unknown:
            raise ValueError(
                f"TorchModel.replace: unknown parameter(s) {unknown}; allowed: {list(PARAMETERS)}"
            )
        sizes = {"ks": self.n_edges, "kd": self.n_edges}
        changes: dict[str, Any] = {}
        for name, value in params.items():
            t = torch.as_tensor(value, dtype=self.dtype, device=self.device)
            scalar = name in ("bulk_modulus_pa", "bending_rigidity")
            allowed = ((),) if scalar else ((), (sizes.get(name, self.n_vertices),))
            if tuple(t.shape) not in allowed:
                raise ValueError(f"TorchModel.{name}: shape {tuple(t.shape)} is not one of {list(allowed)}")
            changes[name] = t
        damping = self.shape_damping or "kd_shape" in changes
        return replace(self, **changes, shape_damping=damping)

    @property
    def n_vertices(self) -> int:
        """Number of vertices N."""
        return int(self.rest_positions.shape[0])

    @property
    def n_edges(self) -> int:
        """Number of edges E."""
        return int(self.edges.shape[0])

    def state(self, batch_size: int = 1) -> tuple[Tensor, Tensor]:
        """The rest state ``(x, v)`` for ``batch_size`` environments, (B, N, 3) each."""
        x = self.rest_positions.expand(batch_size, -1, -1).clone()
        return x, torch.zeros_like(x)

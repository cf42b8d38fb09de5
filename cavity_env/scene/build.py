"""Turn a validated :class:`~cavity_env.scene.spec.Scene` into a mesh and a physics :class:`Model`.

Here the scene meets the mesh and physics layers: the mesh is built or loaded, vertices pinned,
masses lumped, the material's constants distributed over edges and vertices (per unit of surface,
and by region), and the step checked against the integrator's stable-step estimate.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import cast

import numpy as np

from cavity_env.mesh import (
    MeshError,
    SurfaceMesh,
    build_topology,
    cap_vertices,
    load_mesh,
    primitive,
    unit_vector,
    vertices_within,
)
from cavity_env.mesh.surface import face_areas
from cavity_env.physics.contact import ContactLaw, Planes, Tools
from cavity_env.physics.model import FloatArray, IntArray, Model
from cavity_env.physics.presets import resolve_preset
from cavity_env.physics.simulator import Simulator
from cavity_env.physics.stable_step import (
    DEFORMED_MARGIN,
    TopMode,
    accepted_dt,
    max_tool_speed,
    stable_dt,
    top_mode,
)
from cavity_env.scene.errors import SceneError
from cavity_env.scene.load import check_step_counts
from cavity_env.scene.spec import NAME_PATTERN, IntegratorName, MaterialRegionSpec, Scene
from cavity_env.scene.strict import from_dict


@dataclass(frozen=True, eq=False)
class BuiltScene:
    """A scene with its mesh, physics model and stability figures."""

    scene: Scene
    """The scene as built: with a ``[simulation] preset``, its integrator, options and step resolved."""
    mesh: SurfaceMesh
    model: Model
    top_mode: TopMode
    """The model's highest mode at rest."""
    stable_dt_s: float
    """Stable-step estimate of the scene's integrator, s (inf if unbounded)."""

    def simulator(self, model: Model | None = None, substeps: int | None = None) -> Simulator:
        """The scene's ``[simulation]`` settings bound to ``model`` (default: the scene's own).

        ``substeps`` replaces the control period's count (goal settling runs a longer advance).
        """
        sim = self.scene.simulation
        return Simulator(
            self.model if model is None else model,
            dt_s=sim.dt_s,
            substeps=sim.substeps if substeps is None else substeps,
            integrator=sim.integrator,
            backend=sim.backend,
            options=sim.options,
        )


def build_mesh(scene: Scene) -> SurfaceMesh:
    """The scene's closed surface mesh (primitive or file), validated by the mesh layer."""
    spec = scene.mesh
    if spec.file:
        path = Path(spec.file)
        if not path.is_absolute():
            path = Path(scene.source).parent / path
        try:
            return load_mesh(path, fix_orientation=spec.fix_orientation, scale=spec.scale)
        except FileNotFoundError as err:
            raise SceneError(f"{scene.source}: [mesh] file = {spec.file!r}: no such file ({path})") from err
    try:
        return primitive(spec.primitive, **spec.params)
    except MeshError:
        raise
    except (ValueError, TypeError) as err:
        raise SceneError(f"{scene.source}: [mesh.params] {err}") from err


def pinned_vertices(scene: Scene, mesh: SurfaceMesh) -> IntArray:
    """Indices of the vertices the scene's support pins."""
    sup = scene.support
    if sup.pin == "none":
        return np.zeros(0, dtype=np.int64)
    if sup.pin == "indices":
        idx = np.asarray(sup.indices, dtype=np.int64)
        if idx.max() >= mesh.n_vertices:
            raise SceneError(
                f"{scene.source}: [support] indices: {int(idx.max())} is out of range for a mesh of"
                f" {mesh.n_vertices} vertices (allowed 0..{mesh.n_vertices - 1})"
            )
        return np.unique(idx)
    caps = [cap_vertices(mesh, sup.direction, sup.fraction)]
    if sup.pin == "both_ends":
        caps.append(cap_vertices(mesh, tuple(-c for c in sup.direction), sup.fraction))
    return np.unique(np.concatenate(caps))


def vertex_areas(mesh: SurfaceMesh) -> FloatArray:
    """Each vertex's share of the surface, one third of each triangle it belongs to, (N,), m^2 (the
    areas the masses are lumped by)."""
    third = face_areas(mesh.vertices, mesh.faces) / 3.0
    lumped = np.bincount(mesh.faces.ravel(), weights=np.repeat(third, 3), minlength=mesh.n_vertices)
    return np.asarray(lumped, dtype=np.float64)


def edge_membrane_weights(mesh: SurfaceMesh, edges: IntArray, rest_length: FloatArray) -> FloatArray:
    """``sum(A_T) / L_e^2`` over the (two) triangles of each edge, (E,), dimensionless.

    Why this weight: a triangulated membrane whose edge springs are ``E t sum(A_T) / L^2`` has, for
    equilateral triangles, the in-plane response of a sheet of Young's modulus E and thickness t
    (Poisson ratio 1/3; Van Gelder 1998), the spring constant ``(sqrt(3) / 2) E t`` whatever the edge
    length: the same sheet on any mesh.
    """
    areas = face_areas(mesh.vertices, mesh.faces)
    f = mesh.faces
    lo = np.minimum(f, np.roll(f, -1, axis=1)).ravel()
    hi = np.maximum(f, np.roll(f, -1, axis=1)).ravel()
    n = np.int64(mesh.n_vertices)
    key = lo * n + hi
    ekey = np.minimum(edges[:, 0], edges[:, 1]) * n + np.maximum(edges[:, 0], edges[:, 1])
    order = np.argsort(ekey)
    slot = order[np.searchsorted(ekey[order], key)]
    total = np.bincount(slot, weights=np.repeat(areas, 3), minlength=len(edges))
    out: FloatArray = total / rest_length**2
    return out


def material_regions(scene: Scene) -> dict[str, MaterialRegionSpec]:
    """The scene's ``[material.regions.NAME]`` tables, validated like every other table."""
    out = {}
    for name, table in scene.material.regions.items():
        where = f"material.regions.{name}"
        if re.fullmatch(NAME_PATTERN, name) is None:
            raise SceneError(
                f"{scene.source}: [{where}]: region name {name!r} not allowed; allowed: text matching"
                f" {NAME_PATTERN}",
                [where],
            )
        if not isinstance(table, dict):
            raise SceneError(f"{scene.source}: [{where}] must be a table, got {table!r}", [where])
        out[name] = from_dict(MaterialRegionSpec, table, source=scene.source, table=where, error=SceneError)
    return out


def region_vertices(scene: Scene, name: str, region: MaterialRegionSpec, mesh: SurfaceMesh) -> IntArray:
    """Indices of the rest vertices in one region (refused when it selects none)."""
    where = f"{scene.source}: [material.regions.{name}]"
    rest = mesh.vertices
    if region.select == "ball":
        idx = vertices_within(rest, region.center_m, region.radius_m)
    elif region.select == "cone":
        try:
            axis = unit_vector(region.direction)
        except ValueError as err:
            raise SceneError(f"{where} direction: {err}", [f"material.regions.{name}.direction"]) from err
        d = rest - rest.mean(axis=0)
        norm = np.linalg.norm(d, axis=1)
        cos = np.divide(d @ axis, norm, out=np.ones_like(norm), where=norm > 0.0)
        idx = np.flatnonzero(cos >= np.cos(np.radians(region.angle_deg)))
    else:
        idx = np.unique(np.asarray(region.indices, dtype=np.int64))
        if idx.size and idx.max() >= mesh.n_vertices:
            raise SceneError(
                f"{where} indices: {int(idx.max())} is out of range for a mesh of {mesh.n_vertices} vertices"
                f" (allowed 0..{mesh.n_vertices - 1})",
                [f"material.regions.{name}.indices"],
            )
    if idx.size == 0:
        raise SceneError(
            f"{where}: select = {region.select!r} selects no vertex of the mesh; widen it",
            [f"material.regions.{name}"],
        )
    return np.asarray(idx, dtype=np.int64)


def material_factors(scene: Scene, mesh: SurfaceMesh) -> tuple[FloatArray, FloatArray]:
    """Per-vertex factors of the regions on (ks, kd, ks_shape, kd_shape, gamma), (N, 5); and the edges'
    (ks, kd) factors, (E, 2), the mean of their two ends'."""
    factors = np.ones((mesh.n_vertices, 5))
    for name, region in material_regions(scene).items():
        idx = region_vertices(scene, name, region, mesh)
        scale = (region.ks_scale, region.kd_scale, region.ks_shape_scale, region.kd_shape_scale)
        factors[idx] *= np.array([*scale, region.gamma_scale])
    edges = mesh.edges
    return factors, 0.5 * (factors[edges[:, 0], :2] + factors[edges[:, 1], :2])


SPRING_NETWORK_POISSON = 1.0 / 3.0
"""Poisson ratio of a triangulated network of equal springs (the in-plane response of the membrane)."""


def bending_rigidity(scene: Scene) -> float:
    """The wall's bending rigidity D, N m: ``[material] bending_rigidity_n_m``, or where that is 0 the
    plate value ``E t^3 / (12 (1 - nu^2))`` of the membrane's modulus and thickness."""
    mat = scene.material
    if mat.bending_rigidity_n_m > 0.0:
        return mat.bending_rigidity_n_m
    nu = SPRING_NETWORK_POISSON
    return mat.membrane_modulus_pa * mat.thickness_m**3 / (12.0 * (1.0 - nu * nu))


def material_constants(scene: Scene, mesh: SurfaceMesh) -> dict[str, object]:
    """The Model's material keywords: the scalars of eq. 1-3 and, where they vary over the mesh, the
    per-edge and per-vertex factors on them (``Model.edge_scale``, ``Model.vertex_scale``).

    ``constants = "raw"`` without regions: the scalars alone, the paper's model exactly. ``per_unit``:
    each scalar is the constant of an item of mean size, and the factors carry each item's size
    (edges: :func:`edge_membrane_weights` or ``mean L / L_e``; vertices: area over mean area).
    """
    mat = scene.material
    out: dict[str, object] = {
        "bulk_modulus_pa": mat.bulk_modulus_pa,
        "target_volume_ratio": mat.target_volume_ratio,
        "anchor": mat.anchor,
        "bending_rigidity": bending_rigidity(scene),
    }
    edge_scale = vertex_scale = None
    if mat.constants == "raw":
        out.update(ks=mat.ks, kd=mat.kd, ks_shape=mat.ks_shape, kd_shape=mat.kd_shape, gamma=mat.gamma)
    else:
        edges = mesh.edges
        rest_length = np.linalg.norm(mesh.vertices[edges[:, 1]] - mesh.vertices[edges[:, 0]], axis=1)
        if mat.edge_law == "membrane":
            weight = edge_membrane_weights(mesh, edges, rest_length)
            ks, kd = mat.membrane_modulus_pa * mat.thickness_m, mat.membrane_viscosity_pa_s * mat.thickness_m
        else:
            weight = 1.0 / rest_length
            ks, kd = mat.ks_length_n, mat.kd_length_n_s
        mean_weight = float(weight.mean())
        area = vertex_areas(mesh)
        mean_area = float(area.mean())
        out.update(
            ks=ks * mean_weight,
            kd=kd * mean_weight,
            ks_shape=mat.ks_shape_per_area * mean_area,
            kd_shape=mat.kd_shape_per_area * mean_area,
            gamma=mat.gamma_per_area * mean_area,
        )
        edge_scale = np.repeat((weight / mean_weight)[:, None], 2, axis=1)
        vertex_scale = np.repeat((area / mean_area)[:, None], 3, axis=1)
    if mat.regions:
        factors, edge_factors = material_factors(scene, mesh)
        edge_scale = edge_factors if edge_scale is None else edge_scale * edge_factors
        vertex_scale = factors[:, 2:] if vertex_scale is None else vertex_scale * factors[:, 2:]
    out.update(edge_scale=edge_scale, vertex_scale=vertex_scale)
    return out


def contact_law(scene: Scene) -> ContactLaw:
    """The scene's ``[contact]`` law."""
    c = scene.contact
    return ContactLaw(
        stiffness=c.stiffness,
        exponent=c.exponent,
        damping=c.damping,
        friction=c.friction,
        slip_velocity=c.slip_velocity_m_s,
    )


def scene_tools(scene: Scene) -> Tools | None:
    """The scene's ``[tools]`` as physics :class:`~cavity_env.physics.contact.Tools`, or None."""
    spec = scene.tools
    if spec is None:
        return None
    count = spec.count
    length = spec.length_m if spec.shape == "capsule" else 0.0
    return Tools(
        radius_m=np.full(count, spec.radius_m),
        length_m=np.full(count, length),
        axis=np.tile(np.asarray(spec.axis, np.float64), (count, 1)),
        law=contact_law(scene),
    )


def scene_planes(scene: Scene, mesh: SurfaceMesh) -> Planes | None:
    """The scene's ``[planes]``: the support plane(s) under the pinned cap(s), then the listed ones."""
    spec = scene.planes
    points: list[np.ndarray] = []
    normals: list[np.ndarray] = []
    if spec.support:
        rest = np.asarray(mesh.vertices, np.float64)
        ends = [np.asarray(scene.support.direction, np.float64)]
        if scene.support.pin == "both_ends":
            ends.append(-ends[0])
        for d in ends:
            points.append(rest[int(np.argmax(rest @ d))])
            normals.append(-d)
    points += [np.asarray(p, np.float64) for p in spec.points_m]
    normals += [np.asarray(n, np.float64) for n in spec.normals]
    if not points:
        return None
    return Planes(point_m=np.stack(points), normal=np.stack(normals), law=contact_law(scene))


def build_model(scene: Scene, mesh: SurfaceMesh | None = None) -> Model:
    """The physics model of the scene (no stability check)."""
    mesh = build_mesh(scene) if mesh is None else mesh
    pinned = pinned_vertices(scene, mesh)
    try:
        topology = build_topology(mesh, scene.material.total_mass_kg, pinned=pinned)
    except ValueError as err:
        raise SceneError(f"{scene.source}: [support] {err}") from err
    try:
        return Model.from_topology(
            topology,
            **material_constants(scene, mesh),
            gravity=scene.simulation.gravity_m_s2,
            terms=scene.terms,
            dtype=scene.simulation.dtype,
            tools=scene_tools(scene),
            planes=scene_planes(scene, mesh),
        )
    except ValueError as err:  # e.g. regions that zero every shape spring
        raise SceneError(f"{scene.source}: [material] {err}", ["material"]) from err


MAX_SUBSTEPS = 100_000
"""Most physics steps per control period a preset may resolve to (the schema's bound on substeps)."""


def apply_preset(scene: Scene, model: Model, mode: TopMode) -> Scene:
    """The scene with its ``[simulation] preset`` resolved for ``model`` (unchanged when "none").

    The preset replaces integrator, options, dt_s and substeps; the control period dt_s x substeps
    of the file is kept (see :func:`cavity_env.physics.presets.resolve_preset`).
    """
    sim = scene.simulation
    if sim.preset == "none":
        return scene
    try:
        step = resolve_preset(sim.preset, model, sim.control_dt_s, mode)
    except ValueError as err:
        raise SceneError(f"{scene.source}: [simulation] preset = {sim.preset!r}: {err}") from err
    if step.substeps > MAX_SUBSTEPS:
        raise SceneError(
            f"{scene.source}: [simulation] preset = {sim.preset!r}: needs {step.substeps} steps of"
            f" {step.dt_s:.3g} s per control period of {sim.control_dt_s:g} s (allowed <= {MAX_SUBSTEPS});"
            " shorten the control period (dt_s x substeps) or soften the material"
        )
    integrator = cast(IntegratorName, step.integrator)  # every preset names a registered integrator
    resolved = replace(
        sim, integrator=integrator, options=dict(step.options), dt_s=step.dt_s, substeps=step.substeps
    )
    return replace(scene, simulation=resolved)


def build_scene(scene: Scene) -> BuiltScene:
    """Build the scene, resolve its preset, and refuse a step beyond the accepted share of the
    stable-step estimate (:func:`~cavity_env.physics.stable_step.accepted_dt`) unless overridden."""
    mesh = build_mesh(scene)
    model = build_model(scene, mesh)
    depth = scene.contact.max_penetration_m
    mode = top_mode(model, depth if depth > 0.0 else None)
    scene = apply_preset(scene, model, mode)
    check_step_counts(scene)  # again: a preset may have shortened the step
    sim = scene.simulation
    limit = stable_dt(model, sim.integrator, mode)
    accepted = accepted_dt(model, sim.integrator, mode, depth if depth > 0.0 else None)
    if sim.dt_s > accepted and not sim.allow_unstable_dt:
        shown = "0 (unstable at every step)" if limit == 0.0 else f"{limit:.3g} s"
        raise SceneError(
            f"{scene.source}: [simulation] dt_s = {sim.dt_s:g}: beyond the stable-step estimate {shown} of"
            f" integrator {sim.integrator!r} for this model (omega_max = {mode.omega:.4g} rad/s, damping"
            f" ratio {mode.damping_ratio:.3g}), less the margin kept for deformed states (elastic modes"
            f" {1 / DEFORMED_MARGIN:.3g}x faster; allowed: dt_s <= {accepted:.3g} s); lower dt_s, pick"
            " another integrator, or set"
            " allow_unstable_dt = true"
        )
    check_tool_speed(scene, model)
    return BuiltScene(scene=scene, mesh=mesh, model=model, top_mode=mode, stable_dt_s=limit)


def check_tool_speed(scene: Scene, model: Model) -> None:
    """Refuse ``[tools] max_speed_m_s`` past the speed at which a tool could tunnel at the scene's step.

    A full action moves a tool by ``max_speed_m_s`` along each axis at once, ``sqrt(3)`` times it in
    all (:func:`~cavity_env.physics.stable_step.max_tool_speed` states the bound).
    """
    if scene.tools is None:
        return
    sim = scene.simulation
    limit = max_tool_speed(model, sim.dt_s)
    top = math.sqrt(3.0) * scene.tools.max_speed_m_s
    if top > limit:
        raise SceneError(
            f"{scene.source}: [tools] max_speed_m_s = {scene.tools.max_speed_m_s:g}: a full action moves"
            f" a tool at {top:.3g} m/s (sqrt(3) x max_speed_m_s), past the no-tunnelling speed"
            f" {limit:.3g} m/s of this contact law and mass at dt_s = {sim.dt_s:g} s; allowed:"
            f" max_speed_m_s <= {limit / math.sqrt(3.0):.3g}, or stiffen [contact] stiffness, or lower dt_s",
            ("tools.max_speed_m_s", "simulation.dt_s", "contact.stiffness"),
        )

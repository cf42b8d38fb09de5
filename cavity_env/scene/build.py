"""Turn a validated :class:`~cavity_env.scene.spec.Scene` into a mesh and a physics :class:`Model`.

Here the scene meets the mesh and physics layers: the mesh is built or loaded, vertices pinned,
masses lumped, and the step checked against the integrator's stable-step estimate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import cast

import numpy as np

from cavity_env.mesh import MeshError, SurfaceMesh, build_topology, cap_vertices, load_mesh, primitive
from cavity_env.physics.contact import ContactLaw, Planes, Tools
from cavity_env.physics.model import IntArray, Model
from cavity_env.physics.presets import resolve_preset
from cavity_env.physics.simulator import Simulator
from cavity_env.physics.stable_step import TopMode, max_tool_speed, stable_dt, top_mode
from cavity_env.scene.errors import SceneError
from cavity_env.scene.load import check_step_counts
from cavity_env.scene.spec import IntegratorName, Scene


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
    mat = scene.material
    return Model.from_topology(
        topology,
        ks=mat.ks,
        kd=mat.kd,
        ks_shape=mat.ks_shape,
        kd_shape=mat.kd_shape,
        gamma=mat.gamma,
        bulk_modulus_pa=mat.bulk_modulus_pa,
        target_volume_ratio=mat.target_volume_ratio,
        gravity=scene.simulation.gravity_m_s2,
        terms=scene.terms,
        dtype=scene.simulation.dtype,
        tools=scene_tools(scene),
        planes=scene_planes(scene, mesh),
    )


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
    """Build the scene, resolve its preset, and refuse a step beyond the stable-step estimate unless
    overridden."""
    mesh = build_mesh(scene)
    model = build_model(scene, mesh)
    depth = scene.contact.max_penetration_m
    mode = top_mode(model, depth if depth > 0.0 else None)
    scene = apply_preset(scene, model, mode)
    check_step_counts(scene)  # again: a preset may have shortened the step
    sim = scene.simulation
    limit = stable_dt(model, sim.integrator, mode)
    if sim.dt_s > limit and not sim.allow_unstable_dt:
        shown = "0 (unstable at every step)" if limit == 0.0 else f"{limit:.3g} s"
        raise SceneError(
            f"{scene.source}: [simulation] dt_s = {sim.dt_s:g}: beyond the stable-step estimate {shown} of"
            f" integrator {sim.integrator!r} for this model (omega_max = {mode.omega:.4g} rad/s, damping"
            f" ratio {mode.damping_ratio:.3g}); lower dt_s, pick another integrator, or set"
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

"""The frozen, typed description of a scene: one dataclass per TOML table.

This is the scene schema: the format of ``scenarios/*.toml``, loaded by the strict loader
(:mod:`cavity_env.scene.strict`). Units: SI throughout (m, kg, s, N, Pa), stated in each key's name or
its ``unit``. Every field's default, unit and allowed range live in its metadata; ``scenarios/README.md``
is generated from them. Derived values (the control period) are properties, never stored twice.
Direction vectors are stored as unit vectors (normalised at load, :func:`cavity_env.mesh.unit_vector`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from cavity_env.physics.model import Terms
from cavity_env.scene.strict import spec

Vec3 = tuple[float, float, float]
IntegratorName = Literal["explicit_euler", "semi_implicit_euler", "rk4", "implicit_euler", "adaptive_rk"]
PresetChoice = Literal["none", "fast", "balanced", "accurate"]
"""``[simulation] preset``: "none" or a name of :data:`cavity_env.physics.presets.PRESETS`."""
NAME_PATTERN = r"[A-Za-z0-9_-]{1,64}"
"""A scene's ``name``: letters, digits, ``_`` and ``-`` (it names output files, never a path)."""
MAX_TIME_S = 1e4
"""Longest simulated duration a scene may ask for (settling, a press-release run), s."""
MAX_SETTLE_STEPS = 1_000_000
"""Most physics steps (``settle_time_s / dt_s``) that settling one goal may take."""
MAX_RUN_STEPS = 100_000_000
"""Most physics steps (``duration_s / dt_s``) of one press-release run."""
MAX_RECORDS = 1_000_000
"""Most samples (``duration_s / record_every_s``) of one press-release time series."""
MAX_WEIGHT = 1e6
"""Largest reward weight: with the bounded terms, every reward stays finite by construction."""


@dataclass(frozen=True)
class MeshSpec:
    """``[mesh]``: the closed surface, a primitive or a file."""

    primitive: Literal["icosphere", "ellipsoid", "capsule", "tube", "stomach"] = spec(
        "icosphere", doc="Built-in shape (ignored when `file` is set)."
    )
    file: str = spec("", doc="OBJ/STL/PLY file, relative to the scene file; empty = use `primitive`.")
    scale: float = spec(1.0, doc="Uniform scale applied to a mesh file.", gt=0.0, le=1e3)
    fix_orientation: bool = spec(False, doc="Flip inward or inconsistent faces of a file mesh.")
    params: dict[str, Any] = field(
        default_factory=dict,
        metadata={"doc": "`[mesh.params]`: the primitive's own parameters (e.g. radius_m)."},
    )


@dataclass(frozen=True)
class MaterialSpec:
    """``[material]``: masses and the constants of eq. 1-3 and of the volume term.

    ``constants = "raw"`` (the default, the paper's): ``ks``, ``kd`` per edge and ``ks_shape``,
    ``kd_shape``, ``gamma`` per vertex, so the organ's response depends on the mesh's resolution.
    ``constants = "per_unit"``: the ``*_per_area`` keys and the membrane (or per-length) keys instead,
    distributed by each edge's and vertex's share of the surface, so a finer mesh models the same organ
    (``benchmarks/material/``); the raw ``ks`` ... ``gamma`` are then unused. The per-unit defaults are
    the default 162-vertex sphere's raw constants (ks = 50 N/m, kd = 0.05 N s/m, ks_shape = 5 N/m,
    gamma = 0.02 N s/m), spread per unit.
    """

    total_mass_kg: float = spec(0.1, doc="Total mass, lumped on vertices by area.", unit="kg", gt=0.0, le=1e4)
    ks: float = spec(50.0, doc="Surface spring stiffness (eq. 2).", unit="N/m", ge=0.0, le=1e9)
    kd: float = spec(0.05, doc="Surface spring damping (eq. 2).", unit="N s/m", ge=0.0, le=1e6)
    ks_shape: float = spec(
        5.0, doc="Shape-preserving spring stiffness k's (eq. 3).", unit="N/m", ge=0.0, le=1e9
    )
    kd_shape: float = spec(
        0.0, doc="Shape-preserving spring damping k'd (eq. 3).", unit="N s/m", ge=0.0, le=1e6
    )
    gamma: float = spec(0.02, doc="Node damping (eq. 1).", unit="N s/m", ge=0.0, le=1e6)
    bulk_modulus_pa: float = spec(0.0, doc="Volume-penalty stiffness K.", unit="Pa", ge=0.0, le=1e9)
    target_volume_ratio: float = spec(
        1.0, doc="Target volume over rest volume (volume term).", gt=0.0, le=10.0
    )
    anchor: Literal["world", "shape_matched"] = spec(
        "world",
        doc="Virtual nodes of eq. 3: world = fixed at the rest positions (the paper); shape_matched = the"
        " rest shape moved by the best-fit rigid motion of the current shape (Mueller et al. 2005), so"
        " moving or turning the whole organ costs nothing.",
    )
    constants: Literal["raw", "per_unit"] = spec(
        "raw",
        doc="raw: ks, kd per edge and ks_shape, kd_shape, gamma per vertex (the paper; depends on the"
        " mesh); per_unit: the membrane/per-length and *_per_area keys, distributed by edge and vertex"
        " area (the same organ on any mesh).",
    )
    edge_law: Literal["membrane", "per_length"] = spec(
        "membrane",
        doc="per_unit edges: membrane = ks_e = E t sum(A_T) / L_e^2 over the edge's two triangles (a"
        " triangulated membrane of modulus E, thickness t; Van Gelder 1998); per_length = ks_e ="
        " ks_length_n / L_e (a rod).",
    )
    membrane_modulus_pa: float = spec(
        57.8e3, doc="per_unit, membrane: Young's modulus E of the wall.", unit="Pa", ge=0.0, le=1e12
    )
    membrane_viscosity_pa_s: float = spec(
        57.8,
        doc="per_unit, membrane: wall viscosity (kd_e = this x t x the membrane weight, as ks_e).",
        unit="Pa s",
        ge=0.0,
        le=1e9,
    )
    thickness_m: float = spec(1e-3, doc="per_unit, membrane: wall thickness t.", unit="m", gt=0.0, le=1.0)
    bending_rigidity_n_m: float = spec(
        0.0,
        doc="[terms] bending: the wall's bending rigidity D (the discrete-shells hinges of any mesh, with"
        " either constants); 0 = the plate value E t^3 / (12 (1 - nu^2)) of membrane_modulus_pa and"
        " thickness_m, nu = 1/3 (the Poisson ratio of a triangulated spring membrane).",
        unit="N m",
        ge=0.0,
        le=1e3,
    )
    ks_length_n: float = spec(
        0.78, doc="per_unit, per_length: edge stiffness times rest length.", unit="N", ge=0.0, le=1e9
    )
    kd_length_n_s: float = spec(
        7.8e-4, doc="per_unit, per_length: edge damping times rest length.", unit="N s", ge=0.0, le=1e6
    )
    ks_shape_per_area: float = spec(
        2.63e4,
        doc="per_unit: shape-spring stiffness per unit area (k's_i = this x vertex area).",
        unit="N/m^3",
        ge=0.0,
        le=1e15,
    )
    kd_shape_per_area: float = spec(
        0.0, doc="per_unit: shape-spring damping per unit area.", unit="N s/m^3", ge=0.0, le=1e12
    )
    gamma_per_area: float = spec(
        105.0,
        doc="per_unit: node damping per unit area (gamma_i = this x vertex area).",
        unit="N s/m^3",
        ge=0.0,
        le=1e12,
    )
    regions: dict[str, Any] = field(
        default_factory=dict,
        metadata={
            "doc": "`[material.regions.NAME]`: regions whose constants are scaled (a stiff inclusion, a"
            " thicker wall); see below."
        },
    )


@dataclass(frozen=True)
class MaterialRegionSpec:
    """``[material.regions.NAME]``: a part of the surface whose constants are multiplied by factors.

    A vertex is in the region by ``select``; each factor multiplies that vertex's shape-spring and
    node-damping constants, and an edge's ``ks``/``kd`` by the mean of its two ends' factors (a
    smooth boundary). Overlapping regions multiply. Works with either ``constants``.
    """

    select: Literal["ball", "cone", "indices"] = spec(
        "ball",
        doc="ball: rest positions within radius_m of center_m; cone: rest positions whose direction from"
        " the rest centroid is within angle_deg of direction; indices: the listed indices.",
    )
    center_m: Vec3 = spec((0.0, 0.0, 0.0), doc="ball: centre.", unit="m")
    radius_m: float = spec(0.01, doc="ball: radius.", unit="m", gt=0.0, le=1e3)
    direction: Vec3 = spec((0.0, 0.0, 1.0), doc="cone: axis from the rest centroid (any non-zero length).")
    angle_deg: float = spec(20.0, doc="cone: half-angle.", unit="deg", gt=0.0, le=180.0)
    indices: tuple[int, ...] = spec((), doc="indices: vertex indices.", ge=0)
    ks_scale: float = spec(1.0, doc="Factor on the surface spring stiffness.", ge=0.0, le=1e6)
    kd_scale: float = spec(1.0, doc="Factor on the surface spring damping.", ge=0.0, le=1e6)
    ks_shape_scale: float = spec(1.0, doc="Factor on the shape-spring stiffness.", ge=0.0, le=1e6)
    kd_shape_scale: float = spec(1.0, doc="Factor on the shape-spring damping.", ge=0.0, le=1e6)
    gamma_scale: float = spec(1.0, doc="Factor on the node damping.", ge=0.0, le=1e6)


@dataclass(frozen=True)
class SupportSpec:
    """``[support]``: pinned vertices that hold the cavity (tissue around an organ)."""

    pin: Literal["none", "cap", "both_ends", "indices"] = spec(
        "none",
        doc="none; cap: the cap facing `direction`; both_ends: the caps at both ends along `direction`;"
        " indices: the listed `indices`.",
    )
    direction: Vec3 = spec(
        (0.0, 0.0, -1.0), doc="Outward direction of the pinned cap (or the tube axis); any non-zero length."
    )
    fraction: float = spec(0.1, doc="Depth of the pinned cap as a fraction of the extent.", gt=0.0, lt=1.0)
    indices: tuple[int, ...] = spec((), doc="Pinned vertex indices when pin = 'indices'.", ge=0)


@dataclass(frozen=True)
class SimulationSpec:
    """``[simulation]``: integrator, steps and precision.

    With ``preset`` set, :func:`~cavity_env.scene.build.build_scene` replaces ``integrator``,
    ``options``, ``dt_s`` and ``substeps`` by the preset's: ``dt_s * substeps`` (the control period) is
    kept and split into the fewest equal steps no longer than the preset's fraction of the stable-step
    estimate. The built scene (``BuiltScene.scene``) carries the resolved values.
    """

    preset: PresetChoice = spec(
        "none",
        doc="Speed/accuracy preset (fast, balanced, accurate; see docs/tradeoff.md) or none. When set, it"
        " replaces integrator, options and the physics step at build; dt_s x substeps stays the control"
        " period, split into the fewest equal steps within the preset's fraction of the stable-step"
        " estimate.",
    )
    integrator: IntegratorName = spec("rk4", doc="Time integrator (rk4 is the paper's); see preset.")
    dt_s: float = spec(5e-4, doc="Physics step.", unit="s", gt=0.0, le=0.1)
    substeps: int = spec(20, doc="Physics steps per control period (env step).", ge=1, le=100_000)
    backend: Literal["auto", "numpy", "numba", "torch"] = spec("auto", doc="Force/integrator implementation.")
    dtype: Literal["float64", "float32"] = spec("float64", doc="Floating-point precision.")
    allow_unstable_dt: bool = spec(
        False, doc="Accept a dt_s beyond the integrator's stable-step estimate (else build_scene refuses it)."
    )
    gravity_m_s2: Vec3 = spec((0.0, 0.0, -9.81), doc="Gravity (used when terms.gravity).", unit="m/s^2")
    options: dict[str, Any] = field(
        default_factory=dict,
        metadata={"doc": "`[simulation.options]`: integrator options (e.g. rtol for adaptive_rk)."},
    )

    @property
    def control_dt_s(self) -> float:
        """Duration of one control period (env step), s."""
        return self.dt_s * self.substeps


@dataclass(frozen=True)
class ProbeSpec:
    """``[probes]``: the contact forces the agent applies."""

    count: int = spec(2, doc="Number of probes K.", ge=1, le=32)
    mode: Literal["push", "grasp"] = spec(
        "push", doc="push: normal push plus friction-limited tangential part; grasp: may pull."
    )
    max_force_n: float = spec(0.5, doc="Largest normal force of a probe.", unit="N", gt=0.0, le=1e9)
    friction_coefficient: float = spec(
        0.5, doc="Friction cone: |tangential| <= mu * normal.", ge=0.0, le=10.0
    )
    patch_radius_m: float = spec(
        0.03,
        doc="Radius of the smooth kernel spreading a probe's force; at least 2 mean edge lengths of the"
        " mesh (checked when the env is made; the default suits the default 162-vertex sphere).",
        unit="m",
        gt=0.0,
        le=10.0,
    )
    placement: Literal["fixed", "sampled"] = spec("sampled", doc="Probe sites fixed or sampled per episode.")
    directions: tuple[Vec3, ...] = spec(
        (), doc="Fixed sites: directions from the centroid (one per probe, any non-zero length)."
    )
    region_direction: Vec3 = spec(
        (0.0, 0.0, 1.0),
        doc="Sampled sites: vertices whose rest outward normal is near this direction (any non-zero length).",
    )
    region_angle_deg: float = spec(
        60.0,
        doc="Sampled sites: largest angle between a site's rest normal and region_direction.",
        unit="deg",
        gt=0.0,
        le=180.0,
    )


@dataclass(frozen=True)
class GoalSpec:
    """``[goal]``: goal deformations, reachable by construction."""

    markers: int = spec(
        32, doc="Marker vertices M whose displacement is the goal (0 = all).", ge=0, le=1_000_000
    )
    force_fraction_range: tuple[float, float] = spec(
        (0.3, 1.0), doc="Goal forces as a fraction of max_force_n (difficulty).", ge=0.0, le=1.0
    )
    settle_time_s: float = spec(
        1.0,
        doc="Simulated time to settle a sampled goal force; at most 1e6 physics steps (MAX_SETTLE_STEPS)"
        " of dt_s.",
        unit="s",
        gt=0.0,
        le=MAX_TIME_S,
    )
    settle_dtype: Literal["float32", "float64"] = spec(
        "float32",
        doc="Precision of goal settling: float32 runs ~2.5x faster than float64, and its goals differ"
        " from float64 ones by ~1e-4 of success_threshold_m (tests/envs/test_goals.py).",
    )
    success_threshold_m: float = spec(
        0.002,
        doc="Success when the RMS marker error is below this (it divides the goal_distance reward).",
        unit="m",
        ge=1e-9,
        le=1e3,
    )
    success_fraction: float = spec(
        0.0,
        doc="Success also needs the RMS marker error below this fraction of the goal's own RMS marker"
        " displacement (0 = off): a small goal is then not reached by staying at rest.",
        ge=0.0,
        le=1.0,
    )
    min_goal_m: float = spec(
        0.0,
        doc="Goals whose RMS marker displacement is below this are drawn again (0 = off): goals too small"
        " to tell from rest.",
        unit="m",
        ge=0.0,
        le=1e3,
    )
    displacement_scale_m: float = spec(
        0.0,
        doc="Length dividing marker displacements in observations and goals (order-1 scaling);"
        " 0 = 0.1 x the bounding radius.",
        unit="m",
        ge=0.0,
        le=1e3,
    )


@dataclass(frozen=True)
class RewardSpec:
    """``[reward]``: weights of the named reward terms."""

    goal_distance_weight: float = spec(
        1.0, doc="Weight of -(RMS goal error / its scale, goal_distance_scale).", ge=0.0, le=MAX_WEIGHT
    )
    goal_distance_scale: Literal["threshold", "tolerance"] = spec(
        "threshold",
        doc="What divides the RMS goal error in the goal_distance term: 'threshold', [goal]"
        " success_threshold_m; 'tolerance', the goal's own success tolerance, min(success_threshold_m,"
        " success_fraction x max(goal size, min_goal_m)), so the term is 1 at the edge of success of every"
        " goal (needs success_fraction > 0 and min_goal_m > 0).",
    )
    effort_weight: float = spec(
        0.05, doc="Weight of -(mean squared normalised action).", ge=0.0, le=MAX_WEIGHT
    )
    success_bonus: float = spec(1.0, doc="Reward while the goal is reached.", ge=0.0, le=MAX_WEIGHT)
    unstable_penalty: float = spec(10.0, doc="Penalty when the simulation diverges.", ge=0.0, le=MAX_WEIGHT)
    unsafe_force_weight: float = spec(
        1.0,
        doc="Tool scenes: weight of -(sum over tools of the contact force above [tools] safe_force_n, over"
        " it, capped at 10 per tool).",
        ge=0.0,
        le=MAX_WEIGHT,
    )


@dataclass(frozen=True)
class EpisodeSpec:
    """``[episode]``: episode limits."""

    max_steps: int = spec(100, doc="Env steps before truncation.", ge=1, le=1_000_000)
    hold_steps: int = spec(
        0, doc="Terminate after holding success this many steps (0 = never).", ge=0, le=1_000_000
    )
    start_settle_s: float = spec(
        0.0,
        doc="Reach scenes: every episode starts from the shape the scene settles to with no action over"
        " this time (e.g. sagged under gravity on its support), and goals and marker displacements are"
        " measured from it (0 = start at the rest shape); at most 1e6 physics steps of dt_s.",
        unit="s",
        ge=0.0,
        le=MAX_TIME_S,
    )


@dataclass(frozen=True)
class PressSpec:
    """``[press]``: the paper's experiment - a force over a patch, on, then off."""

    force_n: float = spec(
        0.1, doc="load = 'force': total press force, spread evenly over the patch.", unit="N", ge=0.0, le=1e9
    )
    load: Literal["force", "pressure"] = spec(
        "force",
        doc="force: force_n shared equally by the patch's vertices (the paper's press; a coarse mesh whose"
        " cap rows cover less of the cap is pressed harder); pressure: pressure_pa on each patch vertex's"
        " area (the same load on any mesh).",
    )
    pressure_pa: float = spec(
        0.0, doc="load = 'pressure': the pressure on the patch.", unit="Pa", ge=0.0, le=1e9
    )
    direction: Vec3 = spec((0.0, 0.0, -1.0), doc="Direction of the press force (any non-zero length).")
    patch_direction: Vec3 = spec(
        (0.0, 0.0, 1.0), doc="Outward direction of the pressed cap (any non-zero length)."
    )
    patch_fraction: float = spec(
        0.15, doc="Depth of the pressed cap as a fraction of the extent.", gt=0.0, lt=1.0
    )
    press_s: float = spec(2.0, doc="Press duration.", unit="s", gt=0.0, le=MAX_TIME_S)
    duration_s: float = spec(
        6.0,
        doc="Total simulated time; at most 1e8 physics steps of dt_s (MAX_RUN_STEPS).",
        unit="s",
        gt=0.0,
        le=MAX_TIME_S,
    )
    record_every_s: float = spec(
        0.01,
        doc="Sampling period of the time series; at most 1e6 samples per run (MAX_RECORDS).",
        unit="s",
        gt=0.0,
        le=MAX_TIME_S,
    )


@dataclass(frozen=True)
class ContactSpec:
    """``[contact]``: the contact law of the tools and the planes (Hunt & Crossley normal force,
    regularised Coulomb friction; :class:`cavity_env.physics.contact.ContactLaw`).

    Used only by a scene with ``[tools]`` or ``[planes]``; a scene without either models no contact.
    """

    stiffness: float = spec(
        1.6e4,
        doc="k in the normal force f_n = k delta^e (1 + c delta_dot), delta the penetration in m.",
        unit="N/m^e",
        gt=0.0,
        le=1e12,
    )
    exponent: float = spec(
        1.5,
        doc="e: 1.5 is Hertz's for a sphere; e > 1 makes the force smooth at first touch.",
        ge=1.0,
        le=3.0,
    )
    damping: float = spec(
        0.0,
        doc="c: the force grows by 1 + c delta_dot while penetrating (never pulls).",
        unit="s/m",
        ge=0.0,
        le=1e4,
    )
    friction: float = spec(0.0, doc="Coulomb coefficient mu: |f_t| <= mu f_n.", ge=0.0, le=10.0)
    slip_velocity_m_s: float = spec(
        0.01,
        doc="Regularisation of friction's direction: under a steady tangential load F < mu f_n a contact"
        " creeps at about slip_velocity_m_s x F / (mu f_n).",
        unit="m/s",
        gt=0.0,
        le=10.0,
    )
    max_penetration_m: float = spec(
        0.0,
        doc="Deepest penetration the stable-step estimate allows for (the contact is stiffer the deeper it"
        " goes); 0 = the smallest tool radius, or a quarter of the mean edge length with planes only.",
        unit="m",
        ge=0.0,
        le=1.0,
    )


@dataclass(frozen=True)
class PlanesSpec:
    """``[planes]``: static half-space colliders, in contact with every vertex (a table, the support)."""

    support: bool = spec(
        False,
        doc="A plane under the pinned region: through the rest vertex farthest along [support] direction,"
        " facing back along it, so the organ piles against its support instead of passing through it"
        " (needs pin = 'cap' or 'both_ends').",
    )
    points_m: tuple[Vec3, ...] = spec((), doc="A point on each further plane.", unit="m")
    normals: tuple[Vec3, ...] = spec(
        (), doc="Normal of each further plane, towards the free side (one per point; any non-zero length)."
    )


@dataclass(frozen=True)
class ToolSpec:
    """``[tools]``: rigid kinematic instruments the agent moves (``CavityToolReach-v0``).

    Each tool is a ball of ``radius_m`` (a sphere-tipped probe) or a capsule, the ball swept along a
    shaft of ``length_m`` from the tip along ``axis``. Tools translate and never rotate. An episode
    draws one touch site per tool in the region (rest normals within ``region_angle_deg`` of
    ``region_direction``), a goal push (the tool's ball reaching ``goal_depth_range_m`` below the rest
    surface at its site, settled with the scene's physics) and a start ``standoff_range_m`` off the
    surface along the site's normal.
    """

    count: int = spec(1, doc="Number of tools T.", ge=1, le=4)
    shape: Literal["sphere", "capsule"] = spec("sphere", doc="sphere: a ball; capsule: a ball on a shaft.")
    radius_m: float = spec(0.005, doc="Radius of the tool's ball (and shaft).", unit="m", gt=0.0, le=1.0)
    length_m: float = spec(
        0.05,
        doc="Shaft length of a capsule from its tip along axis (a sphere has none).",
        unit="m",
        gt=0.0,
        le=10.0,
    )
    axis: Vec3 = spec(
        (0.0, 0.0, 1.0),
        doc="Direction from the tip along the shaft, towards where the tools come from (any non-zero"
        " length); force control pushes along minus it.",
    )
    control: Literal["velocity", "force"] = spec(
        "velocity",
        doc="velocity: the action is each tool's velocity (x, y, z) over the control period; force:"
        " admittance - the first component commands the push force along -axis, the tool moves along it"
        " at admittance_m_s_n x (commanded - sensed force), bounded by max_speed_m_s, the other two move it"
        " across the axis.",
    )
    max_speed_m_s: float = spec(
        0.05,
        doc="Speed of a tool at a full action component; at most the no-tunnelling speed of the scene's"
        " step divided by sqrt(3) (checked at load).",
        unit="m/s",
        gt=0.0,
        le=100.0,
    )
    max_force_n: float = spec(
        0.5,
        doc="Force control: the push force commanded by a full first component.",
        unit="N",
        gt=0.0,
        le=1e6,
    )
    admittance_m_s_n: float = spec(
        0.2, doc="Force control: axial speed per newton of force error.", unit="m/(s N)", gt=0.0, le=1e6
    )
    safe_force_n: float = spec(
        0.5,
        doc="Contact force on a tool above which it harms the tissue (the unsafe_force reward term).",
        unit="N",
        gt=0.0,
        le=1e6,
    )
    terminate_on_unsafe: bool = spec(False, doc="End the episode when a tool's force exceeds safe_force_n.")
    region_direction: Vec3 = spec(
        (0.0, 0.0, 1.0), doc="Touch sites: vertices whose rest normal is near this direction."
    )
    region_angle_deg: float = spec(
        45.0,
        doc="Touch sites: largest angle of a site's rest normal from region_direction.",
        unit="deg",
        gt=0.0,
        le=180.0,
    )
    goal_depth_range_m: tuple[float, float] = spec(
        (0.003, 0.008),
        doc="Goal push: how far the tool's ball reaches below the rest surface at its site (its centre"
        " radius_m - depth above the site along the rest normal), drawn uniformly; the goal is the surface"
        " settled under it.",
        unit="m",
        ge=0.0,
        le=1.0,
    )
    standoff_range_m: tuple[float, float] = spec(
        (0.01, 0.02),
        doc="Start: gap between the tool's ball and the rest surface along the site's normal (drawn"
        " uniformly).",
        unit="m",
        ge=0.0,
        le=10.0,
    )
    start_offset_m: float = spec(
        0.0,
        doc="Start: largest random offset across the site's normal (0: every tool starts on its goal's"
        " approach line).",
        unit="m",
        ge=0.0,
        le=10.0,
    )
    workspace_margin_m: float = spec(
        0.05,
        doc="The tools' tips stay in the rest bounding box grown by this margin; a motion past it stops at"
        " the boundary (reported as tool_at_limit).",
        unit="m",
        gt=0.0,
        le=100.0,
    )


@dataclass(frozen=True)
class Scene:
    """A whole scene: what it models (terms) and only that."""

    name: str = spec(
        "scene",
        doc="Short name: 1-64 letters, digits, _ or -. Output files are named after it (never a folder).",
        pattern=NAME_PATTERN,
    )
    description: str = spec("", doc="What the scene models.")
    kind: Literal["reach", "tool_reach", "experiment"] = spec(
        "reach",
        doc="What the scene is for: reach = the force-probe RL task (`CavityReach-v0`); tool_reach = the"
        " tool RL task (`CavityToolReach-v0`; needs `[tools]`); experiment = the press-release experiment"
        " (`cavity-env press-release`; needs `[press]`), which no env accepts.",
    )
    mesh: MeshSpec = field(default_factory=MeshSpec)
    material: MaterialSpec = field(default_factory=MaterialSpec)
    terms: Terms = field(default_factory=Terms)
    support: SupportSpec = field(default_factory=SupportSpec)
    simulation: SimulationSpec = field(default_factory=SimulationSpec)
    probes: ProbeSpec = field(default_factory=ProbeSpec)
    goal: GoalSpec = field(default_factory=GoalSpec)
    reward: RewardSpec = field(default_factory=RewardSpec)
    episode: EpisodeSpec = field(default_factory=EpisodeSpec)
    press: PressSpec | None = None
    contact: ContactSpec = field(default_factory=ContactSpec)
    planes: PlanesSpec = field(default_factory=PlanesSpec)
    tools: ToolSpec | None = None
    source: str = spec(
        "<defaults>", doc="Where the scene was loaded from (set by the loader).", set_by_loader=True
    )

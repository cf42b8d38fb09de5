"""The paper's experiment: press a supported cavity over a patch for ``press_s``, release, watch it recover.

Both models run on the same scene: ``"shape_preserving"`` (the scene's terms with the eq. 3 springs on)
and ``"plain"`` (the same terms with them off). With ``support=True`` both also rest on a static support
plane under the pinned cap (:func:`support_plane`), so a model pressed through its own base piles
against the support instead of passing through it; off by default (the paper has no contact).
:func:`run_press_release` returns their time series
(:class:`Trace`) and summary figures (:class:`Summary`). Pure computation: no plotting, no files;
progress goes through an optional ``log`` callback.
"""

from __future__ import annotations

import importlib.util
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from cavity_env.arrays import FloatArray
from cavity_env.experiments.summary import Summary, summarize
from cavity_env.experiments.trace import PLAIN, SHAPE_PRESERVING, VARIANTS, PressSetup, Trace  # noqa: F401 (re-exported)
from cavity_env.mesh import cap_vertices
from cavity_env.physics import (
    Control,
    Simulator,
    State,
    guard,
    kinetic_energy,
    momentum,
    potential_energy,
    shape_error,
    volume_ratio,
)
from cavity_env.physics.contact import ContactLaw, Planes
from cavity_env.physics.integrators import Integrator, make_integrator
from cavity_env.physics.simulator import resolve_backend
from cavity_env.physics.stable_step import stable_dt
from cavity_env.scene import BuiltScene, Scene, SceneError, build_scene, load_scene

Log = Callable[[str], None]


def _backend(requested: str, integrator: str) -> str:
    """The backend that will run: the scene's, resolved; "numpy" where the fast kernel module is absent."""
    if requested != "numpy" and importlib.util.find_spec("cavity_env.physics.kernels") is None:
        if requested == "numba":
            raise ValueError("backend 'numba' requested but cavity_env.physics.kernels is not available")
        return "numpy"
    return resolve_backend(integrator, requested)


SUPPORT_LAW = ContactLaw(2e3, exponent=1.5, damping=1.0)
"""The support's contact law: about 0.05 N per vertex at 0.85 mm, frictionless (a wet tissue bed)."""


def support_plane(built: BuiltScene) -> Planes:
    """A static half-space under the pinned cap: through its outermost vertex along ``[support]
    direction``, its normal pointing back into the body. Needs ``[support] pin = "cap"``."""
    scene = built.scene
    if scene.support.pin != "cap":
        raise SceneError(
            f"{scene.source}: [support] pin = {scene.support.pin!r}: a support plane goes under a pinned cap;"
            " allowed: 'cap'",
            ("support.pin",),
        )
    d = np.asarray(scene.support.direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    rest = built.model.rest_positions.astype(np.float64)
    pinned = np.nonzero(built.model.pinned)[0]
    outer = rest[pinned[np.argmax(rest[pinned] @ d)]]
    return Planes(outer[None], -d[None], SUPPORT_LAW)


def press_setup(built: BuiltScene, backend: str | None = None, *, support: bool = False) -> PressSetup:
    """The run set-up of a built scene with a ``[press]`` table; ``support``: add :func:`support_plane`
    to the model (its step is checked against the stable-step estimate with the plane's stiffness)."""
    scene = built.scene
    press = scene.press
    if press is None:
        raise SceneError(
            f"{scene.source}: the press-release experiment needs a [press] table (kind = 'experiment')",
            ("press",),
        )
    if built.model.ks_shape <= 0.0:
        raise SceneError(
            f"{scene.source}: [material] ks_shape = 0: both models would be the plain one; allowed > 0",
            ("material.ks_shape",),
        )
    cap = cap_vertices(built.mesh, press.patch_direction, press.patch_fraction)
    # A pinned vertex cannot move, so force put on it would silently vanish: press the free ones only.
    patch = cap[~built.model.pinned[cap]]
    if patch.size == 0:
        raise SceneError(
            f"{scene.source}: [press] patch_direction / patch_fraction: the patch has no free vertex (all"
            " pinned); move the patch or pin less",
            ("press.patch_direction", "press.patch_fraction"),
        )
    direction = np.asarray(press.direction, dtype=np.float64)
    sim = scene.simulation
    model = built.model
    if support:
        model = model.replace(planes=support_plane(built))
        limit = stable_dt(model, sim.integrator)
        if sim.dt_s > limit and not sim.allow_unstable_dt:
            raise SceneError(
                f"{scene.source}: [simulation] dt_s = {sim.dt_s:g}: beyond the stable-step estimate"
                f" {limit:.3g} s of {sim.integrator!r} with the support plane",
                ("simulation.dt_s",),
            )
    patch_force = None
    force_n = press.force_n
    if press.load == "pressure":
        from cavity_env.scene.build import vertex_areas

        patch_force = press.pressure_pa * vertex_areas(built.mesh)[patch]
        force_n = float(patch_force.sum())
    return PressSetup(
        name=scene.name,
        model=model,
        patch=patch.astype(np.int64),
        direction=direction / np.linalg.norm(direction),
        force_n=force_n,
        press_s=press.press_s,
        duration_s=press.duration_s,
        dt_s=sim.dt_s,
        record_every_s=press.record_every_s,
        integrator=sim.integrator,
        backend=_backend(sim.backend if backend is None else backend, sim.integrator),
        options=dict(sim.options),
        patch_force_n=patch_force,
    )


def default_snapshot_times(press_s: float, duration_s: float) -> tuple[float, ...]:
    """Rest, end of press, and a time series after release (the paper's figure 2)."""
    after = (0.05, 0.25, 1.0)
    return (0.0, press_s, *(press_s + a for a in after if press_s + a < duration_s), duration_s)


def _sample_steps(setup: PressSetup, snapshot_t_s: Sequence[float]) -> tuple[list[int], set[int]]:
    """Step indices to sample (multiples of record_steps, release, snapshots) and the snapshot steps."""
    n = setup.total_steps
    snaps = {min(n, max(0, round(t / setup.dt_s))) for t in snapshot_t_s}
    steps = set(range(0, n + 1, setup.record_steps)) | {setup.press_steps, n} | snaps
    return sorted(steps), snaps


def run_model(
    setup: PressSetup,
    variant: str,
    *,
    snapshot_t_s: Sequence[float] | None = None,
    keep_positions: bool = False,
    log: Log | None = None,
) -> Trace:
    """Simulate one model through press and release; stops at the first divergence."""
    model = setup.model_for(variant)
    snapshot_t_s = (
        default_snapshot_times(setup.press_s, setup.duration_s) if snapshot_t_s is None else snapshot_t_s
    )
    steps, snap_steps = _sample_steps(setup, snapshot_t_s)
    f_press = setup.f_ext()
    rest = model.rest_positions
    n_samples = len(steps)
    cols = {k: np.full(n_samples, np.nan) for k in ("se", "vr", "dent", "ke", "pe")}
    mom = np.full((n_samples, 3), np.nan)
    positions = np.full((n_samples, model.n_vertices, 3), np.nan) if keep_positions else None
    snaps_t: list[float] = []
    snaps_x: list[FloatArray] = []
    state: State = model.state()
    unstable_at: float | None = None
    failure: str | None = None
    # On the NumPy backend one integrator instance serves the whole run, so an adaptive scheme keeps
    # its step size from one sample to the next instead of restarting from its first guess.
    integrator: str | Integrator = setup.integrator
    options: dict[str, Any] | None = dict(setup.options)
    if setup.backend == "numpy":
        integrator, options = make_integrator(setup.integrator, **setup.options), None
    sim = Simulator(model, dt_s=setup.dt_s, integrator=integrator, backend=setup.backend, options=options)
    done = 0
    started = time.perf_counter()
    for k, target in enumerate(steps):
        if target > done:
            # The press ends exactly at a sample (press_steps is one), so a chunk never straddles it.
            f = f_press if done < setup.press_steps else None
            try:
                state = sim.advance(state, Control(f), substeps=target - done)
            except RuntimeError as err:
                # A solver that gives up (implicit solve, adaptive step limit) is a divergence too.
                unstable_at, failure = target * setup.dt_s, f"{type(err).__name__}: {err}"
                break
            done = target
        x, v = state.x, state.v
        if bool(guard.unstable_mask(model, x, v)[0]):
            unstable_at, failure = target * setup.dt_s, "divergence guard (non-finite or blown up)"
            break
        cols["se"][k] = shape_error(model, x)[0]
        cols["vr"][k] = volume_ratio(model, x)[0]
        cols["dent"][k] = float(np.mean((x[0, setup.patch] - rest[setup.patch]) @ setup.direction))
        cols["ke"][k] = kinetic_energy(model, v)[0]
        cols["pe"][k] = potential_energy(model, x)[0]
        mom[k] = momentum(model, v)[0]
        if positions is not None:
            positions[k] = x[0]
        if target in snap_steps:
            snaps_t.append(target * setup.dt_s)
            snaps_x.append(np.array(x[0], dtype=np.float64))
    wall = time.perf_counter() - started
    if log is not None:
        status = "stable" if unstable_at is None else f"DIVERGED at t = {unstable_at:.3f} s"
        log(
            f"{setup.name} {variant:16s} {setup.integrator} dt={setup.dt_s * 1e3:g} ms"
            f" F={setup.force_n:g} N: {wall:.2f} s wall, {status}"
        )
    return Trace(
        variant=variant,
        t_s=np.asarray(steps, dtype=np.float64) * setup.dt_s,
        shape_error=cols["se"],
        volume_ratio=cols["vr"],
        dent_depth_m=cols["dent"],
        kinetic_energy_j=cols["ke"],
        potential_energy_j=cols["pe"],
        momentum_kg_m_s=mom,
        snapshot_t_s=np.asarray(snaps_t, dtype=np.float64),
        snapshots_m=np.asarray(snaps_x, dtype=np.float64).reshape(-1, model.n_vertices, 3),
        unstable_at_s=unstable_at,
        failure=failure,
        wall_s=wall,
        positions_m=positions,
    )


@dataclass(frozen=True, eq=False)
class PressReleaseResult:
    """Both models through the same press and release."""

    setup: PressSetup
    traces: dict[str, Trace]
    """By variant name (:data:`VARIANTS`)."""
    summaries: dict[str, Summary]
    """By variant name."""


def run_press_release(
    scene: str | os.PathLike[str] | Scene | BuiltScene,
    overrides: Mapping[str, Any] | None = None,
    *,
    variants: Sequence[str] = VARIANTS,
    backend: str | None = None,
    keep_positions: bool = False,
    support: bool = False,
    log: Log | None = None,
) -> PressReleaseResult:
    """Run the experiment on a scene (name, path, Scene or BuiltScene) for each of ``variants``;
    ``support``: both models on a support plane under the pinned cap (:func:`support_plane`)."""
    if isinstance(scene, str | os.PathLike):
        built = build_scene(load_scene(scene, overrides))
    elif overrides:
        raise ValueError("overrides need a scene name or path (they are validated with the file)")
    else:
        built = scene if isinstance(scene, BuiltScene) else build_scene(scene)
    setup = press_setup(built, backend, support=support)
    traces = {v: run_model(setup, v, keep_positions=keep_positions, log=log) for v in variants}
    return PressReleaseResult(
        setup=setup, traces=traces, summaries={v: summarize(tr, setup) for v, tr in traces.items()}
    )

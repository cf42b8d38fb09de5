"""Presets (``fast``, ``balanced``, ``accurate``): the step rule, and ``[simulation] preset`` in scenes."""

from __future__ import annotations

import math
from typing import get_args

import pytest

from cavity_env.physics import stable_dt
from cavity_env.physics.presets import PRESETS, resolve_preset
from cavity_env.scene import SceneError
from cavity_env.scene.spec import PresetChoice

from .conftest import built_sphere


def test_the_scene_choices_are_the_registry() -> None:
    """The schema's Literal lists exactly "none" and the registered presets."""
    assert set(get_args(PresetChoice)) == {"none", *PRESETS}


@pytest.mark.parametrize("name", sorted(PRESETS))
@pytest.mark.parametrize("control_s", [0.02, 0.0005, 1e-5])
def test_resolve_takes_the_fewest_steps_within_the_fraction(name: str, control_s: float) -> None:
    """dt * substeps is the control period; dt <= fraction x estimate; one step fewer would exceed it."""
    model = built_sphere().model
    preset = PRESETS[name]
    step = resolve_preset(name, model, control_s)
    target = preset.fraction * stable_dt(model, preset.integrator)
    assert step.integrator == preset.integrator
    assert step.dt_s * step.substeps == pytest.approx(control_s, rel=1e-12)
    assert step.dt_s <= target * (1 + 1e-9)
    assert step.substeps == 1 or control_s / (step.substeps - 1) > target


def test_resolve_refuses_what_it_cannot_do() -> None:
    """Unknown names and non-positive periods are ValueErrors."""
    model = built_sphere().model
    with pytest.raises(ValueError, match="not one of"):
        resolve_preset("fastest", model, 0.02)
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="control_dt_s"):
            resolve_preset("fast", model, bad)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_a_scene_preset_replaces_integrator_and_step_but_keeps_the_control_period(name: str) -> None:
    """The sphere scene (RK4, 2 ms x 10) with a preset: the built scene carries the preset's integrator,
    options and step; the control period stays 20 ms; the step is within the estimate."""
    built = built_sphere(
        {
            "simulation.preset": name,
            "simulation.integrator": "adaptive_rk",
            "simulation.options": {"rtol": 1e-3},
        }
    )
    sim = built.scene.simulation
    assert sim.preset == name
    assert sim.integrator == PRESETS[name].integrator and sim.options == dict(PRESETS[name].options)
    assert sim.control_dt_s == pytest.approx(0.02, rel=1e-12)
    assert sim.dt_s <= PRESETS[name].fraction * built.stable_dt_s * (1 + 1e-9)
    assert built.stable_dt_s == stable_dt(built.model, sim.integrator, built.top_mode)


def test_no_preset_leaves_the_scene_as_written() -> None:
    """preset = "none" (the default): integrator, dt_s and substeps are the file's."""
    built = built_sphere()
    assert built.scene.simulation.preset == "none"
    assert (built.scene.simulation.integrator, built.scene.simulation.dt_s) == ("rk4", 0.002)


def test_an_unknown_preset_is_refused_at_load() -> None:
    """A SceneError naming the key and the allowed choices."""
    allowed = "allowed: 'none', 'fast', 'balanced', 'accurate'"
    with pytest.raises(SceneError, match=rf"preset = 'turbo'.*{allowed}"):
        built_sphere({"simulation.preset": "turbo"})


def test_a_preset_needing_too_many_substeps_is_refused_at_load() -> None:
    """The stiffest, lightest material needs ~1e6 RK4 steps per 20 ms period: refused, saying why."""
    with pytest.raises(SceneError, match=r"preset = 'accurate'.*steps of .* per control period"):
        built_sphere({"simulation.preset": "accurate", "material.ks": 1e7, "material.total_mass_kg": 1e-6})

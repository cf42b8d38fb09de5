"""Presets on a contact model: the step rule reads the stable-step estimate with the contact stiffness in."""

from __future__ import annotations

import math

import pytest

from cavity_env.physics import stable_dt
from cavity_env.physics.contact import ContactLaw, Planes, Tools
from cavity_env.physics.presets import PRESETS, resolve_preset
from cavity_env.physics.stable_step import contact_coefficients

from .conftest import built_sphere

STIFF = ContactLaw(2e5, damping=0.5)
"""A stiff tool law: its contact spring, not the material, sets the top frequency."""
FRICTION = ContactLaw(5e3, friction=0.3, slip_velocity=0.05)
"""The regularised friction's damper ``mu f_n / v_eps`` sets the step of the Euler schemes."""


@pytest.mark.parametrize("name", sorted(PRESETS))
@pytest.mark.parametrize("law", [STIFF, FRICTION], ids=["stiff", "friction"])
def test_a_preset_on_a_contact_model_respects_the_estimate_with_contact(name: str, law: ContactLaw) -> None:
    """dt <= fraction x the estimate of the contact model, which is below the material's own; the control
    period is kept, so a contact model only takes more substeps."""
    plain = built_sphere().model
    model = plain.replace(tools=Tools.spheres([0.004, 0.008], law))
    preset = PRESETS[name]
    with_contact = stable_dt(model, preset.integrator)
    assert contact_coefficients(model)[0] > 0.0
    assert with_contact < stable_dt(plain, preset.integrator)
    step = resolve_preset(name, model, 0.02)
    assert step.estimate_s == with_contact
    assert step.dt_s <= preset.fraction * with_contact * (1 + 1e-9)
    assert step.dt_s * step.substeps == pytest.approx(0.02, rel=1e-12)
    assert step.substeps > resolve_preset(name, plain, 0.02).substeps


def test_a_plane_counts_like_a_tool() -> None:
    """A support plane's law enters the estimate the same way (at its own reference penetration)."""
    plain = built_sphere().model
    floor = plain.replace(planes=Planes([[0.0, 0.0, -0.05]], [[0.0, 0.0, 1.0]], STIFF))
    step = resolve_preset("balanced", floor, 0.02)
    assert math.isfinite(step.estimate_s) and step.estimate_s < stable_dt(plain, "rk4")
    assert step.dt_s <= 0.5 * stable_dt(floor, "rk4") * (1 + 1e-9)

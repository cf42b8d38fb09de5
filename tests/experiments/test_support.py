"""Press-release on a support plane: the plain model piles against it instead of passing through, the
shape-preserving model is unchanged where it never reaches the plane, and bad set-ups are refused."""

from __future__ import annotations

import numpy as np
import pytest

from cavity_env.experiments import PLAIN, SHAPE_PRESERVING, run_press_release
from cavity_env.experiments.press_release import SUPPORT_LAW, press_setup, run_model, support_plane
from cavity_env.physics.contact import contact_stiffness
from cavity_env.scene import SceneError, build_scene, load_scene

SHORT = {"press.press_s": 1.0, "press.duration_s": 1.2}


def _lowest_below_plane(scene: str, support: bool) -> float:
    """How far the plain model's deepest vertex went past the support plane over the run, m."""
    built = build_scene(load_scene(scene, SHORT))
    plane = support_plane(built)
    setup = press_setup(built, support=support)
    trace = run_model(setup, PLAIN, keep_positions=True)
    assert trace.unstable_at_s is None and trace.positions_m is not None
    depth = -((trace.positions_m - plane.point_m[0]) @ plane.normal[0])
    return float(np.nanmax(depth))


def test_the_plain_model_piles_against_the_support_instead_of_passing_through() -> None:
    """Without the plane the pressed cap goes centimetres past the base; on it, it stops within the
    contact law's penetration under the press force."""
    through = _lowest_below_plane("press_sphere", support=False)
    on = _lowest_below_plane("press_sphere", support=True)
    assert through > 0.01
    # the whole press on one vertex: k delta^1.5 = 1 N bounds how deep any vertex can sink
    bound = (1.0 / SUPPORT_LAW.stiffness) ** (1 / SUPPORT_LAW.exponent)
    assert 0.0 < on < bound
    assert contact_stiffness(SUPPORT_LAW, on) > 0.0


def test_the_support_leaves_a_model_that_never_reaches_it_alone() -> None:
    """The shape-preserving sphere's dent (8 mm) never reaches its base: same summary as without."""
    without = run_press_release("press_sphere", SHORT, variants=(SHAPE_PRESERVING,))
    with_ = run_press_release("press_sphere", SHORT, variants=(SHAPE_PRESERVING,), support=True)
    a, b = without.traces[SHAPE_PRESERVING], with_.traces[SHAPE_PRESERVING]
    np.testing.assert_allclose(b.shape_error, a.shape_error, rtol=1e-9, atol=1e-15)
    assert with_.setup.model.planes is not None and without.setup.model.planes is None


def test_a_support_needs_a_pinned_cap() -> None:
    built = build_scene(load_scene("press_sphere", {"support.pin": "none"}))
    with pytest.raises(SceneError, match=r"support.*pin"):
        support_plane(built)

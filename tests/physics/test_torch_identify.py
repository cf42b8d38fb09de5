"""Material identification recovers the sphere scene's ks and ks_shape from its own marker trajectories."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from cavity_env.physics.torch_backend import TorchModel  # noqa: E402
from cavity_env.physics.torch_backend.identify import (  # noqa: E402
    identify_material,
    press_release_experiment,
)
from cavity_env.scene import build_scene, load_scene  # noqa: E402


@pytest.mark.slow  # ~20 evaluations of a 100-step rollout, forward and backward: 20-60 s on 2 cores
def test_recovers_ks_and_ks_shape_of_the_sphere_scene_from_a_perturbed_start() -> None:
    """Markers of a press and release with the scene's constants (ks = 50, ks_shape = 5 N/m), plus
    noise of 2 % of their motion; the fit starts 40 % off in opposite directions."""
    model = build_scene(load_scene("sphere")).model
    tm = TorchModel.from_model(model)
    experiment = press_release_experiment(tm, press_periods=6, release_periods=4)
    with torch.no_grad():
        truth = experiment.markers_of(tm)
    motion = truth - truth[:1]
    gen = torch.Generator().manual_seed(0)
    noise = 0.02 * float(motion.abs().max()) * torch.randn(truth.shape, generator=gen, dtype=truth.dtype)
    observed = truth + noise
    start = {"ks": 0.6 * model.ks, "ks_shape": 1.4 * model.ks_shape}
    result = identify_material(tm, experiment, observed, start, max_evaluations=40)
    assert result.params["ks"] == pytest.approx(model.ks, rel=0.03), result.history[-3:]
    assert result.params["ks_shape"] == pytest.approx(model.ks_shape, rel=0.03), result.history[-3:]
    assert result.history[0]["loss"] > 5 * result.loss  # the start was visibly wrong
    # the fit explains the data down to the noise: its residual is about the noise's own RMS
    noise_rms = float(torch.sqrt((noise**2).sum(-1).mean()))
    assert result.rms_error_m < 1.2 * noise_rms


def test_refuses_bad_input() -> None:
    model = build_scene(load_scene("sphere")).model
    tm = TorchModel.from_model(model)
    experiment = press_release_experiment(tm, press_periods=1, release_periods=1)
    observed = torch.zeros((3, 1, 16, 3), dtype=tm.dtype)
    with pytest.raises(ValueError, match="allowed"):
        identify_material(tm, experiment, observed, {"stiffness": 1.0})
    with pytest.raises(ValueError, match="must be finite and > 0"):
        identify_material(tm, experiment, observed, {"ks": -1.0})
    with pytest.raises(ValueError, match="expected"):
        identify_material(tm, experiment, observed[:2], {"ks": 1.0})
    with pytest.raises(ValueError, match="never move"):
        identify_material(tm, experiment, observed, {"ks": 1.0})

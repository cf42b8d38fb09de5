"""Recover the sphere scene's ks and ks_shape from observed marker trajectories, by gradient descent.

The sim-to-real use of the torch backend's gradients: a press-and-release experiment is "observed"
(here simulated with the scene's own constants, ks = 50 N/m and ks_shape = 5 N/m, plus measurement
noise), and :func:`cavity_env.physics.torch_backend.identify_material` fits both constants from a
wrong start by L-BFGS through the differentiable rollout. With real data, replace ``observed`` by the
tracked marker positions (K + 1, B, M, 3) in metres and the experiment by the forces that acted.

Run ``python examples/identify_material.py`` (about a minute on two CPU cores; ``--help`` for the
options). It needs torch (``pip install "cavity-env[torch]"``).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence

import torch

from cavity_env.physics.torch_backend import TorchModel, identify_material, press_release_experiment
from cavity_env.scene import build_scene, load_scene


def main(argv: Sequence[str] | None = None) -> int:
    """Simulate the observation, fit, print the result."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", default="sphere", help="scene name or file (default: sphere)")
    parser.add_argument("--noise", type=float, default=0.02, help="noise, fraction of the largest motion")
    parser.add_argument("--ks", type=float, default=30.0, help="initial guess for ks, N/m")
    parser.add_argument("--ks-shape", type=float, default=8.0, help="initial guess for ks_shape, N/m")
    parser.add_argument("--device", default="cpu", help="torch device (cpu, cuda, ...)")
    args = parser.parse_args(argv)

    model = build_scene(load_scene(args.scenario)).model
    tm = TorchModel.from_model(model, args.device)
    experiment = press_release_experiment(tm)
    with torch.no_grad():
        truth = experiment.markers_of(tm)
    gen = torch.Generator().manual_seed(0)
    scale = args.noise * float((truth - truth[:1]).abs().max())
    observed = truth + scale * torch.randn(truth.shape, generator=gen, dtype=truth.dtype).to(truth.device)

    t0 = time.perf_counter()
    result = identify_material(tm, experiment, observed, {"ks": args.ks, "ks_shape": args.ks_shape})
    wall = time.perf_counter() - t0
    print(f"{'evaluation':>10} {'loss':>12} {'ks':>10} {'ks_shape':>10}")
    for i, h in enumerate(result.history):
        print(f"{i:10d} {h['loss']:12.4g} {h['ks']:10.4f} {h['ks_shape']:10.4f}")
    for name, true in (("ks", model.ks), ("ks_shape", model.ks_shape)):
        got = result.params[name]
        print(f"{name}: true {true:g} N/m, fitted {got:.4f} N/m ({100 * (got / true - 1):+.2f} %)")
    print(f"RMS marker error {result.rms_error_m * 1e6:.1f} um, {result.evaluations} rollouts, {wall:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

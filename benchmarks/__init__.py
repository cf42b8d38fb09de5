"""Benchmarks: one package per study, each with a ``--quick`` mode that the test suite runs.

* :mod:`benchmarks.physics`: the numba kernel against the NumPy reference and MuJoCo
  (``python -m benchmarks.physics``; results in ``benchmarks/results/physics.{md,csv}``).
* :mod:`benchmarks.envs`: env throughput, the native vector env against the single env and SB3's vector
  envs; ``--single`` times the single env alone (``benchmarks/results/envs*.md``).
* :mod:`benchmarks.tradeoff`: speed against accuracy of every integrator, stability limits, MuJoCo
  (``benchmarks/results/tradeoff.md``, ``stability_limits.md``, ``tradeoff_pareto.png``).
* :mod:`benchmarks.paper`: the paper's press-release experiment with numbers
  (``benchmarks/press_release/``).
* :mod:`benchmarks.agents`: PPO on every scene against the reference policies
  (``benchmarks/results/agents.*``).
* :mod:`benchmarks.common`: what the studies share: timing, machine info, progress, tables, output
  folders, and the one MuJoCo model of a cavity.

``benchmarks/bench_physics.py``, ``bench_envs.py`` and ``reproduce_paper.py`` are the old commands,
kept as aliases because the README quotes them.
"""

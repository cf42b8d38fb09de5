"""The agents benchmark: PPO on every scene for several seeds against the reference policies.

``python -m benchmarks.agents.run_benchmark`` (see :mod:`benchmarks.agents.run_benchmark`); results in
``benchmarks/results/agents.{md,json}`` and ``agents_curve.png``.
"""

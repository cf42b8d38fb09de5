"""The material benchmarks: the dent under refinement (raw against per-unit constants) and the cost of
shape-matched anchors per substep. ``python -m benchmarks.material`` (see :mod:`benchmarks.material.cli`).
"""

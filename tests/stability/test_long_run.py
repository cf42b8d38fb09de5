"""Long runs: 1e6 substeps of the default scene stay stable, with bounded energy and no memory growth.

The default scene (``scenarios/sphere.toml``: 162 vertices, RK4 at 2 ms) runs 2000 simulated seconds on
the fast kernel, in 100 calls of 10^4 substeps, under five probe-force patterns that repeat every five
calls. Each call is long enough (20 s) for the damped sphere to settle, so every repeat of a pattern must
end in the same equilibrium: energy neither drifts nor grows, and nothing accumulates in memory.
Runtime: ~17 s on a free core (17 us per substep), ~80 s when the 2 cores are shared with other jobs.
"""

from __future__ import annotations

import gc
import os
import time
import tracemalloc

import numpy as np
import pytest

from cavity_env.physics import shape_error, step, total_energy, unstable_mask, volume_ratio

from .conftest import built_sphere, probe_forces

TOTAL_SUBSTEPS = 1_000_000
CALL_SUBSTEPS = 10_000
PATTERNS = 5


def _rss_bytes() -> int:
    """Resident set size of this process (Linux /proc; 0 elsewhere, where the check is skipped)."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError):
        return 0


@pytest.mark.slow
def test_a_million_substeps_of_the_default_scene() -> None:
    """1e6 RK4 substeps: never flagged, the same equilibrium energy at every repeat of a force pattern,
    and neither the resident memory nor the traced Python/NumPy allocations grow."""
    built = built_sphere()
    model, sim = built.model, built.scene.simulation
    assert sim.integrator == "rk4" and sim.backend == "auto"
    forces = probe_forces(model, np.random.default_rng(7), 0.5, PATTERNS)[:, None]
    state = model.state()
    energies: list[float] = []
    calls = TOTAL_SUBSTEPS // CALL_SUBSTEPS
    start, cpu_start = time.perf_counter(), time.process_time()
    rss_after_warmup = traced_after_warmup = 0
    for call in range(calls):
        if call == PATTERNS:  # after one cycle: everything that is cached or compiled exists
            gc.collect()
            rss_after_warmup = _rss_bytes()
            tracemalloc.start()
            traced_after_warmup = tracemalloc.get_traced_memory()[0]
        f = forces[call % PATTERNS]
        state = step(model, state, f, sim.dt_s, substeps=CALL_SUBSTEPS, integrator=sim.integrator)
        assert not unstable_mask(model, state.x, state.v)[0], f"flagged at call {call}"
        energies.append(float(total_energy(model, state.x, state.v)[0]))
    elapsed = time.perf_counter() - start
    gc.collect()
    traced_growth = tracemalloc.get_traced_memory()[0] - traced_after_warmup
    tracemalloc.stop()
    rss_growth = _rss_bytes() - rss_after_warmup

    e = np.asarray(energies).reshape(-1, PATTERNS)
    assert np.all(np.isfinite(e)) and np.all(e > 0.0)
    # Every repeat of a pattern ends in the first cycle's equilibrium: no drift, no growth.
    np.testing.assert_allclose(e, np.broadcast_to(e[0], e.shape), rtol=1e-9)
    assert float(shape_error(model, state.x)[0]) < 0.2
    assert float(volume_ratio(model, state.x)[0]) > 0.5
    assert traced_growth < 256 * 1024, f"traced allocations grew by {traced_growth} bytes"
    if rss_after_warmup:
        assert rss_growth < 8 * 1024 * 1024, f"resident memory grew by {rss_growth / 1e6:.1f} MB"
    cpu = time.process_time() - cpu_start
    each_us = elapsed / TOTAL_SUBSTEPS * 1e6
    print(f"1e6 substeps: {elapsed:.1f} s wall, {cpu:.1f} s CPU ({each_us:.1f} us each)")

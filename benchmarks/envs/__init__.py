"""Env throughput: the native vector env against the single env and SB3's DummyVecEnv / SubprocVecEnv.

Run from the repository root::

    python -m benchmarks.envs            # ~10 min; writes benchmarks/results/envs.{md,csv}
    python -m benchmarks.envs --single   # ~30 s; the single env alone: benchmarks/results/envs_single.md
    python -m benchmarks.envs --quick    # seconds (sphere, B = 1 and 2, one round; a temporary folder)

For each scenario (the default ``sphere`` and ``stomach``) and batch size B in 1, 16, 64, 256 it
counts env-steps per second of (:mod:`benchmarks.envs.runners`):

* ``single``: one ``gym.make("CavityReach-v0")`` env in a plain loop (B = 1 only);
* ``dummy``: SB3 ``DummyVecEnv`` of B single envs (one process, one physics call per env);
* ``subproc``: SB3 ``SubprocVecEnv`` of 2 single envs, one worker process each (one per core);
* ``native``: :class:`~cavity_env.envs.vector.CavityReachVectorEnv` (one physics call for all B);
* ``native+sb3``: the same through the SB3 adapter (``agents/sb3_vec.py``), what training uses;
* ``native-fast``: the native env with the scene override ``simulation.preset = "fast"`` (semi-implicit
  Euler near its stable step), B >= 64: what a cheaper integrator buys (not the default scene).
* ``native-f32``: the native env with the scene override ``simulation.dtype = "float32"`` (the same RK4
  steps in single precision), B >= 64: what half the bytes and twice the SIMD lanes buy.

Random uniform actions in [-1, 1] (drawn before timing), whole episodes from a fresh reset, so each
timed window contains the autoresets in their true proportion (every env resets once per
``[episode] max_steps`` steps; a reset settles the new goal, ``settle_steps`` physics steps). Each
configuration is built and warmed up (kernel compilation or cache load) first; then ``ROUNDS`` rounds
each time one whole episode of every configuration in turn (:func:`benchmarks.common.interleave`), so
a drift of the shared machine's speed (up to 2x between minutes on the machine these results come
from) touches every configuration alike. The table gives the best round (the least disturbed), the
CSV the median and the CPU time of this process too (SubprocVecEnv's workers are not in it). Compare
ratios within one run.

Memory per env: for in-process configurations the ``tracemalloc`` peak (NumPy reports its buffers to
it) from construction through the first reset and one episode, over B. It counts the env's own
arrays (meshes, models, batches, kernel scratch) and excludes the interpreter, imported libraries and
compiled code, which every process pays once. For ``subproc`` it is the workers' peak RSS
(``VmHWM`` in ``/proc/<pid>/status``) over B: each worker is a whole Python process with its own
libraries, which is the real cost of that design.

The physics ceiling (:mod:`benchmarks.envs.ceiling`): the task's simulators alone at B = 64 (control
substeps plus the reset's settling, per env-step, each in its own precision), timed once per round
beside the envs; the native env cannot beat it, and the gap is the per-step overhead around it. The
profile (:mod:`benchmarks.envs.layer_profile`) splits one native episode's time by layer of the package.

The ``single`` study (:mod:`benchmarks.envs.single`): the single env alone on ``sphere`` and
``stomach``, interleaved rounds of whole episodes, best round, wall and CPU time.
"""

import os

os.environ.setdefault(
    "OPENBLAS_NUM_THREADS", "1"
)  # before NumPy loads: the envs do no BLAS work worth threads

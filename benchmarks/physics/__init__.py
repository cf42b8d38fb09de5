"""Physics speed: the numba kernel against the NumPy reference and MuJoCo, per integrator, mesh and batch.

Run from the repository root::

    python -m benchmarks.physics            # ~10 min; writes benchmarks/results/physics.{md,csv}
    python -m benchmarks.physics --quick    # seconds: 162 vertices, B = 1 and 4; a temporary folder

Icospheres of radius 5 cm (subdivisions 2-5 = 162-10242 vertices), 0.1 kg, the default material of
:class:`~cavity_env.physics.Model`. Times are ``time.perf_counter`` over whole calls, the best (and the
median, in the CSV) of several repeats from the same perturbed start state; the machine is shared and
noisy, so compare ratios taken in this one run. Fixed-step schemes are timed at a step they are stable
at (their cost does not depend on it); the real-time factor is quoted for dt = 1 ms and the table says
whether 1 ms itself is stable. Implicit Euler and the adaptive pair are timed at dt = 1 ms, where their
cost does depend on the step. MuJoCo runs the same mesh (:mod:`benchmarks.common.mujoco_cavity`), one
environment, at the same step; ``data.warning`` is checked for divergence.

Modules: :mod:`~benchmarks.physics.cases` (the meshes, start states and timed runners),
:mod:`~benchmarks.physics.measure` (the grid and the side studies), :mod:`~benchmarks.physics.report`
(the Markdown and CSV), :mod:`~benchmarks.physics.cli` (the command). What contact costs per substep is
its own command, :mod:`benchmarks.physics.contact` (``python -m benchmarks.physics.contact``).
"""

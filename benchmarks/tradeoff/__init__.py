"""Speed against accuracy of every integrator, its stability limit, and the same model in MuJoCo.

Run from the repository root::

    python -m benchmarks.tradeoff            # the full study, ~15 min on 2 cores
    python -m benchmarks.tradeoff --quick    # seconds: a 42-vertex sphere, few points, a temporary folder

For each mesh (icospheres of 162 to 10242 vertices), stiffness, precision, integrator and physics
step it runs two workloads (:mod:`benchmarks.tradeoff.cases`: the paper's press-release and a
CavityReach-like episode with fixed actions), measures the error against a converged RK4 reference on
the same mesh and the cost as wall and CPU time per simulated second (:mod:`benchmarks.tradeoff.runs`,
:mod:`benchmarks.tradeoff.study`). It bisects each integrator's stability limit for several stiffness
and mass values beside the model's ``stable_dt`` estimate (:mod:`benchmarks.tradeoff.limits`), and
runs the same model in MuJoCo (:mod:`benchmarks.common.mujoco_cavity`) in the same process; without
MuJoCo those parts are skipped. The grid is :mod:`benchmarks.tradeoff.grid`. Writes, under ``--out``
(default ``benchmarks/results``): ``tradeoff.csv`` (every run), ``tradeoff.md`` (tables),
``stability_limits.md`` and ``tradeoff_pareto.png`` (:mod:`benchmarks.tradeoff.report`,
:mod:`benchmarks.tradeoff.plot`). Progress goes to stderr; the tables also go to stdout. The same
study with contact (contact stiffness x step x integrator on a tool press) is its own command,
:mod:`benchmarks.tradeoff.contact` (``python -m benchmarks.tradeoff.contact``).
"""

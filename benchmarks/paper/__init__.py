"""The paper's press-release experiment with numbers: every table, CSV and figure in
``benchmarks/press_release/`` and its ``RESULTS.md``.

Run from the repository root::

    python -m benchmarks.paper            # the full reproduction, a few minutes on 2 cores
    python -m benchmarks.paper --quick    # seconds: press_sphere, short runs, no plots; a temporary folder
    .venv/bin/python benchmarks/reproduce_paper.py   # the same as the first (the README's command)

It runs, in-process, ``cavity-env`` commands (:data:`benchmarks.paper.cli.full_commands`) and then
writes ``RESULTS.md`` from the tables they wrote.
"""

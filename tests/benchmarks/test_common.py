"""The benchmarks' shared parts: timing, tables, output folders, the layer profile, the limit bisection."""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest

from benchmarks.common import (
    Stopwatch,
    Timing,
    Trial,
    best_of,
    command_line,
    fmt_count,
    fmt_g,
    fmt_result,
    interleave,
    markdown_table,
    sized_best_of,
    write_csv,
)
from benchmarks.envs.layer_profile import OTHER, layer_of, layer_shares
from benchmarks.tradeoff.limits import bisect_limit


def test_interleave_runs_every_trial_once_per_round_in_turn() -> None:
    """Round r runs trial 0, then 1, ...; prepare before each run (untimed); times are per unit."""
    calls: list[str] = []
    trials = [
        Trial(lambda: calls.append("a"), units=2.0, prepare=lambda: calls.append("prep a")),
        Trial(lambda: calls.append("b")),
    ]
    rounds: list[int] = []
    timings = interleave(trials, 3, after_round=rounds.append)
    assert calls == ["prep a", "a", "b"] * 3 and rounds == [0, 1, 2]
    assert [t.repeats for t in timings] == [3, 3]
    assert all(len(t.walls) == len(t.cpus) == 3 for t in trials)
    assert timings[0].best_s == min(trials[0].walls) and timings[0].best_s <= timings[0].median_s


def test_best_of_divides_by_units_and_rates_invert() -> None:
    """A 20 ms sleep counted as 10 units is about 2 ms per unit; its CPU time is far less."""
    t = best_of(lambda: time.sleep(0.02), 2, units=10)
    assert 0.002 <= t.best_s < 0.02 and t.cpu_s < t.best_s
    assert t.rate == pytest.approx(1.0 / t.best_s) and t.cpu_rate == pytest.approx(1.0 / t.cpu_s)
    empty = Timing.from_samples([], [])
    assert empty.repeats == 0 and math.isnan(empty.best_s)


def test_sized_best_of_grows_the_units_to_the_budget() -> None:
    """After the warm-up (1 unit) the size grows by 4x until a call lasts half the budget."""
    sizes: list[int] = []

    def run(units: int) -> None:
        sizes.append(units)
        time.sleep(1e-4 * units)

    t = sized_best_of(run, budget_s=0.01, repeats=2)
    assert sizes[0] == 1 and sizes[1:4] == [1, 4, 16] and t.repeats == 2
    assert sizes[-2:] == [sizes[-3]] * 2 and 1e-4 <= t.best_s < 1e-3


def test_sized_best_of_takes_a_slow_first_call_as_the_measurement() -> None:
    calls: list[int] = []
    t = sized_best_of(lambda n: calls.append(n), budget_s=1.0, repeats=3, slow_call_s=-1.0)
    assert calls == [1] and t.repeats == 1


def test_stopwatch_sums_its_blocks_even_on_errors() -> None:
    clock = Stopwatch()
    for _ in range(2):
        with clock:
            time.sleep(0.005)
    with pytest.raises(ZeroDivisionError), clock:
        _ = 1 / 0
    assert clock.wall_s >= 0.01 and 0.0 <= clock.cpu_s < clock.wall_s


def test_tables_and_formats(tmp_path: Path) -> None:
    assert markdown_table(("a", "b"), [(1, "x"), (2.5, "")]) == [
        "| a | b |",
        "|---|---|",
        "| 1 | x |",
        "| 2.5 |  |",
    ]
    assert (fmt_g(math.nan), fmt_g(None), fmt_g(1234.5), fmt_g(math.inf), fmt_g(-math.inf)) == (
        "-",
        "-",
        "1.23e+03",
        "inf",
        "-inf",
    )
    assert fmt_result(math.inf) == "diverged" and fmt_result(0.012345, 2) == "0.012"
    assert (fmt_count(12345.6), fmt_count(None), fmt_count(math.nan)) == ("12,346", "-", "-")
    path = write_csv(tmp_path / "t.csv", [{"a": 1.23456, "b": "x"}, {"a": 2.0}], ("a", "b"), decimals=2)
    assert path.read_text().splitlines() == ["a,b", "1.23,x", "2.0,"]


def test_command_line_leaves_out_the_output_folder() -> None:
    argv = ["--quick", "--out", "/tmp/x", "--single", "--out=/tmp/y", "--scenarios", "a b"]
    assert (
        command_line("benchmarks.envs", argv)
        == "python -m benchmarks.envs --quick --single --scenarios 'a b'"
    )


def test_layer_profile_charges_builtins_to_their_callers() -> None:
    """Own time by the layer of the defining file; a builtin's split by what each caller spent in it."""
    physics = ("/x/cavity_env/physics/simulator.py", 10, "advance")
    envs = ("/x/cavity_env/envs/vector.py", 5, "step")
    builtin = ("~", 0, "<method 'reduce' of 'numpy.ufunc' objects>")
    stats = {
        physics: (1, 1, 3.0, 7.0, {envs: (1, 1, 3.0, 7.0)}),
        envs: (1, 1, 1.0, 10.0, {}),
        builtin: (3, 3, 6.0, 6.0, {physics: (1, 1, 4.0, 4.0), envs: (2, 2, 2.0, 2.0)}),
        ("/usr/lib/python3.11/json/__init__.py", 1, "dumps"): (1, 1, 0.0, 0.0, {}),
    }
    shares = layer_shares(stats)
    assert shares == {
        layer_of(physics[0]): pytest.approx(0.7),
        layer_of(envs[0]): pytest.approx(0.3),
    }
    assert layer_of("/venv/lib/numpy/core/fromnumeric.py").startswith("NumPy")
    assert layer_of("/usr/lib/python3.11/json/__init__.py") == OTHER


def test_bisect_limit_brackets_a_threshold() -> None:
    """From either side of the guess, to the relative tolerance; no limit within range gives inf."""
    for guess in (0.2, 5.0):
        lo, hi = bisect_limit(lambda dt: dt > 1.0, guess, rel_tol=0.01)
        assert lo <= 1.0 < hi and hi / lo <= 1.01 + 1e-12
    assert bisect_limit(lambda dt: False, 1.0, max_factor=10.0)[1] == math.inf
    assert bisect_limit(lambda dt: True, 1.0, max_factor=10.0)[0] == 0.0

"""Timing: wall time beside CPU time, best of repeats, interleaved rounds.

The machine these benchmarks run on is shared and its speed drifts (up to 2x between minutes), so a
measurement keeps the best repeat (the least disturbed) beside the median, measures CPU time beside
wall time (for a single-threaded run CPU time is the work itself, whatever else shares the cores),
and configurations to compare run in interleaved rounds: each round times every configuration once,
in turn, so a drift of the machine's speed touches them all alike.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from types import TracebackType

CpuClock = Callable[[], float]
"""A CPU-time clock in seconds."""

PROCESS_CPU: CpuClock = time.process_time
"""CPU time of every thread of this process (numba's parallel threads included)."""

THREAD_CPU: CpuClock = time.thread_time
"""CPU time of the calling thread only: the work of a single-threaded run (a parallel run's other
threads are not in it)."""


@dataclass(frozen=True)
class Timing:
    """Seconds per unit of work over the repeats of one measurement."""

    best_s: float
    """Least wall time per unit, s."""
    median_s: float
    """Median wall time per unit, s."""
    cpu_s: float
    """Least CPU time per unit, s (of the clock the measurement used)."""
    repeats: int
    """Timed repeats behind the figures."""

    @classmethod
    def from_samples(cls, walls: Sequence[float], cpus: Sequence[float]) -> Timing:
        """The figures of per-unit wall and CPU samples."""
        if not walls:
            return cls(math.nan, math.nan, math.nan, 0)
        return cls(min(walls), statistics.median(walls), min(cpus), len(walls))

    @property
    def rate(self) -> float:
        """Units per second of wall time (best repeat)."""
        return 1.0 / self.best_s

    @property
    def median_rate(self) -> float:
        """Units per second of wall time (median repeat)."""
        return 1.0 / self.median_s

    @property
    def cpu_rate(self) -> float:
        """Units per second of CPU time (best repeat)."""
        return 1.0 / self.cpu_s


@dataclass
class Trial:
    """One configuration of an interleaved measurement: each ``run()`` does ``units`` units of work."""

    run: Callable[[], object]
    """The timed work."""
    units: float = 1.0
    """Units of work (steps, env-steps, ...) that one ``run()`` does."""
    prepare: Callable[[], object] | None = None
    """Untimed set-up before each timed ``run()`` (a reset to an episode boundary, say)."""
    walls: list[float] = field(default_factory=list)
    """Wall seconds per unit of each timed run so far."""
    cpus: list[float] = field(default_factory=list)
    """CPU seconds per unit of each timed run so far."""

    def once(self, cpu_clock: CpuClock = PROCESS_CPU) -> None:
        """Prepare, then time one run."""
        if self.prepare is not None:
            self.prepare()
        t0, c0 = time.perf_counter(), cpu_clock()
        self.run()
        self.walls.append((time.perf_counter() - t0) / self.units)
        self.cpus.append((cpu_clock() - c0) / self.units)

    @property
    def timing(self) -> Timing:
        """The figures of the runs so far."""
        return Timing.from_samples(self.walls, self.cpus)


def interleave(
    trials: Sequence[Trial],
    rounds: int,
    *,
    cpu_clock: CpuClock = PROCESS_CPU,
    after_round: Callable[[int], object] | None = None,
) -> list[Timing]:
    """Time ``rounds`` rounds, each running every trial once in turn; the timings in trial order.

    ``after_round(r)`` (r from 0) is called after each round (progress, say).
    """
    for r in range(rounds):
        for trial in trials:
            trial.once(cpu_clock)
        if after_round is not None:
            after_round(r)
    return [t.timing for t in trials]


def best_of(
    run: Callable[[], object], repeats: int = 3, *, units: float = 1.0, cpu_clock: CpuClock = PROCESS_CPU
) -> Timing:
    """``repeats`` timed calls of ``run()`` (which does ``units`` units of work)."""
    return interleave([Trial(run, units)], repeats, cpu_clock=cpu_clock)[0]


def sized_best_of(
    run: Callable[[int], object],
    budget_s: float,
    repeats: int,
    *,
    retry: bool = False,
    slow_call_s: float = 3.0,
    cpu_clock: CpuClock = THREAD_CPU,
    max_units: int = 100_000,
) -> Timing:
    """Per-unit timing of ``run(units)``, sized so that a repeat lasts about ``budget_s``.

    The first call (``run(1)``) warms up (compiles); a very slow one (over ``slow_call_s``; with
    ``retry``: slow twice, as a parallel call can stall while a thread waits for a CPU) is the only
    measurement. The unit count then grows by 4x until a call lasts half the budget, so that one
    stalled call does not size the run, and ``repeats`` calls of that size are timed.
    """
    first = Trial(lambda: run(1))
    for _ in range(2 if retry else 1):
        first.walls.clear()
        first.cpus.clear()
        first.once(cpu_clock)
        if first.walls[0] <= slow_call_s:
            break
    else:
        return first.timing
    units = 1
    while units < max_units:
        t0 = time.perf_counter()
        run(units)
        if time.perf_counter() - t0 >= 0.5 * budget_s:
            break
        units *= 4
    size = units
    return best_of(lambda: run(size), repeats, units=size, cpu_clock=cpu_clock)


class Stopwatch:
    """Wall and CPU seconds summed over the ``with`` blocks it times."""

    def __init__(self, cpu_clock: CpuClock = PROCESS_CPU) -> None:
        self.cpu_clock = cpu_clock
        self.wall_s = 0.0
        """Wall seconds inside the blocks so far."""
        self.cpu_s = 0.0
        """CPU seconds inside the blocks so far."""
        self._start = (0.0, 0.0)

    def __enter__(self) -> Stopwatch:
        self._start = (time.perf_counter(), self.cpu_clock())
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.wall_s += time.perf_counter() - self._start[0]
        self.cpu_s += self.cpu_clock() - self._start[1]

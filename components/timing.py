"""Cumulative wall-clock timers per phase, kept by each component for the benchmarks.

A component owns a :class:`PhaseTimer`; ``with timer("solve"): ...`` adds the elapsed wall time
to that phase (``totals``) and the process CPU time to ``cpu_totals`` (on a shared machine the
CPU time leaves out the time the process waited for a core). Reading them never changes the
simulation.
"""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["PhaseTimer"]


class PhaseTimer:
    """Accumulates seconds per named phase.

    >>> t = PhaseTimer()
    >>> with t("solve"):
    ...     pass
    >>> sorted(t.totals)
    ['solve']
    """

    def __init__(self) -> None:
        self.totals: dict[str, float] = defaultdict(float)
        self.cpu_totals: dict[str, float] = defaultdict(float)

    @contextmanager
    def __call__(self, phase: str) -> Iterator[None]:
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            yield
        finally:
            self.totals[phase] += time.perf_counter() - t0
            self.cpu_totals[phase] += time.process_time() - c0

    def reset(self) -> None:
        self.totals.clear()
        self.cpu_totals.clear()

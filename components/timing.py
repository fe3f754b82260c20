"""Cumulative wall-clock timers per phase, kept by each component for the benchmarks.

A component owns a :class:`PhaseTimer`; ``with timer("solve"): ...`` adds the elapsed time to
that phase. Reading ``timer.totals`` never changes the simulation.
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

    @contextmanager
    def __call__(self, phase: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.totals[phase] += time.perf_counter() - t0

    def reset(self) -> None:
        self.totals.clear()

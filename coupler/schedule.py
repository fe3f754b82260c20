"""Well-pressure schedules p̄(t)."""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["WellSchedule"]


@dataclass(frozen=True, kw_only=True)
class WellSchedule:
    """Ramped well pressure p̄(t) = min(p0 + r t, cap) (seed eq. 35).

    >>> s = WellSchedule(p0=0.0, rate=2e6 / 3600.0 / 3, cap=8e6)
    >>> round(s(3600.0 * 6) / 1e6, 6), s(1e9) / 1e6
    (4.0, 8.0)
    """

    #: pressure at t = 0 [Pa]
    p0: float = 0.0
    #: ramp rate r [Pa/s]
    rate: float = 0.0
    #: maximum pressure [Pa]
    cap: float = math.inf

    def __post_init__(self) -> None:
        for k in ("p0", "rate"):
            if not math.isfinite(getattr(self, k)):
                raise ValueError(f"schedule.{k} = {getattr(self, k)!r}: must be finite")
        if math.isnan(self.cap):
            raise ValueError("schedule.cap must not be NaN")

    def __call__(self, t: float) -> float:
        return min(self.p0 + self.rate * t, self.cap)

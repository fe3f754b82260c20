r"""Error-controlled time stepping and a coupling tolerance tied to the time error.

Backward Euler has local error ``½Δt² p̈``. With the two previous accepted states the
linear predictor ``p* = pⁿ + Δt (pⁿ − pⁿ⁻¹)/Δtₙ₋₁`` differs from the computed ``pⁿ⁺¹`` by
``½Δt(Δt + Δtₙ₋₁) p̈``, so

.. math::

    e_{n+1} = \frac{\Delta t}{\Delta t + \Delta t_{n-1}}\;
              \frac{\lVert p^{n+1} - p^\ast \rVert_\infty}{p_\text{ref}}

estimates the local error relative to a pressure scale ``p_ref``. A step is accepted when
``e ≤ accuracy``; the next step is ``Δt·min(grow, max(shrink, safety·√(accuracy/e)))``
(exponent ½ for a local error of order 2). A rejected step is rolled back with the
components' get/set state and retried smaller. Steps shrink around topology events
(:meth:`AdaptiveStepper.notify_event`) and grow where nothing changes.

The coupling needs no more accuracy than the time discretisation delivers: every step is
coupled to ``rel_tol = coupling_fraction · accuracy`` instead of the fixed tiny tolerance
of the settings, so the iterations stop once the splitting error is a tenth of the time
error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["AdaptiveSettings", "AdaptiveStepper", "StepLog"]


@dataclass(frozen=True, kw_only=True)
class AdaptiveSettings:
    """Targets of the adaptive stepper (all relative to ``p_ref``)."""

    #: accepted local time error per step, relative to p_ref [-]
    accuracy: float = 1e-3
    #: pressure scale [Pa] for the relative error (e.g. the well-pressure cap)
    p_ref: float = 1.0
    dt_min: float = 1e-6
    dt_max: float = math.inf
    safety: float = 0.9
    grow: float = 2.0
    shrink: float = 0.2
    #: coupling tolerance = coupling_fraction × accuracy
    coupling_fraction: float = 0.1
    #: factor applied to Δt after a topology event
    event_shrink: float = 0.25
    max_rejections: int = 20

    def __post_init__(self) -> None:
        checks = {
            "accuracy": 0 < self.accuracy < 1, "p_ref": self.p_ref > 0, "dt_min": self.dt_min > 0,
            "dt_max": self.dt_max >= self.dt_min, "safety": 0 < self.safety <= 1, "grow": self.grow >= 1,
            "shrink": 0 < self.shrink < 1, "coupling_fraction": 0 < self.coupling_fraction <= 1,
            "event_shrink": 0 < self.event_shrink <= 1, "max_rejections": self.max_rejections >= 1,
        }
        for k, ok in checks.items():
            if not ok:
                raise ValueError(f"time.adaptive.{k} = {getattr(self, k)!r} is out of range")


@dataclass
class StepLog:
    """Accepted and rejected steps of an adaptive run."""

    accepted: list[tuple[float, float, float]] = field(default_factory=list)  # (t, dt, error)
    rejected: list[tuple[float, float, float]] = field(default_factory=list)

    @property
    def solves(self) -> int:
        return len(self.accepted) + len(self.rejected)


class AdaptiveStepper:
    """Drives a :class:`coupler.api.Simulation` with error-controlled steps."""

    def __init__(self, sim, settings: AdaptiveSettings, dt0: float) -> None:
        self.sim, self.s = sim, settings
        self.dt = float(np.clip(dt0, settings.dt_min, settings.dt_max))
        self._prev: tuple[np.ndarray, float] | None = None  # (p^{n-1}, Δt_{n-1})
        self.log = StepLog()

    def notify_event(self) -> None:
        """A topology event happened: take the next step smaller."""
        self.dt = max(self.s.dt_min, self.dt * self.s.event_shrink)
        self._prev = None  # the solution is not smooth across the event

    def _error(self, p_new: np.ndarray, p_n: np.ndarray, dt: float) -> float:
        if self._prev is None:
            return 0.0
        p_old, dt_old = self._prev
        pred = p_n + dt * (p_n - p_old) / dt_old
        return float(dt / (dt + dt_old) * np.max(np.abs(p_new - pred)) / self.s.p_ref)

    def step(self, t_end: float) -> float:
        """Take one accepted step (not past ``t_end``); returns its Δt."""
        sim, s = self.sim, self.s
        rel_tol = s.coupling_fraction * s.accuracy
        for _ in range(s.max_rejections + 1):
            dt = min(self.dt, t_end - sim.time)
            saved = (sim.flow.get_state(), sim.mechanics.get_state())
            p_n = sim.flow.get("pressure")
            t0 = sim.time
            sim.step(dt, rel_tol=rel_tol)
            err = self._error(sim.field("pressure"), p_n, dt)
            if self._prev is None:
                fac = 1.0  # no estimate yet: keep the step
            elif err == 0:
                fac = s.grow
            else:
                fac = min(s.grow, max(s.shrink, s.safety * math.sqrt(s.accuracy / err)))
            if err <= s.accuracy or dt <= s.dt_min * (1 + 1e-12):
                self.log.accepted.append((sim.time, dt, err))
                self._prev = (p_n, dt)
                self.dt = float(np.clip(dt * fac, s.dt_min, s.dt_max))
                return dt
            self.log.rejected.append((t0 + dt, dt, err))
            sim.flow.set_state(saved[0])
            sim.mechanics.set_state(saved[1])
            sim.time = t0
            sim.reports.pop()
            self.dt = max(s.dt_min, dt * fac)
        raise RuntimeError(f"adaptive stepping: {s.max_rejections} rejections in a row at t = {sim.time!r} s")

    def run(self, t_end: float, on_step=None, report_times=()) -> StepLog:
        """Step to ``t_end``, landing exactly on every ``report_times`` entry.

        ``on_step(sim, report)`` is called after every accepted step; a true return value
        signals a topology event (the next step is taken smaller).
        """
        stops = sorted({float(t) for t in report_times if self.sim.time < t < t_end} | {float(t_end)})
        for stop in stops:
            while self.sim.time < stop - 1e-12 * max(1.0, abs(stop)):
                self.step(stop)
                if on_step is not None and on_step(self.sim, self.sim.reports[-1]):
                    self.notify_event()
        return self.log

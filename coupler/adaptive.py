r"""Error-controlled time stepping and a coupling tolerance tied to the time error.

Backward Euler has local error ``½Δt² p̈``. With the two previous accepted states the
linear predictor ``p* = pⁿ + Δt (pⁿ − pⁿ⁻¹)/Δtₙ₋₁`` differs from the computed ``pⁿ⁺¹`` by
``½Δt(Δt + Δtₙ₋₁) p̈``, so

.. math::

    e_{n+1} = \frac{\Delta t}{\Delta t + \Delta t_{n-1}}\;
              \frac{\lVert p^{n+1} - p^\ast \rVert_\infty}{p_\text{ref}}

estimates the local error relative to a pressure scale ``p_ref``. A step is accepted when
``e ≤ accuracy``; the next step is ``Δt·min(grow, max(shrink, safety·√(accuracy/e)))``
(exponent ½ for a local error of order 2). A rejected step is rolled back through the
driver (the components' get/set state, and the topology controller in the scene runner)
and retried smaller. Steps shrink after topology events (to no less than ``event_dt``) and
grow where nothing changes (after an event the next step is max(event_dt, event_shrink·Δt),
so while every step has an event the steps are ``event_dt``); a driver may also reject a
step that crossed an event so that the event is crossed closely (:class:`Verdict`). With
a topology controller (:func:`topology_verdict`) that rejection happens *before* the
controller nucleates anything: its read-only forecast says whether, and where inside the
step, the first nucleation would happen, and the step is retaken to end half an event
step after it; a step that has nucleated is kept, so no nucleation is ever computed twice.

The coupling needs no more accuracy than the time discretisation delivers. Every step is
coupled to

.. math::

    \text{rel\_tol} = \max\bigl(\text{coupling\_floor},\;
                      \text{coupling\_fraction}\cdot\min(\text{accuracy}, \hat e)\bigr),

where ``ê = e_n (Δt/Δt_n)²`` is the local error predicted for the step about to be taken
from the last accepted one (``accuracy`` while there is no estimate yet), so the
iterations stop once the splitting error is a tenth of the expected time error, and never
ask for more than the fixed setting ``coupling_floor``.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np

__all__ = ["AdaptiveSettings", "AdaptiveStepper", "Driver", "SimulationDriver", "StepLog", "Verdict",
           "topology_verdict"]


@dataclass(frozen=True, kw_only=True)
class AdaptiveSettings:
    """Targets of the adaptive stepper (errors relative to ``p_ref``; times in s).

    >>> AdaptiveSettings(accuracy=1e-3, p_ref=8e6).coupling_fraction
    0.1
    """

    #: accepted local time error per step, relative to p_ref [-]
    accuracy: float = 1e-3
    #: pressure scale [Pa] for the relative error (e.g. the well-pressure cap); None: the
    #: largest |p| after the first step
    p_ref: float | None = 1.0
    #: smallest step [s]; a step this small is accepted whatever its error
    dt_min: float = 1e-6
    #: largest step [s]
    dt_max: float = math.inf
    safety: float = 0.9
    grow: float = 2.0
    shrink: float = 0.2
    #: coupling tolerance = coupling_fraction × the predicted local time error [-]
    coupling_fraction: float = 0.1
    #: the coupling tolerance never goes below this [-]
    coupling_floor: float = 0.0
    #: factor applied to Δt after a topology event [-]
    event_shrink: float = 0.25
    #: steps after an event never shrink below this, and a driver may ask for it across an
    #: event [s]; None: dt_min
    event_dt: float | None = None
    max_rejections: int = 20

    def __post_init__(self) -> None:
        checks = {
            "accuracy": (0 < self.accuracy < 1, "in (0, 1)"),
            "p_ref": (self.p_ref is None or (math.isfinite(self.p_ref) and self.p_ref > 0), "finite and > 0"),
            "dt_min": (math.isfinite(self.dt_min) and self.dt_min > 0, "finite and > 0"),
            "dt_max": (self.dt_max >= self.dt_min, f">= dt_min = {self.dt_min!r}"),
            "safety": (0 < self.safety <= 1, "in (0, 1]"),
            "grow": (self.grow >= 1, ">= 1"),
            "shrink": (0 < self.shrink < 1, "in (0, 1)"),
            "coupling_fraction": (0 < self.coupling_fraction <= 1, "in (0, 1]"),
            "coupling_floor": (0 <= self.coupling_floor < 1, "in [0, 1)"),
            "event_shrink": (0 < self.event_shrink <= 1, "in (0, 1]"),
            "event_dt": (self.event_dt is None or self.dt_min <= self.event_dt <= self.dt_max,
                         f"in [dt_min, dt_max] = [{self.dt_min!r}, {self.dt_max!r}]"),
            "max_rejections": (isinstance(self.max_rejections, int) and self.max_rejections >= 1, ">= 1"),
        }
        for k, (ok, allowed) in checks.items():
            if not ok:
                raise ValueError(f"time.adaptive.{k} = {getattr(self, k)!r} is out of range: must be {allowed}")

    @property
    def event_step(self) -> float:
        """Δt across and after topology events [s]."""
        return self.dt_min if self.event_dt is None else self.event_dt


@dataclass
class StepLog:
    """Accepted and rejected steps of an adaptive run, and the coupling work of all of them."""

    accepted: list[tuple[float, float, float]] = field(default_factory=list)  # (t, dt, error)
    #: (t, dt, error, reason): reason "error" (estimate above accuracy) or "event"
    rejected: list[tuple[float, float, float, str]] = field(default_factory=list)
    #: coupling iterations of every coupled step, rejected ones included
    iterations: int = 0

    @property
    def solves(self) -> int:
        """Coupled steps taken, rejected ones included."""
        return len(self.accepted) + len(self.rejected)


@dataclass(frozen=True)
class Verdict:
    """What the driver says about a step whose time error was accepted.

    ``events``: what happened after the step (topology events); a non-empty list shrinks
    the next step. ``retry_dt``: reject the step and retry with this Δt (an event was
    crossed by too large a step). ``cap_dt`` / ``cap_window``: after the retry, no step that
    starts in the window ``[from, until)`` is larger than ``cap_dt``, and a step that starts
    before it ends at ``from`` at the latest (or is ``cap_dt``).
    """

    events: tuple[Any, ...] = ()
    retry_dt: float | None = None
    cap_dt: float | None = None
    cap_window: tuple[float, float] = (math.inf, -math.inf)


class Driver(Protocol):
    """What the stepper needs from a run: the simulation to step, rollback, and a verdict."""

    @property
    def sim(self) -> Any: ...

    def save(self) -> Any: ...

    def restore(self, point: Any) -> None: ...

    def after_step(self, report: Any) -> Verdict: ...


class SimulationDriver:
    """Driver of a bare :class:`coupler.api.Simulation`; ``on_step(sim, report)`` true = an event."""

    def __init__(self, sim: Any, on_step: Callable[[Any, Any], bool | None] | None = None) -> None:
        self.sim = sim
        self.on_step = on_step

    def save(self) -> Any:
        return save_simulation(self.sim)

    def restore(self, point: Any) -> None:
        restore_simulation(self.sim, point)

    def after_step(self, report: Any) -> Verdict:
        hit = self.on_step is not None and self.on_step(self.sim, report)
        return Verdict(events=(True,) if hit else ())


def topology_verdict(controller: Any, report: Any, settings: AdaptiveSettings | None,
                     nucleate: Callable[[], tuple[Any, ...]]) -> Verdict:
    """Verdict on an accepted step of a run with a topology controller; ``nucleate()`` runs it.

    Before the first nucleation a step larger than ``event_dt`` first asks the controller's
    read-only :meth:`~topology.controller.TopologyController.nucleation_forecast` whether it
    would nucleate. If it would, and its onset t_c lies more than an event step before the
    end, the step is rejected *before* anything nucleates and retaken to end at
    ``t_c + event_dt/2`` (the onset crossed by half an event step, the p_c resolution the
    accuracy asks for; no step starting in the next two event steps is larger than
    ``event_dt``). Otherwise the controller runs and its events are kept: a step that has
    nucleated is never rolled back for its events, so no nucleation is computed twice.

    A controller without a forecast is asked after it nucleated: then the step is rolled
    back with its nucleations and retaken the same way (or by ``event_shrink``·Δt if the
    onset was not located inside the step).
    """
    ev = None if settings is None else settings.event_step
    first = (ev is not None and report.dt > ev * (1 + 1e-9)
             and getattr(controller, "critical_pressure", 1.0) is None)
    forecast = getattr(controller, "nucleation_forecast", None)
    if first and forecast is not None:
        f = forecast()
        if f is not None and report.time - f.time > ev:  # crossed by more than an event step
            return _land_after(report, f.time, ev)
        return Verdict(events=nucleate())
    events = nucleate()
    if not (first and getattr(controller, "critical_pressure", None) is not None):
        return Verdict(events=events)
    t_c = float(getattr(controller, "nucleation_time", None) or report.time)
    if report.time - t_c > ev:
        return replace(_land_after(report, t_c, ev), events=events)
    if t_c >= report.time - 1e-9 * report.dt:  # not located inside the step: shrink it
        return Verdict(events=events, retry_dt=max(ev, settings.event_shrink * report.dt))
    return Verdict(events=events)


def _land_after(report: Any, t_c: float, ev: float) -> Verdict:
    """Retake the step to end at ``t_c + ev/2``; steps in the two event steps after are ≤ ev."""
    t0 = report.time - report.dt
    land = max(t_c + 0.5 * ev, t0 + ev)
    return Verdict(retry_dt=land - t0, cap_dt=ev, cap_window=(land, land + 2 * ev))


def save_simulation(sim: Any) -> dict[str, Any]:
    """Rollback point of a simulation: component states, time, reports, acceleration history."""
    return {"flow": sim.flow.get_state(), "mechanics": sim.mechanics.get_state(), "time": float(sim.time),
            "n_reports": len(sim.reports), "acc": copy.deepcopy(getattr(sim.coupler, "acc", None))}


def restore_simulation(sim: Any, point: dict[str, Any]) -> None:
    """Put a simulation back to a :func:`save_simulation` point."""
    sim.flow.set_state(point["flow"])
    sim.mechanics.set_state(point["mechanics"])
    sim.time = point["time"]
    del sim.reports[point["n_reports"]:]
    if point["acc"] is not None:
        sim.coupler.acc = copy.deepcopy(point["acc"])


@dataclass
class _State:
    """Everything of the stepper that evolves (deep-copied by get/set state)."""

    dt: float
    prev: tuple[np.ndarray, float] | None = None  # (p^{n-1}, Δt_{n-1})
    last: tuple[float, float] | None = None  # (error, Δt) of the last accepted step
    p_ref: float | None = None
    cap_dt: float | None = None
    cap_window: tuple[float, float] = (math.inf, -math.inf)
    log: StepLog = field(default_factory=StepLog)


class AdaptiveStepper:
    """Error-controlled steps through a :class:`Driver` (see the module docstring).

    ``AdaptiveStepper(sim, settings, dt0)`` drives a bare simulation; pass ``driver`` to
    add rollback of more than the components (the scene runner's topology controller).
    """

    def __init__(self, sim: Any, settings: AdaptiveSettings, dt0: float, *, driver: Driver | None = None) -> None:
        self.s = settings
        self.driver: Driver = driver if driver is not None else SimulationDriver(sim)
        self.state = _State(dt=float(np.clip(dt0, settings.dt_min, settings.dt_max)), p_ref=settings.p_ref)

    # -- state ------------------------------------------------------------------------------
    @property
    def sim(self) -> Any:
        return self.driver.sim

    @property
    def log(self) -> StepLog:
        return self.state.log

    @property
    def dt(self) -> float:
        """The next step proposed [s]."""
        return self.state.dt

    def get_state(self) -> _State:
        """A deep copy of the stepper's evolving state (for checkpoints)."""
        return copy.deepcopy(self.state)

    def set_state(self, state: _State) -> None:
        self.state = copy.deepcopy(state)

    # -- control ----------------------------------------------------------------------------
    def notify_event(self) -> None:
        """A topology event happened: the next step is ``max(event_dt, event_shrink·Δt)``.

        A large step shrinks; a step below ``event_dt`` (cut by the error control as the
        crack filled) comes back to it, so steps with an event in each are ``event_dt``.
        """
        st, s = self.state, self.s
        st.dt = min(s.dt_max, max(s.event_step, st.dt * s.event_shrink))
        st.prev = None  # the solution is not smooth across the event
        st.last = None

    def coupling_tolerance(self, dt: float) -> float:
        """rel_tol of the step about to be taken with size ``dt``."""
        s, last = self.s, self.state.last
        expected = s.accuracy if last is None else min(s.accuracy, last[0] * (dt / last[1]) ** 2)
        return max(s.coupling_floor, s.coupling_fraction * expected)

    def _error(self, p_new: np.ndarray, p_n: np.ndarray, dt: float) -> float:
        prev = self.state.prev
        if prev is None or prev[0].shape != p_n.shape or p_new.shape != p_n.shape:
            return 0.0  # no estimate yet (first step, after an event or a mesh change)
        p_old, dt_old = prev
        pred = p_n + dt * (p_n - p_old) / dt_old
        return float(dt / (dt + dt_old) * np.max(np.abs(p_new - pred)) / self._p_ref(p_new))

    def _p_ref(self, p: np.ndarray) -> float:
        if self.state.p_ref is None:
            self.state.p_ref = float(np.max(np.abs(p))) or 1.0
        return self.state.p_ref

    def _factor(self, err: float) -> float:
        s = self.s
        if self.state.prev is None:
            return 1.0  # no estimate yet: keep the step
        if err == 0:
            return s.grow
        return min(s.grow, max(s.shrink, s.safety * math.sqrt(s.accuracy / err)))

    def _proposal(self, stop: float, t: float) -> float:
        st = self.state
        dt = min(st.dt, stop - t)
        lo, hi = st.cap_window
        if st.cap_dt is not None and t < hi:
            dt = min(dt, st.cap_dt) if t >= lo else min(dt, max(lo - t, st.cap_dt))
        return dt

    # -- stepping ---------------------------------------------------------------------------
    def step(self, t_end: float) -> tuple[Any, Verdict]:
        """Take one accepted step (not past ``t_end``); returns its report and verdict."""
        s, st = self.s, self.state
        for _ in range(s.max_rejections + 1):
            sim = self.driver.sim
            t0 = float(sim.time)
            dt = self._proposal(t_end, t0)
            point = self.driver.save()
            p_n = sim.field("pressure")
            report = sim.step(dt, rel_tol=self.coupling_tolerance(dt))
            st.log.iterations += int(report.iterations)
            err = self._error(sim.field("pressure"), p_n, dt)
            fac = self._factor(err)
            at_min = dt <= s.dt_min * (1 + 1e-12)
            if err > s.accuracy and not at_min:
                self._reject(point, t0, dt, err, "error", max(s.dt_min, dt * fac))
                continue
            verdict = self.driver.after_step(report)
            if verdict.retry_dt is not None and verdict.retry_dt < dt and not at_min:
                self._reject(point, t0, dt, err, "event", max(s.dt_min, verdict.retry_dt))
                st.cap_dt, st.cap_window = verdict.cap_dt, verdict.cap_window
                continue
            self._accept(p_n, dt, err, fac, verdict)
            return report, verdict
        raise RuntimeError(f"adaptive stepping: {s.max_rejections} rejections in a row at t = {self.sim.time!r} s "
                           f"(last Δt = {st.dt!r} s); raise time.dt_min or time.accuracy")

    def _reject(self, point: Any, t0: float, dt: float, err: float, reason: str, retry: float) -> None:
        self.state.log.rejected.append((t0 + dt, dt, err, reason))
        self.driver.restore(point)
        self.state.dt = retry

    def _accept(self, p_n: np.ndarray, dt: float, err: float, fac: float, verdict: Verdict) -> None:
        st, s = self.state, self.s
        st.log.accepted.append((float(self.driver.sim.time), dt, err))
        st.prev = (p_n, dt)
        st.last = (err, dt) if err > 0 else None
        st.dt = float(np.clip(dt * fac, s.dt_min, s.dt_max))
        if verdict.events:
            self.notify_event()

    def run(self, t_end: float, on_step: Callable[[Any, Any], bool | None] | None = None,
            report_times: Any = ()) -> StepLog:
        """Step to ``t_end``, landing exactly on every ``report_times`` entry.

        ``on_step(sim, report)`` is called after every step whose time error is accepted; a
        true return value signals a topology event (the next step is taken smaller).
        """
        if on_step is not None:
            self.driver = SimulationDriver(self.sim, on_step)
        for stop in stops_between(self.sim.time, t_end, report_times):
            while not reached(self.sim.time, stop):
                self.step(stop)
        return self.log


def stops_between(t: float, t_end: float, times: Any) -> list[float]:
    """The sorted report times strictly between ``t`` and ``t_end``, then ``t_end``.

    >>> stops_between(0.0, 10.0, [5, 20, 0, 5.0])
    [5.0, 10.0]
    """
    return sorted({float(x) for x in times if t < x < t_end} | {float(t_end)})


def reached(t: float, stop: float) -> bool:
    """``t`` is at ``stop`` up to round-off."""
    return t >= stop - 1e-12 * max(1.0, abs(stop))

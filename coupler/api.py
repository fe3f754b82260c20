"""Python API for scripted coupled runs: build components and a coupler, step, read fields.

Examples
--------
>>> from components.mesh import rectangle
>>> from components.materials import PoroMaterial
>>> from components.mechanics import Fixed, Roller, Traction, MechanicsParams
>>> from components.flow import FlowParams
>>> d = rectangle(0.1, 1.0, 0.1)
>>> mat = PoroMaterial.uniform(d.n_cells, E=1e8, nu=0.25, alpha=1.0, biot_modulus=1e9,
...                            permeability=1e-13, viscosity=1e-3)
>>> mech = MechanicsParams(boundary_conditions=(
...     Fixed(boundary="bottom"), Roller(boundary="left"), Roller(boundary="right"),
...     Traction(boundary="top", traction=(0.0, -1e5))))
>>> sim = Simulation.build(d, mat, mech, FlowParams(drained=("top",)))
>>> reports = sim.run(dt=1.0, n_steps=3)
>>> [r.converged for r in reports], sim.field("pressure").shape == (d.n_nodes,)
([True, True, True], True)
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from components.flow import FlowParams, FlowSolver
from components.interface import Causality, Component
from components.materials import PoroMaterial
from components.mechanics import MechanicsParams, MechanicsSolver
from components.mesh import Domain

from .adaptive import AdaptiveSettings, AdaptiveStepper, StepLog
from .fixed_stress import SplitCoupler
from .monolithic import MonolithicCoupler
from .schedule import WellSchedule
from .settings import CouplingSettings, StepReport

__all__ = ["Simulation", "make_coupler"]


def make_coupler(mechanics: Component, flow: Component, settings: CouplingSettings,
                 material: PoroMaterial | None = None):
    """The coupler the settings ask for (monolithic, or one of the iterative splits)."""
    if settings.scheme == "monolithic":
        return MonolithicCoupler(mechanics, flow, settings)  # type: ignore[arg-type]
    und = None
    if settings.scheme == "undrained":
        if material is None or not np.all(np.isfinite(material.biot_modulus)):
            raise ValueError("coupling.scheme = 'undrained' needs a finite material.biot_modulus")
        und = material.alpha**2 * material.biot_modulus
    return SplitCoupler(mechanics, flow, settings, undrained_modulus=und)


def _set_cell_inputs(components: Sequence[Component], fields: Mapping[str, NDArray[np.float64]]) -> None:
    for name, value in fields.items():
        targets = [c for c in components if name in c.variables]
        if not targets:
            raise KeyError(f"no cell input '{name}'")
        for c in targets:
            c.set(name, value)


@dataclass
class Simulation:
    """Components, coupler and schedule of one coupled run."""

    domain: Domain
    material: PoroMaterial
    mechanics: Component
    flow: Component
    coupler: SplitCoupler | MonolithicCoupler
    schedule: WellSchedule = field(default_factory=WellSchedule)
    time: float = 0.0
    reports: list[StepReport] = field(default_factory=list)

    @classmethod
    def build(cls, domain: Domain, material: PoroMaterial, mech: MechanicsParams,
              flow: FlowParams, coupling: CouplingSettings | None = None, *,
              schedule: WellSchedule | None = None,
              initial_pressure: NDArray[np.float64] | float = 0.0,
              cell_inputs: Mapping[str, NDArray[np.float64]] | None = None,
              start_time: float = 0.0) -> Simulation:
        """Build in-process components and a coupler, and initialise them.

        ``cell_inputs`` (stiffness_factor, biot_alpha, permeability) are set on both
        components *before* the coupler initialises, so the initial σ̄ sees them.
        """
        coupling = coupling or CouplingSettings()
        m = MechanicsSolver(domain, material, mech)
        f = FlowSolver(domain, material, flow)
        f.set("initial_pressure", initial_pressure)
        _set_cell_inputs((m, f), cell_inputs or {})
        c = make_coupler(m, f, coupling, material)
        c.initialize(start_time)
        return cls(domain=domain, material=material, mechanics=m, flow=f, coupler=c,
                   schedule=schedule or WellSchedule(), time=start_time)

    def step(self, dt: float, *, rel_tol: float | None = None) -> StepReport:
        """One coupled step of size ``dt``; the well pressure is p̄(t + dt)."""
        r = self.coupler.step(self.time, dt, well_pressure=self.schedule(self.time + dt), rel_tol=rel_tol)
        self.time = r.time
        self.reports.append(r)
        return r

    def discard_factorizations(self) -> None:
        """Drop the factorisations that low-rank updates have changed (the monolithic block, the
        mechanics), so that the next step factorises afresh, as a run resumed from this state does:
        an updated factor equals a fresh one to rounding only. Components that keep none (FMUs)
        are left alone."""
        for part in (self.coupler, self.mechanics):
            discard = getattr(part, "discard_factorizations", None)
            if discard is not None:
                discard()

    def run(self, *, dt: float | None = None, n_steps: int | None = None,
            times: Sequence[float] | None = None,
            on_step: Callable[[Simulation, StepReport], None] | None = None) -> list[StepReport]:
        """Run ``n_steps`` of size ``dt``, or up to each of the increasing ``times``."""
        if times is None:
            if dt is None or n_steps is None:
                raise ValueError("run: give dt and n_steps, or times")
            times = [self.time + dt * (i + 1) for i in range(n_steps)]
        out = []
        for t_next in times:
            if t_next <= self.time:
                raise ValueError(f"run: times must increase; {t_next!r} <= {self.time!r}")
            r = self.step(t_next - self.time)
            out.append(r)
            if on_step is not None:
                on_step(self, r)
        return out

    def field(self, name: str) -> NDArray[np.float64]:
        """An output of either component by name (inputs only if no component outputs it)."""
        comps = (self.flow, self.mechanics)
        for c in comps:
            v = c.variables.get(name)
            if v is not None and v.causality is Causality.OUTPUT:
                return c.get(name)
        for c in comps:
            if name in c.variables:
                return c.get(name)
        raise KeyError(f"no field '{name}' in flow or mechanics")

    def set_cell_inputs(self, **fields: NDArray[np.float64]) -> None:
        """Write per-cell inputs (stiffness_factor, biot_alpha, permeability) to both."""
        _set_cell_inputs((self.flow, self.mechanics), fields)

    def run_adaptive(self, t_end: float, settings: AdaptiveSettings, *, dt0: float,
                     on_step: Callable[[Simulation, StepReport], bool | None] | None = None,
                     report_times: Sequence[float] = ()) -> StepLog:
        """Error-controlled steps to ``t_end`` through ``report_times`` (see :mod:`coupler.adaptive`)."""
        return AdaptiveStepper(self, settings, dt0).run(t_end, on_step=on_step, report_times=report_times)

    @property
    def iterations(self) -> list[int]:
        return [r.iterations for r in self.reports]

r"""Quasi-static, mechanics-only driver for the topology controller (Griffith and orientation tests).

The coupled Biot path (:class:`coupler.api.Simulation`) is the production path. For the
Griffith calibration and the orientation tests we use the *drained quasi-static limit* in
which the pressure field is prescribed instead of solved:

* ``pressure_mode = "damage"`` (default): p = p̄(t) at the vertices of damaged cells, 0
  elsewhere: the crack is filled with fluid at the well pressure, the rock matrix is not
  (impermeable-matrix limit, the setting of Sneddon/Griffith, physics.md §3.4);
* ``pressure_mode = "uniform"``: p = p̄(t) everywhere (drained equilibrium).

The pressure shape is taken from the damage at the *start* of each step, so damage
nucleated at frozen pressure is pressurised at the next increment (a one-step fluid lag,
as in the coupled path where the flow fills new damage during the next step).

The object offers the part of the Simulation surface the controller uses (``mechanics``,
``flow = None``, ``domain``, ``material``, ``schedule``, ``time``, ``step``, ``run``,
``field``, ``set_cell_inputs``). Each step is one linear mechanics solve, so the state is
exactly affine in p̄ within a step and the critical pressure located from the quadratic
dependence of the topological derivative is exact.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from components.materials import PoroMaterial
from components.mechanics import MechanicsParams, MechanicsSolver
from components.mesh import Domain
from coupler.schedule import WellSchedule

__all__ = ["QuasiStaticSimulation"]

Array = NDArray[np.float64]


@dataclass
class QuasiStaticSimulation:
    """Mechanics under a prescribed pressure p̄(t)·shape, stepped quasi-statically.

    Examples
    --------
    >>> from components.mesh import rectangle
    >>> from components.mechanics import Fixed
    >>> d = rectangle(1.0, 1.0, 0.25)
    >>> mat = PoroMaterial.uniform(d.n_cells, E=1e9, nu=0.25, alpha=1.0, biot_modulus=np.inf,
    ...                            permeability=1e-15, viscosity=1e-3)
    >>> sim = QuasiStaticSimulation.build(d, mat, MechanicsParams(boundary_conditions=(
    ...     Fixed(boundary="bottom"),)), WellSchedule(rate=1.0), pressure_mode="uniform")
    >>> _ = sim.step(2.0); float(sim.field("pressure").max())
    2.0
    """

    domain: Domain
    material: PoroMaterial
    mechanics: MechanicsSolver
    mechanics_params: MechanicsParams
    schedule: WellSchedule
    pressure_mode: Literal["damage", "uniform"] = "damage"
    time: float = 0.0
    reports: list[float] = field(default_factory=list)
    flow: None = None

    @classmethod
    def build(cls, domain: Domain, material: PoroMaterial, mech: MechanicsParams, schedule: WellSchedule, *,
              pressure_mode: Literal["damage", "uniform"] = "damage", start_time: float = 0.0,
              cell_inputs: Mapping[str, Array] | None = None) -> QuasiStaticSimulation:
        """Build the mechanics, set the cell inputs and equilibrate at ``start_time``."""
        if pressure_mode not in ("damage", "uniform"):
            raise ValueError(f"pressure_mode = {pressure_mode!r}: allowed 'damage', 'uniform'")
        mech = replace(mech, equilibrate_at_start=True)
        m = MechanicsSolver(domain, material, mech)
        sim = cls(domain=domain, material=material, mechanics=m, mechanics_params=mech, schedule=schedule,
                  pressure_mode=pressure_mode, time=float(start_time))
        for k, v in (cell_inputs or {}).items():
            if k in m.variables:
                m.set(k, v)
        m.set("pressure", sim.pressure_field(start_time))
        m.setup(start_time)
        return sim

    def pressure_shape(self) -> Array:
        """Nodal weights of p̄: 1 on damaged cells' vertices (or everywhere), else 0."""
        if self.pressure_mode == "uniform":
            return np.ones(self.domain.n_nodes)
        dmg = self.mechanics.get("stiffness_factor") < 1.0
        w = np.zeros(self.domain.n_nodes)
        w[np.unique(self.domain.mesh.t[:, dmg])] = 1.0
        return w

    def pressure_field(self, t: float) -> Array:
        return self.schedule(t) * self.pressure_shape()

    def step(self, dt: float) -> float:
        """One quasi-static increment to ``time + dt``; returns the new time."""
        t1 = self.time + dt
        self.mechanics.set("pressure", self.pressure_field(t1))
        self.mechanics.do_step(self.time, dt)
        self.time = t1
        self.reports.append(t1)
        return t1

    def run(self, *, times: Sequence[float],
            on_step: Callable[[QuasiStaticSimulation, float], None] | None = None) -> None:
        """Step to each of the increasing ``times``; ``on_step(sim, time)`` after each."""
        for t in times:
            self.step(t - self.time)
            if on_step is not None:
                on_step(self, t)

    def field(self, name: str) -> Array:
        """A mechanics output or input by name (``pressure`` is the prescribed one)."""
        return self.mechanics.get(name)

    def set_cell_inputs(self, **fields: Array) -> None:
        """Write per-cell inputs; ``permeability`` has no effect here (no flow)."""
        for name, value in fields.items():
            if name in self.mechanics.variables:
                self.mechanics.set(name, value)
            elif name != "permeability":
                raise KeyError(f"no cell input '{name}'")

    def rebuilt(self, *, domain: Domain, material: PoroMaterial, mechanics_params: MechanicsParams,
                cell_inputs: Mapping[str, Array], pressure: Array, time: float) -> QuasiStaticSimulation:
        """The same driver on another mesh, equilibrated at frozen ``pressure``."""
        mech = replace(mechanics_params, equilibrate_at_start=True)
        m = MechanicsSolver(domain, material, mech)
        for k, v in cell_inputs.items():
            if k in m.variables:
                m.set(k, v)
        m.set("pressure", pressure)
        m.setup(time)
        return QuasiStaticSimulation(domain=domain, material=material, mechanics=m, mechanics_params=mech,
                                     schedule=self.schedule, pressure_mode=self.pressure_mode, time=float(time),
                                     reports=list(self.reports))

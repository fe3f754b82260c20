r"""Pressurised straight crack (Sneddon/Griffith) set-ups for calibrating and checking the controller.

A straight fault of half-length a and width δ (a stadium: cells within δ/2 of the segment,
so the band ends in a smooth notch of radius δ/2) is centred in a square of side
``domain_factor``·a with clamped sides (far enough that K_I = p√(πa) to ≈1 %). The mesh is
graded from the far field to ``h_band`` along the fault and ``h_tip`` within 3δ of the tips.

The loading is the drained quasi-static limit of :mod:`topology.quasistatic`: the fault
(and later every damaged cell) holds the well pressure p̄(t) = rate·t, the matrix none.
Critical pressures are compared with p_c = √(E′G_c/(πa)) from :mod:`components.exact`.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from components.exact import griffith_critical_pressure
from components.materials import PoroMaterial
from components.mechanics import Fixed, MechanicsParams
from components.mesh import Domain, RefinementZone, rectangle
from coupler.schedule import WellSchedule

from .controller import CALIBRATION_C, RefinementSettings, TopologyController, TopologySettings, fault_mask
from .quasistatic import QuasiStaticSimulation

__all__ = ["CrackCase", "crack_domain", "critical_pressure", "pressurized_crack", "segment_distance"]


def segment_distance(x: NDArray[np.float64], *, center=(0.0, 0.0), half_length: float,
                     angle_deg: float = 0.0) -> NDArray[np.float64]:
    """Distance of points ``x`` (2, n) to a segment of half-length ``half_length`` [m].

    >>> float(segment_distance(np.array([[2.0], [0.0]]), half_length=1.0)[0])
    1.0
    """
    th = math.radians(angle_deg)
    dx, dy = x[0] - center[0], x[1] - center[1]
    along = math.cos(th) * dx + math.sin(th) * dy
    across = -math.sin(th) * dx + math.cos(th) * dy
    return np.hypot(along - np.clip(along, -half_length, half_length), across)


def crack_domain(a: float, delta: float, *, h_tip: float, h_band: float | None = None,
                 domain_factor: float = 80.0, angle_deg: float = 0.0, center=(0.0, 0.0),
                 extra_zones: tuple[RefinementZone, ...] = ()) -> Domain:
    """Square domain of side ``domain_factor``·a graded toward a centred fault.

    >>> d = crack_domain(0.4, 0.025, h_tip=0.025 / 4, domain_factor=20)
    >>> bool(d.h_cells().min() <= 0.025 / 4)
    True
    """
    L = domain_factor * a
    h_band = h_band or h_tip
    h0 = L / 20.0

    def near(r: float):
        return lambda x: segment_distance(x, center=center, half_length=a, angle_deg=angle_deg) < r

    zones = []
    h = h0
    while h / 2 > h_band * 1.01:
        h /= 2
        zones.append(RefinementZone(contains=near(6 * h), size=h))
    zones.append(RefinementZone(contains=near(delta), size=h_band))
    th = math.radians(angle_deg)
    tips = [(center[0] + s * a * math.cos(th), center[1] + s * a * math.sin(th)) for s in (-1, 1)]

    def at_tips(x):
        return np.min([np.hypot(x[0] - tx, x[1] - ty) for tx, ty in tips], axis=0) < 3 * delta

    zones.append(RefinementZone(contains=at_tips, size=h_tip))
    zones.extend(extra_zones)
    return rectangle(L, L, h0, origin=(center[0] - L / 2, center[1] - L / 2), zones=zones)


@dataclass(frozen=True, kw_only=True)
class CrackCase:
    """Parameters of a pressurised-crack run (SI units)."""

    #: crack half-length a [m]
    a: float = 0.4
    #: band width δ [m]
    delta: float = 0.025
    #: tip element size [m]; None: δ/4
    h_tip: float | None = None
    #: band element size [m]; None: h_tip
    h_band: float | None = None
    E: float = 10e9
    nu: float = 1.0 / 3.0
    #: G_c [J/m^2]
    fracture_energy: float = 100.0
    rho0: float = 1e-5
    #: Biot coefficient of the intact rock and of damage [-]
    alpha: float = 1.0
    alpha_f: float = 1.0
    domain_factor: float = 80.0
    angle_deg: float = 0.0
    calibration: float = CALIBRATION_C
    #: in-situ stress (σxx, σyy, σxy, σzz) [Pa], tension positive
    insitu_stress: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    #: unilateral gate of the controller (no nucleation where tr e ≤ 0)
    unilateral: bool = False

    @property
    def lefm(self) -> float:
        """√(E′G_c/(πa)) [Pa]."""
        return griffith_critical_pressure(half_length=self.a, E=self.E, nu=self.nu,
                                          fracture_energy=self.fracture_energy)


def pressurized_crack(case: CrackCase, *, rate: float | None = None,
                      refinement: RefinementSettings | None = None,
                      domain: Domain | None = None, max_inner_iterations: int = 400) -> TopologyController:
    """A controller on a :class:`QuasiStaticSimulation` of ``case`` (p̄ = rate·t, t in s).

    The default rate makes p̄ reach the LEFM critical pressure at t = 1 s.
    """
    h_tip = case.h_tip or case.delta / 4
    d = domain or crack_domain(case.a, case.delta, h_tip=h_tip, h_band=case.h_band,
                               domain_factor=case.domain_factor, angle_deg=case.angle_deg)
    mat = PoroMaterial.uniform(d.n_cells, E=case.E, nu=case.nu, alpha=case.alpha, biot_modulus=math.inf,
                               permeability=1e-18, viscosity=1e-3)
    insitu = any(v != 0 for v in case.insitu_stress)
    bcs = tuple(Fixed(boundary=b) for b in ("left", "right", "bottom", "top"))
    mech = MechanicsParams(boundary_conditions=bcs, insitu_stress=case.insitu_stress,
                           prestress_follows_damage=insitu)
    sched = WellSchedule(rate=rate if rate is not None else case.lefm)
    sim = QuasiStaticSimulation.build(d, mat, mech, sched)
    settings = TopologySettings(fracture_energy=case.fracture_energy, delta=case.delta, rho0=case.rho0,
                                alpha_f=case.alpha_f, calibration=case.calibration,
                                prestress_follows_damage=insitu, max_inner_iterations=max_inner_iterations,
                                unilateral=case.unilateral,
                                refinement=refinement or RefinementSettings(enabled=False))
    dmg = fault_mask(d.centroids, center=(0.0, 0.0), length=2 * case.a, width=case.delta,
                     angle_deg=case.angle_deg)
    return TopologyController(sim, settings, initial_damage=dmg,
                              insitu_stress=case.insitu_stress if insitu else None)


def critical_pressure(case: CrackCase, *, steps: int = 4, p_max_factor: float = 2.0,
                      nucleation_fraction: float | None = None) -> TopologyController:
    """Step p̄ in ``steps`` equal increments up to ``p_max_factor``·p_LEFM until the first nucleation.

    The critical pressure is located inside the step by the controller (exact here).
    Only the first nucleation is computed (one inner iteration), not the propagation.
    ``nucleation_fraction`` overrides the controller's setting (the cost study varies it).
    Returns the controller (``critical_pressure``, ``nucleation_time``, ``events``).
    """
    ctl = pressurized_crack(case, max_inner_iterations=1)
    if nucleation_fraction is not None:
        ctl.settings = dataclasses.replace(ctl.settings, nucleation_fraction=nucleation_fraction)
    sim = ctl.simulation
    for i in range(1, steps + 1):
        sim.step(i * p_max_factor / steps - sim.time)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="topology: .* nucleations in one step")
            ctl.after_step(sim)
        sim = ctl.simulation
        if ctl.critical_pressure is not None:
            break
    return ctl

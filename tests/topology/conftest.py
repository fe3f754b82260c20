"""Fixtures of the topology tests: a small coupled Biot crack."""

from __future__ import annotations

import math

import pytest

from components.flow import FlowParams
from components.materials import PoroMaterial
from components.mechanics import Fixed, MechanicsParams
from components.mesh import RefinementZone, rectangle
from coupler import CouplingSettings, Simulation
from coupler.schedule import WellSchedule
from topology import RefinementSettings, TopologyController, TopologySettings, fault_mask
from topology.griffith import segment_distance


def wet_clamped_fault(domain, *, alpha_m: float, sigma0: float, half_length: float, delta: float):
    """A clamped block under isotropic compression |σ0| with a uniform pore pressure p̄(t) = t
    (quasi-static, contact-ready: ζ follows the open set) and the fault band of the contact
    tests: (simulation, fault mask, σ0 tuple)."""
    from topology import QuasiStaticSimulation

    mat = PoroMaterial.uniform(domain.n_cells, E=10e9, nu=1.0 / 3.0, alpha=alpha_m, biot_modulus=math.inf,
                               permeability=1e-18, viscosity=1e-3)
    s0 = (-sigma0, -sigma0, 0.0, -sigma0)
    mech = MechanicsParams(boundary_conditions=tuple(Fixed(boundary=b) for b in ("left", "right", "bottom", "top")),
                           insitu_stress=s0, prestress_follows_damage="open")
    fault = fault_mask(domain.centroids, center=(0.0, 0.0), length=2 * half_length, width=delta)
    sim = QuasiStaticSimulation.build(domain, mat, mech, WellSchedule(rate=1.0), pressure_mode="uniform")
    return sim, fault, s0


def _coupled_crack(refine: bool = False):
    """A small coupled Biot run: fault region = well at p̄(t), tight matrix, clamped sides."""
    a, delta = 0.2, 0.05
    d = rectangle(2.0, 2.0, 0.1, origin=(-1.0, -1.0), zones=[
        RefinementZone(contains=lambda x: segment_distance(x, half_length=a) < 0.15, size=0.05),
        RefinementZone(contains=lambda x: segment_distance(x, half_length=a) < 0.06, size=delta / 2)])
    fault = fault_mask(d.centroids, center=(0, 0), length=2 * a, width=delta)
    d = d.with_regions({"fault": lambda x: fault_mask(x.T, center=(0, 0), length=2 * a, width=delta)})
    mat = PoroMaterial.uniform(d.n_cells, E=10e9, nu=0.25, alpha=0.8, biot_modulus=1e10,
                               permeability=1e-17, viscosity=1e-3)
    mech = MechanicsParams(boundary_conditions=tuple(Fixed(boundary=b) for b in ("left", "right", "bottom", "top")))
    lefm = math.sqrt(10e9 / (1 - 0.25**2) * 50.0 / (math.pi * a))
    sim = Simulation.build(d, mat, mech, FlowParams(well="fault", drained=("left", "right", "top", "bottom")),
                           CouplingSettings(rel_tol=1e-8), schedule=WellSchedule(rate=lefm / 10.0))
    settings = TopologySettings(fracture_energy=50.0, delta=delta, rho0=1e-4, alpha_f=1.0,
                                permeability_contrast=1e4,
                                refinement=RefinementSettings(enabled=refine))
    return TopologyController(sim, settings, initial_damage=fault), lefm



@pytest.fixture(scope="session")
def coupled_crack():
    """Factory: ``coupled_crack(refine=False) -> (controller, p_LEFM)``."""
    return _coupled_crack


def _refined_griffith_crack(refinement: RefinementSettings, *, prepare=None):
    """The quasi-static Griffith crack (a = 0.2 m, δ = 0.05 m) on a band of δ/2 refined on demand,
    stepped p̄ = 0.5·i·p_LEFM (i = 1…4) until p_c is found: ``(controller, coarse domain)``.
    ``prepare(controller)`` runs before the first step (e.g. to record nucleations)."""
    from topology.griffith import CrackCase, crack_domain, pressurized_crack

    case = CrackCase(a=0.2, delta=0.05, domain_factor=20)
    coarse = crack_domain(case.a, case.delta, h_tip=case.delta / 2, h_band=case.delta / 2, domain_factor=20)
    ctl = pressurized_crack(case, domain=coarse, refinement=refinement)
    if prepare is not None:
        prepare(ctl)
    sim = ctl.simulation
    for i in range(1, 5):
        sim.step(0.5 * i - sim.time)
        ctl.after_step(sim)
        sim = ctl.simulation
        if ctl.critical_pressure is not None:
            break
    return ctl, coarse


@pytest.fixture(scope="session")
def refined_griffith_crack():
    """Factory: ``refined_griffith_crack(refinement, prepare=None) -> (controller, coarse domain)``."""
    return _refined_griffith_crack

"""Shared fixtures: small poroelastic set-ups built through the public API."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import settings

from components import exact
from components.flow import FlowParams
from components.materials import PoroMaterial
from components.mechanics import Fixed, MechanicsParams, RigidPlate, Roller, Traction
from components.mesh import rectangle
from coupler import CouplingSettings, Simulation

# CI must be reproducible: Hypothesis draws the same examples on every run (set
# HYPOTHESIS_PROFILE=explore locally to search with fresh random examples).
settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("explore", deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

# Mandel reference set of Mikelić, Wang & Wheeler (physics.md §3.3)
MANDEL = dict(a=100.0, b=10.0, force=6e8, lam=1.65e9, mu=2.475e9, alpha=1.0,
              biot_modulus=1 / 6.0606e-11, permeability=9.869e-14, viscosity=1e-3)


def terzaghi_setup(*, n: int = 40, height: float = 1.0, load: float = 1e5, biot_modulus: float = math.inf,
                   coupling: CouplingSettings | None = None, element: str = "P1", start_undrained: bool = True):
    """A one-column-wide Terzaghi problem; returns (sim, consts, p0)."""
    d = rectangle(height / n, height, height / n)
    mat = PoroMaterial.uniform(d.n_cells, E=1e8, nu=0.25, alpha=1.0, biot_modulus=biot_modulus,
                               permeability=1e-13, viscosity=1e-3)
    consts = exact.BiotConstants.from_E_nu(1e8, 0.25, alpha=1.0, biot_modulus=biot_modulus,
                                           permeability=1e-13, viscosity=1e-3)
    p0 = exact.terzaghi_initial_pressure(load=load, consts=consts)
    mech = MechanicsParams(element=element, equilibrate_at_start=start_undrained, boundary_conditions=(
        Fixed(boundary="bottom"), Roller(boundary="left"), Roller(boundary="right"),
        Traction(boundary="top", traction=(0.0, -load))))
    sim = Simulation.build(d, mat, mech, FlowParams(drained=("top",)), coupling or CouplingSettings(),
                           initial_pressure=p0 if start_undrained else 0.0)
    return sim, consts, p0


def mandel_setup(*, h: float = 2.0, coupling: CouplingSettings | None = None):
    """Quarter Mandel specimen, undrained start; returns (sim, consts, p0)."""
    m = MANDEL
    d = rectangle(m["a"], m["b"], h)
    consts = exact.BiotConstants(lam=m["lam"], mu=m["mu"], alpha=m["alpha"], biot_modulus=m["biot_modulus"],
                                 permeability=m["permeability"], viscosity=m["viscosity"])
    mat = PoroMaterial.uniform(d.n_cells, E=consts.E, nu=consts.nu, alpha=m["alpha"],
                               biot_modulus=m["biot_modulus"], permeability=m["permeability"],
                               viscosity=m["viscosity"])
    p0 = exact.mandel_initial_pressure(a=m["a"], force=m["force"], consts=consts)
    mech = MechanicsParams(equilibrate_at_start=True, boundary_conditions=(
        Roller(boundary="left"), Roller(boundary="bottom"), RigidPlate(boundary="top", force=m["force"])))
    sim = Simulation.build(d, mat, mech, FlowParams(drained=("right",)), coupling or CouplingSettings(),
                           initial_pressure=p0)
    return sim, consts, p0


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def make_terzaghi():
    """Factory fixture for :func:`terzaghi_setup`."""
    return terzaghi_setup


@pytest.fixture(scope="session")
def make_mandel():
    """Factory fixture for :func:`mandel_setup`."""
    return mandel_setup

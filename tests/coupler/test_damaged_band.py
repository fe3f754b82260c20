"""A thin damaged band (ρ0 ≪ 1): the cell-wise L with Anderson converges, a global L diverges.

Set-up of physics.md §4.3: unit square, band |y − 0.5| < 0.05, 0.25 < x < 0.75, α_r = 0.8,
α_f = 1, S·μ = 0.01, footing-type load; k_f = 10³ k_r (the seed's Table 1 contrast).
"""

from __future__ import annotations

import numpy as np
import pytest

from components.flow import FlowParams
from components.materials import PoroMaterial
from components.mechanics import Fixed, MechanicsParams, Roller, Traction
from components.mesh import rectangle
from coupler import CouplingDidNotConverge, CouplingSettings, Simulation


def _band_sim(rho0, stabilisation, coupling, k_contrast=1e3):
    d = rectangle(1.0, 1.0, 1 / 24)
    c = d.centroids
    band = (np.abs(c[:, 1] - 0.5) < 0.05) & (c[:, 0] > 0.25) & (c[:, 0] < 0.75)
    mat = PoroMaterial.uniform(d.n_cells, E=2.5e9, nu=0.25, alpha=0.8, biot_modulus=1e11,
                               permeability=1e-16, viscosity=1e-3)
    mech = MechanicsParams(boundary_conditions=(
        Fixed(boundary="bottom"), Roller(boundary="left"), Roller(boundary="right"),
        Traction(boundary="top", traction=(0.0, -1e6))))
    sim = Simulation.build(d, mat, mech, FlowParams(drained=("top",), stabilisation=stabilisation), coupling)
    sim.set_cell_inputs(stiffness_factor=np.where(band, rho0, 1.0), biot_alpha=np.where(band, 1.0, 0.8),
                        permeability=np.where(band, 1e-16 * k_contrast, 1e-16))
    return sim


@pytest.mark.parametrize("rho0", [1e-3, 1e-4, 1e-5])
def test_cellwise_L_with_anderson_converges(rho0):
    coupling = CouplingSettings(acceleration="anderson", anderson_depth=20, rel_tol=1e-8, max_iterations=400)
    sim = _band_sim(rho0, "cellwise", coupling)
    sim.run(dt=1.0, n_steps=2)
    assert all(r.converged for r in sim.reports)
    # iteration counts are the regression metric (physics.md §4.4): measured 20-110
    assert max(sim.iterations) < 400


@pytest.mark.parametrize(
    ("rho0", "acceleration", "k_contrast"),
    [(1e-3, "none", 1e3), (1e-5, "none", 1e3), (1e-3, "anderson", 1.0)],
    ids=["plain-rho1e-3", "plain-rho1e-5", "anderson-kf=kr"],
)
def test_global_L_from_intact_rock_fails_with_history(rho0, acceleration, k_contrast):
    """The plain split with one intact-rock L diverges inside the band (amplification ≫ 1,
    physics.md §4.3); with k_f = k_r even AA(20) does not rescue it."""
    coupling = CouplingSettings(acceleration=acceleration, anderson_depth=20, rel_tol=1e-8, max_iterations=400)
    sim = _band_sim(rho0, "global", coupling, k_contrast=k_contrast)
    with pytest.raises(CouplingDidNotConverge) as err:
        sim.run(dt=1.0, n_steps=2)
    e = err.value
    assert "residual history" in str(e)
    assert len(e.history) >= 3
    if acceleration == "none":
        assert "diverged" in str(e)
        # divergence, not stagnation: the last residual is far above the smallest one
        assert e.history[-1].pressure_rms > 100 * min(h.pressure_rms for h in e.history if h.pressure_rms > 0)
    # the components were rolled back to the start of the failed step
    assert sim.flow.time == sim.mechanics.time == sim.time

"""Fluid mass is conserved by the coupled run: Δ∫(p/M + α ε_v) = ∫(inflow − outflow) dt."""

from __future__ import annotations

import numpy as np
import pytest

from coupler import CouplingSettings


def _fluid_content(sim):
    M = sim.flow.system().M_S
    p = sim.field("pressure")
    eps = sim.field("volumetric_strain")
    alpha = sim.mechanics.get("biot_alpha")
    return float(np.sum(M @ p) + np.sum(alpha * eps * sim.domain.areas))


@pytest.mark.parametrize("scheme", ["monolithic", "fixed_stress"])
def test_mandel_fluid_mass_balance(make_mandel, scheme):
    sim, *_ = make_mandel(h=5.0, coupling=CouplingSettings(scheme=scheme, rel_tol=1e-11))
    m0 = _fluid_content(sim)
    net = 0.0
    for _ in range(10):
        sim.step(20.0)
        net += (sim.field("well_inflow") - sim.field("drained_outflow")) * 20.0
    dm = _fluid_content(sim) - m0
    # backward Euler is exactly conservative for the monolithic system; the split adds the
    # coupling tolerance (1e-11 relative) per step — 1e-8 of the drained volume covers both
    assert dm < 0  # the specimen drains
    assert dm == pytest.approx(net, rel=1e-8)

"""Flow component: steady Darcy exactness, mass conservation, Dirichlet data."""

from __future__ import annotations

import numpy as np
import pytest

from components.flow import FlowParams, FlowSolver
from components.materials import PoroMaterial
from components.mesh import rectangle


def _flow(**kw):
    d = rectangle(2.0, 1.0, 0.125)
    mat = PoroMaterial.uniform(d.n_cells, E=1e9, nu=0.25, alpha=0.0, biot_modulus=1e9,
                               permeability=1e-12, viscosity=1e-3)
    f = FlowSolver(d, mat, FlowParams(well="left", drained=("right",), **kw))
    f.set("well_pressure", 1e6)
    f.setup(0.0)
    return f


def test_steady_state_is_linear_and_velocity_exact():
    f = _flow()
    for i in range(200):
        f.do_step(i * 50.0, 50.0)
    x = f.domain.mesh.p[0]
    # a linear field is in the P1 space: the steady state is exact up to the remaining
    # transient, exp(−π² c t / L²) < 1e-30 after 1e4 s here
    np.testing.assert_allclose(f.get("pressure"), 1e6 * (1 - x / 2.0), atol=1e-6 * 1e6)
    v = f.get("darcy_velocity")
    np.testing.assert_allclose(v[:, 0], 1e-12 / 1e-3 * 1e6 / 2.0, rtol=1e-8)
    # steady: what enters at the well leaves at the drained side (per unit thickness)
    q = 1e-12 / 1e-3 * 1e6 / 2.0 * 1.0
    assert f.get("well_inflow") == pytest.approx(q, rel=1e-8)
    assert f.get("drained_outflow") == pytest.approx(q, rel=1e-8)


def test_transient_mass_balance_storage_equals_net_inflow():
    f = _flow()
    stored_before = 0.0
    net = 0.0
    M = f.system().M_S
    for i in range(10):
        p_old = f.get("pressure")
        f.do_step(i * 1.0, 1.0)
        p = f.get("pressure")
        net += (f.get("well_inflow") - f.get("drained_outflow")) * 1.0
        stored_before += float(np.sum(M @ (p - p_old)))
    # backward Euler is exactly conservative: Σ storage change = Σ (in − out) Δt to round-off
    assert stored_before == pytest.approx(net, rel=1e-10)


def test_invalid_params_named():
    with pytest.raises(ValueError, match=r"flow\.stabilisation = 'bogus'"):
        FlowParams(stabilisation="bogus")
    with pytest.raises(ValueError, match=r"flow\.stabilisation_scale = -1"):
        FlowParams(stabilisation_scale=-1)


def test_vertex_source_integrates_a_linear_stress_exactly():
    # ∫ s ψ_i for s linear in each cell, from its vertex values, against skfem's own quadrature
    # (order 2 is exact for linear × linear); a field linear in every cell but not continuous
    from skfem import Basis, ElementTriP1, LinearForm

    from components.flow.solver import _vertex_source_operator

    d = rectangle(2.0, 1.0, 0.25)
    m = d.mesh
    rng = np.random.default_rng(7)
    coef = rng.normal(size=(3, m.t.shape[1]))  # s = a + b x + c y, different in every cell
    xv = m.p[:, m.t]  # (2, 3, cells)
    s_vert = (coef[0] + coef[1] * xv[0] + coef[2] * xv[1]).T  # (cells, 3)
    basis = Basis(m, ElementTriP1(), intorder=2)

    @LinearForm
    def source(v, w):
        c = coef[:, w.idx] if hasattr(w, "idx") else coef
        return (c[0][:, None] + c[1][:, None] * w.x[0] + c[2][:, None] * w.x[1]) * v

    expected = source.assemble(basis)
    got = _vertex_source_operator(m, d.areas) @ s_vert.reshape(-1)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-13 * np.abs(expected).max())


def test_vertex_exchange_declares_vertex_stress_only():
    f = _flow(stress_exchange="vertices")
    v = f.variables
    assert v["mean_total_stress_vertices"].ncomp == 3
    assert "mean_total_stress" not in v
    assert v["reference_mean_total_stress_vertices"].ncomp == 3
    assert "reference_mean_total_stress" not in v
    with pytest.raises(ValueError, match=r"flow\.stress_exchange = 'nodes'"):
        FlowParams(stress_exchange="nodes")

"""The flow step solves the fixed-stress system of its docstring, whatever it caches.

The step matrices are summed on a fixed pattern and the Δt-independent parts are kept
between factorisations, so this checks ``do_step`` against the system assembled
independently from the public operators — after a change of Δt, after a change of a matrix
input, and where entries cancel to zero (incompressible constituents, α = 0 cells, L = 0).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from components.fem import CellwiseMatrix
from components.flow import FlowParams, FlowSolver
from components.materials import PoroMaterial
from components.mesh import rectangle


def _reference_step(f: FlowSolver, dt: float, pn, pk, sig, sig_n):
    """p from (M_S + M_L + ΔtA)p = (M_S + M_K)pⁿ + (M_L − M_K)p^k − C_K(σ̄ − σ̄ⁿ), L = 0 here."""
    s = f.system()
    alpha = f.get("biot_alpha")
    kb = f.get("stiffness_factor") * f.material.K_b
    M_K = CellwiseMatrix.cell_mean_mass(f.domain.mesh).matrix(alpha**2 / kb)
    C_K = f.nodal_volume_operator @ sp.diags(alpha / kb)
    S = (s.M_S + dt * s.A + s.A_beta).tocsr()
    rhs = (s.M_S + M_K + s.A_beta) @ pn - M_K @ pk - C_K @ (sig - sig_n)
    D = s.dirichlet
    free = np.setdiff1d(np.arange(f.n_nodes), D)
    p = np.empty(f.n_nodes)
    p[D] = s.values
    p[free] = spla.spsolve(S[free][:, free].tocsc(), rhs[free] - S[free][:, D] @ s.values)
    return p


@pytest.mark.parametrize(("biot_modulus", "alpha_zero"), [(1e9, False), (math.inf, True)],
                         ids=["compressible", "incompressible-with-alpha0-cells"])
def test_step_matches_independently_assembled_system(rng, biot_modulus, alpha_zero):
    d = rectangle(1.0, 1.0, 0.125)  # right triangles: the Darcy matrix has exact zeros
    mat = PoroMaterial.uniform(d.n_cells, E=1e9, nu=0.25, alpha=0.8, biot_modulus=biot_modulus,
                               permeability=1e-13, viscosity=1e-3)
    f = FlowSolver(d, mat, FlowParams(well="left", drained=("right",)))
    f.set("stabilisation_scale", 0.0)  # L = 0: the p^k term is −M_K p^k
    alpha = rng.uniform(0.5, 1.0, d.n_cells)
    if alpha_zero:
        alpha[: d.n_cells // 3] = 0.0  # C_K and M_K lose entries
    f.set("biot_alpha", alpha)
    f.set("well_pressure", 1e6)
    f.setup(0.0)
    t = 0.0
    # Δt changes (new factorisation, cached coefficients), then a matrix input changes
    for dt, perm in ((10.0, None), (10.0, None), (3.0, None), (3.0, rng.uniform(1e-14, 1e-13, d.n_cells))):
        if perm is not None:
            f.set("permeability", perm)
        pn, sig_n = f.get("pressure"), f.get("reference_mean_total_stress")
        pk, sig = rng.uniform(0, 1e6, d.n_nodes), rng.uniform(-1e6, 0, d.n_cells)
        f.set("pressure_iterate", pk)
        f.set("mean_total_stress", sig)
        expected = _reference_step(f, dt, pn, pk, sig, sig_n)
        f.do_step(t, dt)
        t += dt
        # two direct solves of the same SPD system (cond ≲ 1e6 here) agree to ~1e-10 relative
        np.testing.assert_allclose(f.get("pressure"), expected, rtol=0, atol=1e-9 * np.abs(expected).max())


def test_step_constants_follow_the_start_of_step_values(rng):
    # pⁿ and σ̄ⁿ enter through a constant cached per step: a rollback to the same snapshot may
    # reuse it, a new σ̄ⁿ or another snapshot must not
    d = rectangle(1.0, 1.0, 0.25)
    mat = PoroMaterial.uniform(d.n_cells, E=1e9, nu=0.25, alpha=0.8, biot_modulus=1e9,
                               permeability=1e-13, viscosity=1e-3)
    f = FlowSolver(d, mat, FlowParams(well="left", drained=("right",)))
    f.set("stabilisation_scale", 0.0)
    f.set("well_pressure", 1e6)
    f.setup(0.0)
    f.do_step(0.0, 5.0)
    start = f.get_state()
    pn = f.get("pressure")
    for sig_n in (f.get("reference_mean_total_stress"), rng.uniform(-1e6, 0, d.n_cells), None):
        f.set_state(start)
        if sig_n is None:  # back to the snapshot's own σ̄ⁿ
            sig_n = start.fields["sigma_ref"].copy()
        else:
            f.set("reference_mean_total_stress", sig_n)
        pk, sig = rng.uniform(0, 1e6, d.n_nodes), rng.uniform(-1e6, 0, d.n_cells)
        f.set("pressure_iterate", pk)
        f.set("mean_total_stress", sig)
        expected = _reference_step(f, 5.0, pn, pk, sig, sig_n)
        f.do_step(5.0, 5.0)
        # as above: two direct solves of one SPD system
        np.testing.assert_allclose(f.get("pressure"), expected, rtol=0, atol=1e-9 * np.abs(expected).max())

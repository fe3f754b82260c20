"""Mechanics component: patch tests, symmetry, plate, prestress and P1/P2 agreement."""

from __future__ import annotations

import numpy as np
import pytest

from components.materials import PoroMaterial
from components.mechanics import Fixed, MechanicsParams, MechanicsSolver, RigidPlate, Roller, Traction
from components.mesh import rectangle

E, NU = 1e9, 0.25


def _solver(bcs, *, element="P1", size=0.25, insitu=(0.0, 0.0, 0.0, 0.0), follows=False):
    d = rectangle(1.0, 2.0, size)
    mat = PoroMaterial.uniform(d.n_cells, E=E, nu=NU, alpha=0.8, biot_modulus=1e10,
                               permeability=1e-15, viscosity=1e-3)
    m = MechanicsSolver(d, mat, MechanicsParams(boundary_conditions=tuple(bcs), element=element,
                                                insitu_stress=insitu, prestress_follows_damage=follows))
    m.setup(0.0)
    return m, mat


OEDO = [Fixed(boundary="bottom"), Roller(boundary="left"), Roller(boundary="right"),
        Traction(boundary="top", traction=(0.0, -1e6))]


@pytest.mark.parametrize("element", ["P1", "P2"])
def test_oedometric_patch_test_is_exact(element):
    m, mat = _solver(OEDO, element=element)
    m.do_step(0.0, 1.0)
    kv = mat.lam[0] + 2 * mat.mu[0]
    eps = m.get("strain")
    # a uniform strain state is in the FE space: exact to round-off (1e-12 relative)
    np.testing.assert_allclose(eps[:, 1], -1e6 / kv, rtol=1e-10)
    np.testing.assert_allclose(eps[:, 0], 0.0, atol=1e-12 * 1e6 / kv)
    # plane-strain mean total stress includes σ_zz = ν/(1−ν) σ_yy: (1 + 2ν/(1−ν))/3 σ_yy
    np.testing.assert_allclose(m.get("mean_total_stress"), -1e6 * (1 + 2 * NU / (1 - NU)) / 3, rtol=1e-10)


@pytest.mark.parametrize("element", ["P1", "P2"])
def test_rigid_plate_carries_its_resultant(element):
    bcs = [Fixed(boundary="bottom", components=("y",)), Roller(boundary="left"), RigidPlate(boundary="top", force=2e6)]
    m, _ = _solver(bcs, element=element)
    m.do_step(0.0, 1.0)
    u = m.get("displacement")
    top = np.isclose(m.domain.mesh.p[1], 2.0)
    # uniform normal displacement on the plate (round-off)
    assert np.ptp(u[top, 1]) < 1e-12 * abs(u[top, 1]).max()
    # uniaxial plane strain: ε_yy = −(1−ν²) F/(width E)
    np.testing.assert_allclose(m.get("plate_displacement_top"), -2.0 * (1 - NU**2) * 2e6 / E, rtol=1e-10)


def test_uniform_insitu_stress_with_balancing_traction_gives_no_displacement():
    s = (-3e6, -1e6, 0.0, -2e6)
    bcs = [Fixed(boundary="bottom", components=("y",)), Roller(boundary="left"),
           Traction(boundary="top", traction=(0.0, -1e6)), Traction(boundary="right", traction=(-3e6, 0.0))]
    m, _ = _solver(bcs, insitu=s)
    m.do_step(0.0, 1.0)
    # the in-situ stress is already in equilibrium with the boundary tractions (seed eq. 27)
    assert np.abs(m.get("displacement")).max() < 1e-15
    np.testing.assert_allclose(m.get("mean_total_stress"), (s[0] + s[1] + s[3]) / 3, rtol=1e-12)


def test_prestress_following_damage_opens_a_weak_cell_region():
    s = (-3e6, -3e6, 0.0, -3e6)
    bcs = [Roller(boundary="bottom"), Roller(boundary="left"), Roller(boundary="right"), Roller(boundary="top")]
    m, _ = _solver(bcs, insitu=s, follows=True)
    c = m.domain.centroids
    weak = np.hypot(c[:, 0] - 0.5, c[:, 1] - 1.0) < 0.3
    m.set("stiffness_factor", np.where(weak, 1e-3, 1.0))
    m.do_step(0.0, 1.0)
    # without its compressive prestress the weak region is pushed inward by the surrounding rock
    assert m.get("volumetric_strain")[weak].mean() < 0


def test_mirror_symmetry_of_a_symmetric_problem():
    bcs = [Fixed(boundary="bottom"), Traction(boundary="top", traction=(0.0, -1e6))]
    m, _ = _solver(bcs, size=0.1)
    m.do_step(0.0, 1.0)
    p = m.domain.mesh.p
    u = m.get("displacement")
    mirror = np.array([np.argmin(np.hypot(p[0] - (1.0 - x), p[1] - y)) for x, y in p.T])
    # the structured mesh is not mirror symmetric; the discretisation error (h = 0.1) is
    # what remains, so compare to 2 % of the peak displacement
    scale = np.abs(u[:, 1]).max()
    assert np.abs(u[mirror, 1] - u[:, 1]).max() < 0.02 * scale
    assert np.abs(u[mirror, 0] + u[:, 0]).max() < 0.02 * scale


def test_stiffness_matrix_is_symmetric_and_rigid_modes_are_in_its_kernel():
    m, _ = _solver([Fixed(boundary="bottom")])
    K = m.system().K
    assert abs(K - K.T).max() < 1e-9 * abs(K).max()
    x, y = m.basis.doflocs
    nd = m.basis.nodal_dofs
    for mode in (np.array([1.0, 0.0]), np.array([0.0, 1.0]), None):
        u = np.zeros(m.ndof)
        if mode is None:  # rotation
            u[nd[0]], u[nd[1]] = -y[nd[1]], x[nd[0]]
        else:
            u[nd[0]], u[nd[1]] = mode
        assert np.abs(K @ u).max() < 1e-8 * abs(K).max()


def test_damage_update_refactorises_only_when_values_change():
    m, _ = _solver(OEDO)
    m.do_step(0.0, 1.0)
    m.set("stiffness_factor", np.ones(m.n_cells))  # same values
    m.do_step(1.0, 1.0)
    assert m.n_factorizations == 1
    m.set("stiffness_factor", np.full(m.n_cells, 0.5))
    m.do_step(2.0, 1.0)
    assert m.n_factorizations == 2


# -- prestress factor ζ_in (per-cell input) ----------------------------------------------------
S0 = (-3e6, -3e6, 0.0, -3e6)
BOX = [Roller(boundary="bottom"), Roller(boundary="left"), Roller(boundary="right"), Roller(boundary="top")]


def test_prestress_factor_one_everywhere_keeps_the_balanced_patch_at_rest():
    bcs = [Fixed(boundary="bottom", components=("y",)), Roller(boundary="left"),
           Traction(boundary="top", traction=(0.0, S0[1])), Traction(boundary="right", traction=(S0[0], 0.0))]
    m, _ = _solver(bcs, insitu=S0, follows="open")
    m.set("prestress_factor", 1.0)
    m.do_step(0.0, 1.0)
    # σ0 balanced by the tractions: nothing moves (round-off of a 3 MPa load on a 1 GPa block)
    assert np.abs(m.get("displacement")).max() < 1e-15


@pytest.mark.parametrize("follows", [False, "open"])
def test_prestress_factor_zero_in_the_upper_half_gives_the_1d_solution(follows):
    # Box on rollers, σ0 isotropic, ζ = 0 for y > 1: the fields depend on y only, σ_yy is
    # uniform and ∫ε_yy dy = 0, so σ_yy = mean(ζ)σ0_yy = σ0/2 and ε_yy = (σ0/2 − ζσ0)/(λ+2μ):
    # +|σ0|/(2M) below (it expands), −|σ0|/(2M) above. u_y is piecewise linear with its kink on
    # the mesh line y = 1, so P1 is exact to round-off.
    m, mat = _solver(BOX, insitu=S0, follows=follows)
    upper = m.domain.centroids[:, 1] > 1.0
    m.set("prestress_factor", np.where(upper, 0.0, 1.0))
    m.do_step(0.0, 1.0)
    M = mat.lam[0] + 2 * mat.mu[0]
    eps = m.get("strain")
    expect = np.where(upper, S0[1] / (2 * M), -S0[1] / (2 * M))
    np.testing.assert_allclose(eps[:, 1], expect, rtol=1e-9)
    np.testing.assert_allclose(eps[:, 0], 0.0, atol=1e-9 * abs(expect).max())
    # σ̄_t = ζσ̄0 + K_b ε_v (no pressure): the released half carries only its elastic stress
    Kb = mat.lam[0] + 2 * mat.mu[0] / 3
    np.testing.assert_allclose(m.get("mean_total_stress"),
                               np.where(upper, 0.0, S0[0]) + Kb * expect, rtol=1e-9)


def test_prestress_factor_multiplies_rho_when_prestress_follows_damage():
    weak_rho = 0.25
    results = {}
    for follows, zeta in ((True, 1.0), (False, weak_rho)):
        m, _ = _solver(BOX, insitu=S0, follows=follows)
        upper = m.domain.centroids[:, 1] > 1.0
        m.set("stiffness_factor", np.where(upper, weak_rho, 1.0))
        m.set("prestress_factor", np.where(upper, zeta, 1.0))
        m.do_step(0.0, 1.0)
        results[follows] = m.get("displacement")
    # ζ = ζ_in·ρ with follows (today's default ζ_in = 1) equals ζ_in = ρ without it
    np.testing.assert_allclose(results[True], results[False], rtol=1e-12, atol=1e-20)


@pytest.mark.parametrize("bad", [1.5, -0.1])
def test_prestress_factor_outside_unit_interval_is_rejected(bad):
    from components.interface import InputError

    m, _ = _solver(BOX, insitu=S0)
    values = np.ones(m.n_cells)
    values[3] = bad
    with pytest.raises(InputError, match=rf"prestress_factor: value {bad!r} at index 3 .*\[0, 1\]"):
        m.set("prestress_factor", values)
    assert np.all(m.get("prestress_factor") == 1.0)  # nothing was stored


def test_prestress_factor_change_reuses_the_factorisation_and_updates_the_load():
    m, _ = _solver(BOX, insitu=S0, follows="open")
    m.do_step(0.0, 1.0)
    assert np.abs(m.get("displacement")).max() < 1e-15
    upper = m.domain.centroids[:, 1] > 1.0
    m.set("prestress_factor", np.where(upper, 0.0, 1.0))
    m.do_step(1.0, 1.0)
    # the cached right-hand side is keyed on the input's version: the new load is seen ...
    assert np.abs(m.get("displacement")).max() > 1e-4
    # ... and ζ enters no matrix, so the factorisation is kept
    assert m.n_factorizations == 1


def test_prestress_factor_rolls_back_with_the_state_and_is_not_aliased():
    m, _ = _solver(BOX, insitu=S0, follows="open")
    upper = m.domain.centroids[:, 1] > 1.0
    zeta = np.where(upper, 0.5, 1.0)
    m.set("prestress_factor", zeta)
    m.do_step(0.0, 1.0)
    u_ref = m.get("displacement")
    st = m.get_state()
    zeta[:] = 0.0  # the caller's array was copied on set
    got = m.get("prestress_factor")
    got[:] = 0.0  # and get returns a copy
    assert np.all(st.fields["in:prestress_factor"][upper] == 0.5)
    m.set("prestress_factor", 0.0)
    m.do_step(1.0, 1.0)
    assert not np.allclose(m.get("displacement"), u_ref)
    m.set_state(st)
    np.testing.assert_array_equal(m.get("prestress_factor"), np.where(upper, 0.5, 1.0))
    m.do_step(1.0, 1.0)  # the restored input must also reach the cached load
    np.testing.assert_allclose(m.get("displacement"), u_ref, rtol=1e-12)


def test_prestress_follows_damage_accepts_only_true_false_open():
    with pytest.raises(ValueError, match="prestress_follows_damage = 'closed'"):
        MechanicsParams(prestress_follows_damage="closed")


def _p2_with_field(u_of_x, p_of_x=None):
    """P2 solver holding the interpolant of u_of_x (a P2-exact field) and a nodal pressure."""
    from skfem import Basis

    m, mat = _solver(OEDO, element="P2", size=0.5)
    # L2 projection with an exact (order-4) mass matrix: exact for a quadratic field; same dofs
    u = Basis(m.domain.mesh, m.basis.elem, intorder=4).project(u_of_x)
    m.load_solution(0.0, u)
    x = m.domain.mesh.p
    if p_of_x is not None:
        m.set("pressure", p_of_x(x))
    return m, mat


def test_p2_vertex_stress_is_the_pointwise_value_at_each_vertex():
    # u = (x², xy): div u = 3x, linear in every cell; p = y: σ̄_t(x) = K_b·3x − α·y exactly
    m, mat = _p2_with_field(lambda x: np.array([x[0] ** 2, x[0] * x[1]]), lambda x: x[1])
    sv = m.get("mean_total_stress_vertices")
    xv = m.domain.mesh.p[:, m.domain.mesh.t]  # (2, 3, cells): vertex a of cell j
    expected = (mat.K_b[0] * 3 * xv[0] - 0.8 * xv[1]).T
    # exact to round-off of the projection and of the basis gradients (1e-9 of the largest value)
    np.testing.assert_allclose(sv, expected, rtol=0, atol=1e-9 * np.abs(expected).max())


def test_p2_vertex_stress_averages_to_the_cell_mean():
    # a linear function's cell mean is the mean of its vertex values: the two outputs agree
    m, _ = _p2_with_field(lambda x: np.array([np.sin(x[0]) * x[1], x[0] ** 2 - x[1] ** 3]),
                          lambda x: 1e5 * np.cos(x[0] + x[1]))
    sv, sc = m.get("mean_total_stress_vertices"), m.get("mean_total_stress")
    np.testing.assert_allclose(sv.mean(axis=1), sc, rtol=0, atol=1e-12 * np.abs(sc).max())


def test_p1_mechanics_declares_no_vertex_stress():
    m, _ = _solver(OEDO, element="P1")
    assert "mean_total_stress_vertices" not in m.variables

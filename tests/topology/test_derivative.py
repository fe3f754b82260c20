"""Tests of topology.derivative: table values, FEM energy check, symmetries, load factor."""

from __future__ import annotations

import doctest
from functools import cache

import numpy as np
import pytest

import topology.derivative as td
from topology.derivative import (
    fit_quadratic,
    kappa_from_fracture_energy,
    polarization_coefficients,
    quadratic_coefficients_from_states,
    quadratic_in_load,
    topological_derivative_energy,
    topological_derivative_prestress,
)

# --- material and load of the physics.md §1.3 table -------------------------------------------
E_YOUNG, NU, ALPHA = 1.0, 0.25, 0.8


def lame(E: float, nu: float) -> tuple[float, float]:
    """Plane-strain Lamé parameters (λ, μ) from Young's modulus and Poisson's ratio."""
    return E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))


LAM, MU = lame(E_YOUNG, NU)
E0_TENSOR = np.array([[1e-3, 3e-4], [3e-4, -4e-4]])
E0 = np.array([E0_TENSOR[0, 0], E0_TENSOR[1, 1], E0_TENSOR[0, 1]])  # (e_xx, e_yy, e_xy)

# (γ, γ_α, p, D_T J from the formula) — physics.md §1.3 table
TABLE = [
    (1e-3, 1.0, 0.0, -1.81854e-6),
    (0.1, 1.0, 0.0, -1.36800e-6),
    (1e-3, 1.25, 1e-3, -2.22772e-6),
    (0.1, 1.25, 2e-3, -2.13467e-6),
    (1e-3, 1.25, -1e-3, -1.50916e-6),
]


def td_energy(strain, p, gamma, gamma_alpha, lam=LAM, mu=MU, alpha=ALPHA):
    return topological_derivative_energy(
        strain, p, lam=lam, mu=mu, alpha=alpha, gamma=gamma, gamma_alpha=gamma_alpha
    )


# --- analytic values ---------------------------------------------------------------------------
@pytest.mark.parametrize(("gamma", "gamma_alpha", "p", "expected"), TABLE)
def test_table_values(gamma, gamma_alpha, p, expected):
    # 1e-5 relative: the table is printed with 6 significant digits (rounding ≤ 5e-6).
    assert td_energy(E0, p, gamma, gamma_alpha) == pytest.approx(expected, rel=1e-5)


def test_vectorised_over_cells_matches_scalar_calls():
    rng = np.random.default_rng(0)
    n = 50
    strain = rng.normal(scale=1e-3, size=(n, 3))
    p = rng.normal(scale=1e-3, size=n)
    E = rng.uniform(0.5, 2.0, n)
    nu = rng.uniform(0.0, 0.45, n)
    lam, mu = lame(E, nu)
    alpha = rng.uniform(0.1, 1.0, n)
    gamma = rng.uniform(1e-4, 0.5, n)
    ga = rng.uniform(0.5, 2.0, n)
    vec = td_energy(strain, p, gamma, ga, lam=lam, mu=mu, alpha=alpha)
    assert vec.shape == (n,)
    loop = [
        td_energy(strain[i], p[i], gamma[i], ga[i], lam=lam[i], mu=mu[i], alpha=alpha[i])
        for i in range(n)
    ]
    # Same arithmetic per element; only broadcasting differs → agreement to rounding.
    np.testing.assert_allclose(vec, loop, rtol=1e-13, atol=0)


def test_no_contrast_gives_zero():
    # γ = 1, γ_α = 1: the "inclusion" is the matrix itself; exact zero up to rounding of 1-γ.
    assert polarization_coefficients(LAM, MU, 1.0) == (0.0, 0.0)
    assert td_energy(E0, 1e-3, 1.0, 1.0) == 0.0


def test_polarization_coefficients_general_nu():
    # Hole (γ = 0) for ν = 0.3: a = 1/(1-2ν) = 2.5, b = 3-4ν = 1.8,
    # c_I = -(1+b)/2 = -1.4, c_II = -(a-b)/4 = -0.175; 1e-14 allows for rounding only.
    lam, mu = lame(1.0, 0.3)
    c1, c2 = polarization_coefficients(lam, mu, 0.0)
    assert c1 == pytest.approx(-1.4, rel=1e-14)
    assert c2 == pytest.approx(-0.175, rel=1e-14)
    # Arrays per cell broadcast.
    c1, c2 = polarization_coefficients(np.array([lam, LAM]), np.array([mu, MU]), [0.0, 0.0])
    assert c1.shape == c2.shape == (2,)


def test_bad_strain_shape_raises():
    with pytest.raises(ValueError, match="shape"):
        td_energy(np.zeros((4, 4)), 0.0, 1e-3, 1.0)
    with pytest.raises(ValueError, match="shape"):
        topological_derivative_prestress(E0, lam=LAM, mu=MU, gamma=1e-3, s0=[1.0, 2.0], zeta=1)


# --- prestress form (physics.md §1.3b) ---------------------------------------------------------
def test_prestress_reproduces_pressure_form():
    rng = np.random.default_rng(1)
    n = 200
    strain = rng.normal(scale=1e-3, size=(n, 3))
    p = rng.normal(scale=1e-3, size=n)
    lam, mu = lame(rng.uniform(0.5, 2.0, n), rng.uniform(0.0, 0.45, n))
    alpha = rng.uniform(0.1, 1.0, n)
    gamma = rng.uniform(1e-5, 1.0, n)
    ga = rng.uniform(0.5, 2.0, n)
    s0 = np.zeros((n, 3))
    s0[:, 0] = s0[:, 1] = -alpha * p
    ref = td_energy(strain, p, gamma, ga, lam=lam, mu=mu, alpha=alpha)
    got = topological_derivative_prestress(strain, lam=lam, mu=mu, gamma=gamma, s0=s0, zeta=ga)
    # Algebraically identical (s_dev = 0, s_m = -αp); only rounding differs.
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
    for row in TABLE:
        gamma_r, ga_r, p_r, expected = row
        s = [-ALPHA * p_r, -ALPHA * p_r, 0.0]
        val = topological_derivative_prestress(E0, lam=LAM, mu=MU, gamma=gamma_r, s0=s, zeta=ga_r)
        # table has 6 significant digits
        assert val == pytest.approx(expected, rel=1e-5)


def test_prestress_unit_contrast_leaves_only_polarization_term():
    s0 = np.array([-3e-3, 1e-3, 2e-3])
    got = topological_derivative_prestress(E0, lam=LAM, mu=MU, gamma=0.1, s0=s0, zeta=1.0)
    # ζ = 1: every prestress term carries (ζ-1), so it must equal the pure strain value exactly.
    assert got == td_energy(E0, 0.0, 0.1, 1.0)


# --- symmetries --------------------------------------------------------------------------------
def _rotate(strain: np.ndarray, theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    R = np.array([[c, -s], [s, c]])
    T = np.array([[strain[..., 0], strain[..., 2]], [strain[..., 2], strain[..., 1]]])
    T = np.moveaxis(T, (0, 1), (-2, -1))
    Tr = R @ T @ R.T
    return np.stack([Tr[..., 0, 0], Tr[..., 1, 1], Tr[..., 0, 1]], axis=-1)


@pytest.mark.parametrize(("gamma", "gamma_alpha", "p", "expected"), TABLE)
def test_rotation_invariance(gamma, gamma_alpha, p, expected):
    rng = np.random.default_rng(2)
    strain = np.vstack([E0, rng.normal(scale=1e-3, size=(20, 3))])
    ref = td_energy(strain, p, gamma, gamma_alpha)
    for theta in (0.3, np.pi / 6, 2.0, -1.1):
        rot = _rotate(strain, theta)
        # Isotropic material: invariant up to rounding in the rotation (~1e-16 relative per op).
        np.testing.assert_allclose(td_energy(rot, p, gamma, gamma_alpha), ref, rtol=1e-11)
    # The prestress form is invariant when strain and prestress rotate together.
    s0 = rng.normal(scale=1e-3, size=(21, 3))
    ref_s = topological_derivative_prestress(strain, lam=LAM, mu=MU, gamma=gamma, s0=s0, zeta=0.3)
    got_s = topological_derivative_prestress(
        _rotate(strain, 0.7), lam=LAM, mu=MU, gamma=gamma, s0=_rotate(s0, 0.7), zeta=0.3
    )
    np.testing.assert_allclose(got_s, ref_s, rtol=1e-11)  # same reason as above


def test_sign_flip():
    rng = np.random.default_rng(3)
    strain = rng.normal(scale=1e-3, size=(30, 3))
    for gamma, ga, _, _ in TABLE:
        # p = 0: D_T J is a quadratic form in e → exactly even (negation is exact in IEEE).
        assert np.array_equal(td_energy(-strain, 0.0, gamma, ga), td_energy(strain, 0.0, gamma, ga))
        # p ≠ 0: jointly even in (e, p).
        np.testing.assert_array_equal(
            td_energy(-strain, -2e-3, gamma, ga), td_energy(strain, 2e-3, gamma, ga)
        )
    # With p ≠ 0 and γ_α ≠ 1 it is *not* even in e alone (the coupling term is linear in e).
    assert td_energy(-E0, 1e-3, 1e-3, 1.25) != pytest.approx(td_energy(E0, 1e-3, 1e-3, 1.25))


# --- load-factor helpers -----------------------------------------------------------------------
def test_fit_quadratic_round_trip():
    rng = np.random.default_rng(4)
    A, B, C = rng.normal(size=(3, 100))
    for loads in ([0.0, 1.0, 2.0], [0.5, -1.0, 3.0], [1e3, 2e3, 4e3]):
        lo = np.asarray(loads)
        values = [A + B * x + C * x * x for x in lo]
        a, b, c = fit_quadratic(loads, values)
        # Exact interpolation; the error is rounding amplified by the conditioning of the
        # load spacing (loads ~1e3 → coefficients recovered to ~1e-9 relative).
        scale = max(1.0, np.abs(lo).max())
        np.testing.assert_allclose(c, C, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(b, B, rtol=0, atol=1e-12 * scale**2)
        np.testing.assert_allclose(a, A, rtol=0, atol=1e-12 * scale**3)
    with pytest.raises(ValueError, match="distinct"):
        fit_quadratic([0.0, 1.0, 1.0], [A, A, A])


def test_quadratic_in_load_round_trip():
    rng = np.random.default_rng(5)
    n = 500
    kappa = rng.uniform(0.5, 2.0, n)
    lam_c = rng.uniform(0.1, 10.0, n)
    C = rng.normal(size=n)
    g0 = rng.uniform(0.1, 5.0, n)  # g(0) = A + κ > 0: not yet critical
    # g(λ) = C λ² + B λ + g0 with root at λ_c
    B = -(g0 + C * lam_c**2) / lam_c
    A = g0 - kappa
    # Keep only cells where λ_c is the *first* positive root (other root ≤ 0 or ≥ λ_c).
    other = g0 / (C * lam_c)
    first = (other <= 0) | (other >= lam_c)
    got = quadratic_in_load(kappa, coefficients=(A, B, C))
    # Closed-form root, cancellation-free: rounding only (~1e-15 relative) — 1e-10 is safe.
    np.testing.assert_allclose(got[first], lam_c[first], rtol=1e-10)
    np.testing.assert_allclose(got[~first], other[~first], rtol=1e-10)
    # Through three evaluations at load factors 0, 1, 2 (what a controller does).
    loads = [0.0, 1.0, 2.0]
    values = [A + B * x + C * x * x for x in loads]
    got2 = quadratic_in_load(kappa, loads=loads, values=values)
    np.testing.assert_allclose(got2, got, rtol=1e-9)  # fit adds rounding, cond ~ 10
    # The criterion D + κ ≤ 0 is not met before λ_c and is met at λ_c (up to rounding).
    for s in (0.0, 0.5, 0.99):
        lam_s = s * got
        assert np.all(A + B * lam_s + C * lam_s**2 + kappa > 0)
    resid = A + B * got + C * got**2 + kappa
    assert np.all(np.abs(resid) < 1e-9 * (1 + np.abs(B * got) + np.abs(C * got**2)))


def test_quadratic_in_load_special_cases():
    kappa = 1.0
    # (A, B, C) → expected
    cases = [
        ((0.0, 0.0, -1.0), 1.0),  # pure quadratic load: λ_c = sqrt(κ/-C)
        ((-2.0, 0.0, 1.0), 0.0),  # already critical at λ = 0
        ((-1.0, 0.0, 0.0), 0.0),  # exactly at the threshold at λ = 0
        ((0.0, -0.5, 0.0), 2.0),  # linear in λ
        ((0.0, 0.5, 0.0), np.inf),  # linear, moving away
        ((0.0, 0.0, 0.0), np.inf),  # no load dependence
        ((0.0, 1.0, 1.0), np.inf),  # both roots negative
        ((0.0, -1.0, 1.0), np.inf),  # discriminant < 0: D + κ stays ≥ 3/4
        ((0.0, -2.0, 1.0), 1.0),  # tangential touch at λ = 1 counts
        ((0.0, -3.0, 1.0), (3 - np.sqrt(5)) / 2),  # two positive roots → smaller
        ((0.0, 1.0, -2.0), 1.0),  # roots 1 and -1/2
    ]
    A, B, C = (np.array(x) for x in zip(*(c[0] for c in cases), strict=True))
    expected = np.array([c[1] for c in cases])
    got = quadratic_in_load(kappa, coefficients=(A, B, C))
    np.testing.assert_allclose(got, expected, rtol=1e-14)  # closed form, rounding only
    assert quadratic_in_load(1.0, coefficients=(0.0, 0.0, -4.0)) == 0.5  # scalar in, scalar out
    with pytest.raises(ValueError, match="give coefficients"):
        quadratic_in_load(1.0)
    with pytest.raises(ValueError, match="not both"):
        quadratic_in_load(1.0, coefficients=(0, 0, 0), loads=[0, 1, 2], values=[0, 0, 0])


def test_quadratic_coefficients_from_states_is_exact():
    rng = np.random.default_rng(6)
    n = 40
    e_a, e_b = rng.normal(scale=1e-3, size=(2, n, 3))
    p_a, p_b = rng.normal(scale=1e-3, size=(2, n))
    mat = {"lam": LAM, "mu": MU, "alpha": ALPHA, "gamma": 1e-3, "gamma_alpha": 1.25}
    l0, l1 = 0.5, 2.0  # state(λ) = e_a + λ e_b
    A, B, C = quadratic_coefficients_from_states(
        e_a + l0 * e_b, p_a + l0 * p_b, e_a + l1 * e_b, p_a + l1 * p_b, loads=(l0, l1), **mat
    )
    for x in (-1.0, 0.0, 0.7, 3.0, 10.0):
        direct = topological_derivative_energy(e_a + x * e_b, p_a + x * p_b, **mat)
        # D_T J is exactly quadratic in λ; difference is rounding, amplified by λ² ≤ 100.
        np.testing.assert_allclose(A + B * x + C * x * x, direct, rtol=0, atol=1e-16 * (1 + x * x))


def test_kappa_from_fracture_energy():
    assert kappa_from_fracture_energy(100.0, 0.025) == pytest.approx(2 / np.pi * 4000.0, rel=1e-15)
    assert kappa_from_fracture_energy(60.0, 0.0625, c=1.0) == pytest.approx(960.0, rel=1e-15)
    np.testing.assert_allclose(
        kappa_from_fracture_energy(np.array([1.0, 2.0]), 0.5, c=1.0), [2.0, 4.0], rtol=1e-15
    )
    with pytest.raises(ValueError, match="delta"):
        kappa_from_fracture_energy(1.0, 0.0)


def test_docstring_examples():
    result = doctest.testmod(td, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted >= 7  # one example per public function
    assert result.failed == 0


# --- independent check: FEM energy difference of a small inclusion -------------------------------
FEM_EPS = 0.06  # inclusion radius; physics.md: ratios 0.999-1.004 at ε = 0.06


class _InclusionFEM:
    """P2 plane-strain elasticity on [-1,1]², graded to h ≈ 0.002 near the origin.

    Dirichlet u = E0 x on the whole boundary, inclusion = elements with centroid in
    |x| < ε with stiffness γC, initial stress s_γ and Biot term α_γ p (cell-wise constant).
    Energy Π(u) = ½∫C_γ ε(u):ε(u) + ∫s_γ:ε(u) - ∫α_γ p div u (no boundary work: Dirichlet).
    """

    def __init__(self, lam: float, mu: float, eps: float = FEM_EPS):
        skfem = pytest.importorskip("skfem")
        from scipy.sparse.linalg import splu
        from skfem.helpers import ddot, div, sym_grad, trace

        self._splu = splu
        m = skfem.MeshTri.init_tensor(np.linspace(-1, 1, 9), np.linspace(-1, 1, 9))
        # h = 0.25 → 0.25/2^7 ≈ 0.002 for |x| < 0.1 (≈30 elements across ε = 0.06).
        for radius in (0.9, 0.6, 0.4, 0.25, 0.15, 0.1, 0.1):
            c = m.p[:, m.t].mean(axis=1)
            m = m.refined(np.nonzero(np.hypot(*c) < radius)[0])
        self.mesh = m
        self.basis = skfem.Basis(m, skfem.ElementVector(skfem.ElementTriP2()))
        self.basis0 = self.basis.with_element(skfem.ElementTriP0())
        x0, x1, x2 = (m.p[:, m.t[i]] for i in range(3))
        d1, d2 = x1 - x0, x2 - x0
        area = 0.5 * np.abs(d1[0] * d2[1] - d1[1] * d2[0])
        self.inclusion = np.hypot(*m.p[:, m.t].mean(axis=1)) < eps
        self.area_inclusion = float(area[self.inclusion].sum())

        @skfem.BilinearForm
        def stiffness(u, v, w):
            eu, ev = sym_grad(u), sym_grad(v)
            return w.g * (lam * trace(eu) * trace(ev) + 2.0 * mu * ddot(eu, ev))

        @skfem.LinearForm
        def load(v, w):
            ev = sym_grad(v)
            return w.sxx * ev[0, 0] + w.syy * ev[1, 1] + 2.0 * w.sxy * ev[0, 1] - w.ap * div(v)

        self._stiffness, self._load = stiffness, load
        self.D = self.basis.get_dofs().all()
        self.I = self.basis.complement_dofs(self.D)
        ix, iy = self.basis.split_indices()
        X = self.basis.doflocs
        self.u0 = np.zeros(self.basis.N)  # u = E0 x (exact in P2)
        self.u0[ix] = E0_TENSOR[0] @ X[:, ix]
        self.u0[iy] = E0_TENSOR[1] @ X[:, iy]
        self._factor_cache: dict[float, tuple] = {}
        self._K0 = None

    def _cellwise(self, inside: float, outside: float):
        return self.basis0.interpolate(np.where(self.inclusion, inside, outside))

    def _matrix(self, gamma: float):
        if gamma not in self._factor_cache:
            K = self._stiffness.assemble(self.basis, g=self._cellwise(gamma, 1.0))
            lu = self._splu(
                K[self.I][:, self.I].tocsc(),
                permc_spec="MMD_AT_PLUS_A",
                options={"SymmetricMode": True},
            )
            self._factor_cache[gamma] = (K, lu)
        return self._factor_cache[gamma]

    def _rhs(self, s_in, s_out, ap_in, ap_out):
        w = {k: self._cellwise(s_in[i], s_out[i]) for i, k in enumerate(("sxx", "syy", "sxy"))}
        return self._load.assemble(self.basis, ap=self._cellwise(ap_in, ap_out), **w)

    def energy_change_density(self, gamma, s_in=(0, 0, 0), s_out=(0, 0, 0), ap_in=0, ap_out=0):
        """(Π_ε(u_ε) - Π_0(u_0))/|B_ε| with each u the minimiser of its own problem."""
        # Unperturbed problem: homogeneous, so u_0 = E0 x is its exact minimiser.
        if self._K0 is None:
            self._K0 = self._stiffness.assemble(self.basis, g=self._cellwise(1.0, 1.0))
        K0 = self._K0
        F0 = self._rhs(s_out, s_out, ap_out, ap_out)
        residual = (K0 @ self.u0 + F0)[self.I]
        assert np.abs(residual).max() < 1e-12 * np.abs(F0).max() + 1e-15  # u_0 is stationary
        pi0 = 0.5 * self.u0 @ (K0 @ self.u0) + F0 @ self.u0
        # Perturbed problem.
        K, lu = self._matrix(gamma)
        F = self._rhs(s_in, s_out, ap_in, ap_out)
        u = self.u0.copy()
        u[self.I] = lu.solve(-F[self.I] - K[self.I][:, self.D] @ self.u0[self.D])
        pi = 0.5 * u @ (K @ u) + F @ u
        return (pi - pi0) / self.area_inclusion


@cache
def _fem(nu: float) -> _InclusionFEM:
    return _InclusionFEM(*lame(E_YOUNG, nu))


# 3 %: the asymptotic expansion has an O(ε)-relative remainder (boundary at distance 1, the
# polygonal inclusion made of whole elements) plus discretisation error; physics.md measured
# ≤ 1.4 % for ε = 0.04-0.08 with this set-up (≤ 0.4 % at ε = 0.06).
FEM_RTOL = 0.03


@pytest.mark.slow
@pytest.mark.parametrize(("gamma", "gamma_alpha", "p", "expected"), TABLE)
def test_fem_energy_change_matches_formula(gamma, gamma_alpha, p, expected):
    fem = _fem(NU)
    fem_value = fem.energy_change_density(gamma, ap_in=gamma_alpha * ALPHA * p, ap_out=ALPHA * p)
    formula = td_energy(E0, p, gamma, gamma_alpha)
    assert fem_value == pytest.approx(formula, rel=FEM_RTOL)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("s0", "zeta"),
    [
        ((-0.8e-3, -0.8e-3, 0.0), 1.25),  # pressure written as initial stress, ν ≠ 1/4
        ((-1.0e-3, -0.4e-3, 0.3e-3), 1e-3),  # deviatoric in-situ stress degraded like C (ζ = γ)
        ((-1.0e-3, -0.4e-3, 0.3e-3), 0.5),  # partially degraded
    ],
)
def test_fem_energy_change_prestress(s0, zeta):
    # ν = 0.3 so that a ≠ b and the I⊗I part of P_γ (c_II ≠ 0) is exercised as well.
    nu, gamma = 0.3, 1e-3
    lam, mu = lame(E_YOUNG, nu)
    fem = _fem(nu)
    s_in = tuple(zeta * s for s in s0)
    fem_value = fem.energy_change_density(gamma, s_in=s_in, s_out=s0)
    formula = topological_derivative_prestress(E0, lam=lam, mu=mu, gamma=gamma, s0=s0, zeta=zeta)
    assert fem_value == pytest.approx(formula, rel=FEM_RTOL)  # same reasons as FEM_RTOL

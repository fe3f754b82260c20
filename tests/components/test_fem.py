"""Factorisations: low-rank updates after a damage change are exact to solver tolerance.

[TEST_1] the split ``Δ = −C Cᵀ`` of a damage change reproduces Δ and has its rank
(3 per damaged P1 cell inside intact rock, fewer where damaged cells share vertices);
[TEST_2] a factorisation refreshed after damaging cells solves like a fresh factorisation of the
new matrix (CHOLMOD: in-place update; SuperLU: a new factorisation);
[TEST_3] a corrupted update is caught by the residual check and refactorised, not returned;
[TEST_4] contact toggles (cells of a band closing, ρ0 → 1, while tip cells open, ρ → ρ0, some of
them neighbours) split block by block into an update and a downdate that reproduce the change,
and the updated factor solves like a fresh one without refactorising;
[TEST_5] a large change after updates refactorises from the kept symbolic analysis (the same
fill-reducing permutation; an updated CHOLMOD factor is simplicial, and refactorising it in place
would stay simplicial) and solves like a fresh factorisation.

Reference for [TEST_2]: a fresh SuperLU factorisation (independent of CHOLMOD). The damaged
matrices have ρ0 = 1e-5 in a band, i.e. condition numbers ~1e10; both solves reach residuals
≈ 1e-11, so solutions agree to ~1e-6 relative at worst (κ·residual); 1e-6 is that bound.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from components.fem import (
    UPDATE_RESIDUAL_TOL,
    Factorization,
    definite_blocks,
    definite_low_rank,
    refactor,
    signed_low_rank,
)
from components.materials import PoroMaterial
from components.mechanics import Fixed, MechanicsParams, MechanicsSolver, Roller, Traction
from components.mesh import rectangle

try:
    import sksparse.cholmod  # noqa: F401

    HAVE_CHOLMOD = True
except ImportError:
    HAVE_CHOLMOD = False

RHO0 = 1e-5


def _mechanics(size: float = 0.05) -> MechanicsSolver:
    d = rectangle(1.0, 1.0, size)
    mat = PoroMaterial.uniform(d.n_cells, E=1e10, nu=1 / 3, alpha=0.1, biot_modulus=3.7e10,
                               permeability=1e-15, viscosity=1e-3)
    bcs = (Fixed(boundary="bottom"), Roller(boundary="left"), Traction(boundary="top", traction=(0.0, -5e5)))
    m = MechanicsSolver(d, mat, MechanicsParams(boundary_conditions=bcs))
    m.setup(0.0)
    return m


def _reduced_stiffness(m: MechanicsSolver, rho: np.ndarray) -> sp.csc_matrix:
    m.set("stiffness_factor", rho)
    K = m.system().K
    return (m._Tt @ K @ m._T).tocsc()


def _band(m: MechanicsSolver) -> np.ndarray:
    c = m.domain.centroids
    return (np.abs(c[:, 1] - 0.5) < 0.03) & (np.abs(c[:, 0] - 0.5) < 0.2)


def _tip_cells(m: MechanicsSolver, damaged: np.ndarray, k: int) -> np.ndarray:
    c = m.domain.centroids
    d = np.hypot(c[:, 0] - 0.72, c[:, 1] - 0.5)
    d[damaged] = np.inf
    return np.argsort(d)[:k]


def test_low_rank_split_reproduces_the_change_and_its_rank():
    m = _mechanics()
    rho = np.ones(m.n_cells)
    K0 = _reduced_stiffness(m, rho)
    one = np.zeros(m.n_cells, dtype=bool)
    one[_tip_cells(m, one, 1)] = True
    rho1 = np.where(one, RHO0, 1.0)
    delta = _reduced_stiffness(m, rho1) - K0
    c, sign = definite_low_rank(delta)
    # P1 element stiffness has rank 3 (6 dofs − 3 rigid modes); damage only softens: sign −1
    assert (c.shape[1], sign) == (3, -1)
    err = abs(sign * (c @ c.T) - delta).max()
    assert err <= 1e-12 * abs(delta).max()  # round-off of the eigen-split of a 6×6 block


def _check_refresh(backend: str) -> None:
    m = _mechanics()
    rng = np.random.default_rng(7)
    damaged = _band(m)
    rho = np.where(damaged, RHO0, 1.0)
    f = Factorization(_reduced_stiffness(m, rho), backend=backend)
    for _ in range(6):  # six nucleations of 4 cells each at the tip
        damaged[_tip_cells(m, damaged, 4)] = True
        rho = np.where(damaged, RHO0, 1.0)
        K = _reduced_stiffness(m, rho)
        f = refactor(f, K)
        b = rng.standard_normal(K.shape[0])
        x_ref = spla.splu(K, permc_spec="MMD_AT_PLUS_A").solve(b)
        x = f.solve(b)
        assert np.linalg.norm(x - x_ref) <= 1e-6 * np.linalg.norm(x_ref)
        assert np.linalg.norm(K @ x - b) <= UPDATE_RESIDUAL_TOL * np.linalg.norm(b)
    if backend == "cholmod":
        assert (f.n_factorizations, f.n_updates, f.n_fallbacks) == (1, 6, 0)


def test_superlu_refresh_is_a_fresh_factorisation():
    _check_refresh("superlu")


@pytest.mark.skipif(not HAVE_CHOLMOD, reason="scikit-sparse (CHOLMOD) not installed")
def test_cholmod_update_solves_like_a_fresh_factorisation():
    _check_refresh("cholmod")


@pytest.mark.skipif(not HAVE_CHOLMOD, reason="scikit-sparse (CHOLMOD) not installed")
def _band_factor_updated_at_tip(m: MechanicsSolver):
    """(factorisation, damage, K0, K1): CHOLMOD factor of the damaged band's stiffness K0,
    updated in place for 4 more damaged cells at the tip (K1)."""
    damaged = _band(m)
    K0 = _reduced_stiffness(m, np.where(damaged, RHO0, 1.0))
    f = Factorization(K0, backend="cholmod")
    damaged[_tip_cells(m, damaged, 4)] = True
    K1 = _reduced_stiffness(m, np.where(damaged, RHO0, 1.0))
    return f.refreshed(K1), damaged, K0, K1


def test_a_corrupted_update_is_refactorised():
    m = _mechanics()
    f, _, K0, K1 = _band_factor_updated_at_tip(m)
    c, _ = definite_low_rank(K1 - K0)
    f._chol.update_inplace(c, subtract=False)  # undo the change behind the object's back
    b = np.ones(K1.shape[0])
    x = f.solve(b)
    assert f.n_fallbacks == 1
    assert np.linalg.norm(K1 @ x - b) <= UPDATE_RESIDUAL_TOL * np.linalg.norm(b)


def _toggles(m: MechanicsSolver) -> tuple[np.ndarray, np.ndarray]:
    """(ρ before, ρ after): the band's left third closes, 6 tip cells open, one of them next to
    a closing cell (a block that switches both ways)."""
    band = _band(m)
    c = m.domain.centroids
    before = np.where(band, RHO0, 1.0)
    after = before.copy()
    closing = band & (c[:, 0] < 0.4)
    after[closing] = 1.0
    after[_tip_cells(m, band, 6)] = RHO0
    # an intact cell touching a closing one opens: the mixed block
    t = m.domain.mesh.t
    shares = np.isin(t, t[:, np.flatnonzero(closing)]).any(axis=0) & ~band
    after[np.flatnonzero(shares)[0]] = RHO0
    return before, after


def test_contact_toggles_split_into_an_update_and_a_downdate():
    m = _mechanics()
    before, after = _toggles(m)
    delta = _reduced_stiffness(m, after) - _reduced_stiffness(m, before)
    pos, neg = definite_blocks(delta)
    assert pos.shape[1] > 0  # cells stiffen (close) ...
    assert neg.shape[1] > 0  # ... and soften (open)
    err = abs(pos @ pos.T - neg @ neg.T - delta).max()
    assert err <= 1e-12 * abs(delta).max()  # round-off of LDLᵀ on blocks of a few 6×6 elements
    # a mixed 2-cell block alone is indefinite, yet splits without pivoting
    d = sp.csc_matrix(np.array([[2.0, 1.0, 0.0], [1.0, -1.0, 0.5], [0.0, 0.5, 1.0]]))
    assert definite_low_rank(d) is None
    p, q = signed_low_rank(d)
    assert abs(p @ p.T - q @ q.T - d).max() <= 1e-14


@pytest.mark.skipif(not HAVE_CHOLMOD, reason="scikit-sparse (CHOLMOD) not installed")
def test_contact_toggles_update_the_factor_and_solve_like_a_fresh_one():
    m = _mechanics()
    before, after = _toggles(m)
    K0, K1 = _reduced_stiffness(m, before), _reduced_stiffness(m, after)
    f = Factorization(K0, backend="cholmod").refreshed(K1)
    assert (f.n_factorizations, f.n_updates) == (1, 1)  # no refactorisation
    b = np.random.default_rng(3).standard_normal(K1.shape[0])
    x_ref = spla.splu(K1, permc_spec="MMD_AT_PLUS_A").solve(b)
    x = f.solve(b)
    assert f.n_fallbacks == 0
    assert np.linalg.norm(x - x_ref) <= 1e-6 * np.linalg.norm(x_ref)  # κ·residual, as [TEST_2]
    assert np.linalg.norm(K1 @ x - b) <= UPDATE_RESIDUAL_TOL * np.linalg.norm(b)


@pytest.mark.parametrize("plate", [False, True], ids=["dofs dropped (row selection)", "rigid plate (merged dofs)"])
def test_reduced_stiffness_operator_equals_the_congruence(plate):
    from components.mechanics import RigidPlate

    d = rectangle(1.0, 1.0, 0.1)
    mat = PoroMaterial.uniform(d.n_cells, E=1e10, nu=0.25, alpha=0.8, biot_modulus=3.7e10,
                               permeability=1e-15, viscosity=1e-3)
    top = RigidPlate(boundary="top", force=-1e6) if plate else Traction(boundary="top", traction=(0.0, -1e6))
    m = MechanicsSolver(d, mat, MechanicsParams(boundary_conditions=(Fixed(boundary="bottom"),
                                                                     Roller(boundary="left"), top)))
    rho = np.random.default_rng(5).uniform(1e-5, 1.0, d.n_cells)
    alpha = np.random.default_rng(6).uniform(0.1, 1.0, d.n_cells)
    m.set("stiffness_factor", rho)
    m.set("biot_alpha", alpha)
    sysm = m.system()
    ref_K = (m._Tt @ sysm.K @ m._T).toarray()
    ref_B = (m._Tt @ sysm.B).toarray()
    # both sides sum the same element entries, in another order: 1e-12 of the largest entry
    assert np.abs(m._reduced_stiffness().toarray() - ref_K).max() <= 1e-12 * np.abs(ref_K).max()
    assert np.abs(m._op_TtB.matrix(alpha).toarray() - ref_B).max() <= 1e-12 * np.abs(ref_B).max()


def test_bad_backend_is_rejected():
    with pytest.raises(ValueError, match="backend"):
        Factorization(sp.eye(2, format="csc"), backend="mumps")


@pytest.mark.skipif(not HAVE_CHOLMOD, reason="scikit-sparse (CHOLMOD) not installed")
def test_a_large_change_after_updates_refactorises_from_the_symbolic_analysis():
    m = _mechanics()
    f, damaged, K0, _ = _band_factor_updated_at_tip(m)
    perm = Factorization(K0, backend="cholmod")._chol.P()  # the fill-reducing order of the pattern
    assert (f.n_factorizations, f.n_updates) == (1, 1)
    # half the cells change: more rows than the update bound, the same pattern
    rho = np.where(damaged, RHO0, 1.0)
    rho[::2] = 0.5
    K2 = _reduced_stiffness(m, rho)
    f = f.refreshed(K2)
    assert (f.n_factorizations, f.n_updates) == (2, 1)
    assert not f._simplicial
    assert np.array_equal(f._chol.P(), perm)  # the symbolic analysis of the same pattern
    b = np.random.default_rng(11).standard_normal(K2.shape[0])
    x_ref = spla.splu(K2, permc_spec="MMD_AT_PLUS_A").solve(b)
    x = f.solve(b)
    assert np.linalg.norm(x - x_ref) <= 1e-6 * np.linalg.norm(x_ref)  # κ·residual, as [TEST_2]
    assert np.linalg.norm(K2 @ x - b) <= UPDATE_RESIDUAL_TOL * np.linalg.norm(b)  # as the updated factors


def test_cellwise_rematrix_equals_a_fresh_matrix_bit_for_bit():
    """A nucleation changes α in a few cells; the mechanics' TᵀB is then recomputed on the
    entries those cells feed only (``CellwiseMatrix.rematrix``). It must be the fresh
    ``matrix`` to the last bit (a resumed run assembles afresh), leave the old matrix alone, and
    fall back to a fresh matrix above ``max_fraction`` of the cells changed."""
    m = _mechanics(0.05)
    op = m._op_TtB
    nc = m.n_cells
    rng = np.random.default_rng(11)
    alpha = np.full(nc, 0.1)
    A = op.matrix(alpha)
    for trial in range(5):
        new = alpha.copy()
        new[rng.choice(nc, 6 if trial < 4 else nc // 2, replace=False)] = 1.0
        before = A.data.copy()
        B = op.rematrix(A, alpha, new, max_fraction=0.05)
        fresh = op.matrix(new)
        assert np.array_equal(B.data, fresh.data)
        assert np.array_equal(B.indices, fresh.indices)
        assert np.array_equal(B.indptr, fresh.indptr)
        assert np.array_equal(A.data, before)  # the old matrix is not changed
        assert not np.array_equal(B.data, A.data)  # the change reached the matrix
        A, alpha = B, new
    # the mechanics keeps TᵀB this way across its solves
    m.setup(0.0)
    m.set("biot_alpha", alpha)
    m.do_step(0.0, 1.0)
    alpha2 = alpha.copy()
    alpha2[:3] = 0.5
    m.set("biot_alpha", alpha2)
    m.do_step(1.0, 1.0)
    assert np.array_equal(m._TtB.data, op.matrix(alpha2).data)

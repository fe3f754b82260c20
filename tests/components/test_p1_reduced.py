"""The reduced P1 mechanics operators built without the full ones, and a P1 solver without a basis.

[TEST_1] ``p1_assembly.reduced_elasticity_operator`` and ``reduced_biot_operator`` give bit for
bit the pattern, the weights and their index dtypes of ``components.fem.congruent_cellwise``
applied to the full closed-form operators (the path the mechanics solver took before): the same
products and sums per entry, in the same order, so exact equality is the claim, not a tolerance;
[TEST_2] they refuse (None) a reduction that merges dofs (a rigid plate), where
``congruent_cellwise`` takes its general path;
[TEST_3] a P1 ``MechanicsSolver`` builds no scikit-fem quadrature basis and no full operator in
its constructor, and the dofs of its constraints, its full operators (built on first use) and its
reduced operators are those of the quadrature-basis construction, exactly;
[TEST_4] P2 is unchanged: its reduced stiffness is the congruence of its full operators.

Mesh: a graded, refined and vertex-perturbed triangulation (no two cells alike, edges at all
angles), with per-cell Lamé constants that differ from cell to cell.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sp
from skfem import Basis, ElementTriP1, ElementVector, MeshTri

from components import p1_assembly as p1
from components.fem import CellwiseMatrix, congruent_cellwise
from components.materials import PoroMaterial
from components.mechanics import MechanicsSolver
from components.mechanics.params import Fixed, MechanicsParams, RigidPlate, Roller, Traction
from components.mesh import Domain


@pytest.fixture(scope="module")
def mesh() -> MeshTri:
    m = MeshTri.init_tensor(np.linspace(0.0, 2.0, 9), np.linspace(0.0, 1.0, 6)).refined(1)
    m = m.refined(np.flatnonzero(m.p[0, m.t].mean(axis=0) < 0.7))
    rng = np.random.default_rng(11)
    inner = ~np.isin(np.arange(m.p.shape[1]), m.boundary_nodes())
    p = m.p.copy()
    p[:, inner] += 0.02 * rng.standard_normal((2, int(inner.sum())))
    return MeshTri(p, m.t)


def assert_identical(a: CellwiseMatrix, b: CellwiseMatrix) -> None:
    for x, y in ((a.pattern, b.pattern), (a.weights, b.weights)):
        assert x.shape == y.shape
        for name in ("data", "indices", "indptr"):
            u, v = getattr(x, name), getattr(y, name)
            assert u.dtype == v.dtype, name
            np.testing.assert_array_equal(u, v)
        # bit for bit, signed zeros included
        np.testing.assert_array_equal(x.data.view(np.int64), y.data.view(np.int64))


def selection(n: int, fixed: np.ndarray) -> np.ndarray:
    reduce = np.full(n, -1, dtype=np.int64)
    free = np.setdiff1d(np.arange(n), fixed)
    reduce[free] = np.arange(free.size)
    return reduce


def test_reduced_operators_equal_the_congruence_bit_for_bit(mesh):
    """[TEST_1]"""
    rng = np.random.default_rng(3)
    nc, n = mesh.t.shape[1], mesh.p.shape[1]
    lam, mu = 1e9 * (1 + rng.random(nc)), 2e9 * (1 + rng.random(nc))
    reduce = selection(2 * n, np.concatenate([2 * mesh.boundary_nodes(), [1, 7]]))
    n_red = int(reduce.max()) + 1
    lam_op, mu_op = p1.elasticity_operators(mesh)
    ref = congruent_cellwise([(lam_op, lam), (mu_op, mu)], reduce, n_red)
    assert_identical(p1.reduced_elasticity_operator(mesh, lam, mu, reduce, n_red), ref)
    ref_b = congruent_cellwise([(p1.biot_operator(mesh), np.ones(nc))], reduce, n_red,
                               col_reduce=np.arange(n), n_red_cols=n)
    assert_identical(p1.reduced_biot_operator(mesh, reduce, n_red), ref_b)


def test_merging_reduction_is_refused(mesh):
    """[TEST_2]"""
    n = 2 * mesh.p.shape[1]
    reduce = np.arange(n, dtype=np.int64)
    reduce[-3:] = n - 3  # three dofs on one rigid-plate unknown
    nc = mesh.t.shape[1]
    assert p1.reduced_elasticity_operator(mesh, np.ones(nc), np.ones(nc), reduce, n - 2) is None
    assert p1.reduced_biot_operator(mesh, reduce, n - 2) is None


def _solver(mesh: MeshTri, element: str, *, plate: bool = False) -> MechanicsSolver:
    left = lambda x: np.isclose(x[0], 0.0)  # noqa: E731
    top = lambda x: np.isclose(x[1], 1.0)  # noqa: E731
    bottom = lambda x: np.isclose(x[1], 0.0)  # noqa: E731
    dom = Domain(mesh=mesh, boundaries={k: mesh.facets_satisfying(f, boundaries_only=True)
                                        for k, f in (("left", left), ("top", top), ("bottom", bottom))})
    rng = np.random.default_rng(5)
    mat = PoroMaterial.uniform(dom.n_cells, E=1e9, nu=0.25, alpha=1.0, biot_modulus=1e10,
                               permeability=1e-15, viscosity=1e-3)
    mat = dataclasses.replace(mat, E=mat.E * (1 + rng.random(dom.n_cells)))  # λ_T, μ_T differ per cell
    load = RigidPlate(boundary="top", force=1e6) if plate else Traction(boundary="top", traction=(1e5, -1e6))
    bcs = (Fixed(boundary="left"), Roller(boundary="bottom"), load)
    return MechanicsSolver(dom, mat, MechanicsParams(boundary_conditions=bcs, element=element))


def test_p1_solver_without_basis_has_the_same_operators(mesh, monkeypatch):
    """[TEST_3]"""
    built = []
    original = Basis.__init__

    def counting(self, *args, **kwargs):
        built.append(type(self).__name__)
        original(self, *args, **kwargs)

    monkeypatch.setattr(Basis, "__init__", counting)
    m = _solver(mesh, "P1")
    assert "CellBasis" not in built  # only the traction's FacetBasis
    assert not {"_op_lam", "_op_mu", "_op_B", "basis"} & set(vars(m))
    monkeypatch.setattr(Basis, "__init__", original)
    basis = Basis(mesh, ElementVector(ElementTriP1()), intorder=1)
    assert m.ndof == basis.N
    for name in ("left", "top", "bottom"):
        for comp in (0, 1):
            np.testing.assert_array_equal(m._dofs(name, comp),
                                          basis.get_dofs(m.domain._boundary(name)).all(f"u^{comp + 1}"))
    np.testing.assert_array_equal(m.basis.nodal_dofs, basis.nodal_dofs)  # built on first use
    lam_op, mu_op = p1.elasticity_operators(mesh)
    assert_identical(m._op_lam, lam_op)
    assert_identical(m._op_mu, mu_op)
    assert_identical(m._op_B, p1.biot_operator(mesh))
    nc = m.domain.n_cells
    ref = congruent_cellwise([(lam_op, m.material.lam * np.ones(nc)), (mu_op, m.material.mu * np.ones(nc))],
                             m._reduce, m._T.shape[1])
    assert_identical(m._op_Kred, ref)
    rho = np.linspace(0.1, 1.0, nc)
    K = m._op_lam.matrix(rho * m.material.lam) + m._op_mu.matrix(rho * m.material.mu)
    Kr = (m._T.T @ K @ m._T).toarray()
    # the congruence by a sparse product sums the same entries in another order: rounding only
    assert np.abs(m._op_Kred.matrix(rho).toarray() - Kr).max() <= 1e-12 * np.abs(Kr).max()


@pytest.mark.parametrize(("element", "plate"), [("P2", False), ("P1", True)])
def test_other_paths_keep_the_congruence(mesh, element, plate):
    """[TEST_4] P2 and a rigid plate (dofs merged): the reduced stiffness is TᵀKT."""
    m = _solver(mesh, element, plate=plate)
    nc = m.domain.n_cells
    rho = np.linspace(0.1, 1.0, nc)
    K = m._op_lam.matrix(rho * m.material.lam) + m._op_mu.matrix(rho * m.material.mu)
    Kr = (m._T.T @ K @ m._T).toarray()
    # a sum of the same products in another order: rounding only
    assert np.abs(m._op_Kred.matrix(rho).toarray() - Kr).max() <= 1e-12 * np.abs(Kr).max()
    B = m._op_B.matrix(np.ones(nc))
    TtB = (m._T.T @ B).toarray()
    assert np.abs(m._op_TtB.matrix(np.ones(nc)).toarray() - TtB).max() <= 1e-12 * np.abs(TtB).max()
    assert isinstance(m._op_Kred.pattern, sp.csr_matrix)

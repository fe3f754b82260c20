"""P1 assembly without a triplet sort, and in closed form, against scikit-fem's quadrature.

[TEST_1] ``CellwiseMatrix.from_form`` on P1 bases (the slots from the vertex adjacency,
:func:`components.p1_assembly.form_entry_layout`) gives bit for bit the pattern and weights of the
reference path (the same scikit-fem element values mapped by ``components.fem._entry_map``, a
sort of the triplets): same values, same summation order, so exactly equal; so do the flow's
closed-form Darcy and mass operators, which repeat scikit-fem's quadrature operations;
[TEST_2] the closed-form λ, μ and Biot operators and the cell-mean strain operators equal the
quadrature of the forms of ``components.mechanics.forms`` to 1e-12 relative, on the same pattern;
[TEST_3] they are P1 elasticity: the stiffness annihilates the three rigid-body modes and gives
the exact strain energy of a linear displacement field;
[TEST_4] other elements (P2) and partial bases fall back to the reference path.

Meshes: a graded, refined and vertex-perturbed triangulation (no two cells alike, edges at all
angles), so that no entry is exact by symmetry.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from skfem import Basis, ElementTriP1, ElementTriP2, ElementVector, MeshTri

from components import p1_assembly as p1
from components.fem import CellwiseMatrix, _entry_map, cell_areas, cellwise_vector_operator
from components.flow import forms as flow_forms
from components.mechanics import forms as mech_forms

#: closed form against quadrature: both evaluate the same constant integrand with ≈ 10 flops
#: per entry in a different order, so they differ by a few ulps (≈ 1e-15 measured); 1e-12 of the
#: largest entry is that with a wide margin, and far below any discretisation effect
CLOSED_FORM_RTOL = 1e-12


@pytest.fixture(scope="module")
def mesh() -> MeshTri:
    m = MeshTri.init_tensor(np.linspace(0.0, 2.0, 9), np.linspace(0.0, 1.0, 6)).refined(1)
    m = m.refined(np.flatnonzero(m.p[0, m.t].mean(axis=0) < 0.7))  # graded: hanging-free closure
    rng = np.random.default_rng(7)
    inner = ~np.isin(np.arange(m.p.shape[1]), m.boundary_nodes())
    p = m.p.copy()
    p[:, inner] += 0.02 * rng.standard_normal((2, int(inner.sum())))
    return MeshTri(p, m.t)


@pytest.fixture(scope="module")
def bases(mesh):
    vec = Basis(mesh, ElementVector(ElementTriP1()), intorder=1)
    return {"vector": vec, "pressure": Basis(mesh, ElementTriP1(), quadrature=vec.quadrature),
            "scalar": Basis(mesh, ElementTriP1(), intorder=2)}


def reference(form, ubasis, vbasis=None) -> CellwiseMatrix:
    """The pre-existing path: scikit-fem triplets, slots by a sort (``_entry_map``)."""
    vb = ubasis if vbasis is None else vbasis
    idx, data, shape, _ = form._assemble(ubasis, vb)
    cell = np.arange(data.size) % ubasis.nelems
    return CellwiseMatrix._from_map(_entry_map(idx[0], idx[1], shape), data, cell, shape, ubasis.nelems)


def assert_same_structure(a: sp.csr_matrix, b: sp.csr_matrix) -> None:
    assert a.shape == b.shape
    np.testing.assert_array_equal(a.indptr, b.indptr)
    np.testing.assert_array_equal(a.indices, b.indices)


def assert_same_operator(a: CellwiseMatrix, b: CellwiseMatrix, *, rtol: float) -> None:
    assert_same_structure(a.pattern, b.pattern)
    assert_same_structure(a.weights, b.weights)
    scale = np.abs(b.weights.data).max()
    np.testing.assert_allclose(a.weights.data, b.weights.data, rtol=0.0, atol=rtol * scale)


CASES = {
    "darcy": (flow_forms.darcy, "scalar", None),
    "mass": (flow_forms.mass, "scalar", None),
    "lambda": (mech_forms.lambda_part, "vector", None),
    "mu": (mech_forms.mu_part, "vector", None),
    "biot": (mech_forms.biot_coupling, "pressure", "vector"),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_from_form_on_p1_is_bitwise_the_sorted_reference(bases, name):
    """[TEST_1]"""
    form, u, v = CASES[name]
    ub, vb = bases[u], (bases[v] if v else None)
    assert p1.form_entry_layout(ub, vb or ub, form._assemble(ub, vb or ub)[0]) is not None  # the fast path runs
    fast = CellwiseMatrix.from_form(form, ub, vb)
    ref = reference(form, ub, vb)
    assert_same_operator(fast, ref, rtol=0.0)  # the same numbers in the same order: exactly equal
    coeff = np.random.default_rng(1).uniform(0.5, 2.0, ub.nelems)
    np.testing.assert_array_equal(fast.matrix(coeff).data, ref.matrix(coeff).data)


@pytest.mark.parametrize("name", ["darcy", "mass"])
def test_closed_form_flow_operators_are_bitwise_the_quadrature(bases, mesh, name):
    """[TEST_1] the closed forms repeat scikit-fem's products and sums (intorder 2): exactly equal."""
    closed = {"darcy": p1.darcy_operator, "mass": p1.mass_operator}[name](mesh)
    form, u, _ = CASES[name]
    assert_same_operator(closed, reference(form, bases[u]), rtol=0.0)


def test_cell_mean_mass_is_bitwise_the_triplet_reference(mesh):
    """[TEST_1] |T|/9 for every vertex pair of a cell, from the adjacency instead of COO triplets."""
    t, nt, n = mesh.t, mesh.t.shape[1], mesh.p.shape[1]
    rows = np.concatenate([t[i] for i in range(3) for _ in range(3)])
    cols = np.concatenate([t[j] for _ in range(3) for j in range(3)])
    ref = CellwiseMatrix.from_coo(rows, cols, np.tile(cell_areas(mesh) / 9.0, 9), np.tile(np.arange(nt), 9),
                                  (n, n), nt)
    assert_same_operator(CellwiseMatrix.cell_mean_mass(mesh), ref, rtol=0.0)


def test_closed_form_elasticity_and_biot_equal_the_quadrature(mesh, bases):
    """[TEST_2]"""
    lam, mu = p1.elasticity_operators(mesh)
    assert_same_operator(lam, reference(mech_forms.lambda_part, bases["vector"]), rtol=CLOSED_FORM_RTOL)
    assert_same_operator(mu, reference(mech_forms.mu_part, bases["vector"]), rtol=CLOSED_FORM_RTOL)
    biot = reference(mech_forms.biot_coupling, bases["pressure"], bases["vector"])
    assert_same_operator(p1.biot_operator(mesh), biot, rtol=CLOSED_FORM_RTOL)


def test_closed_form_strain_operators_equal_the_quadrature(mesh, bases):
    """[TEST_2] ∫_T ε_ij(v) / |T| by quadrature, zeros dropped as the scaled product drops them."""
    inv_a = sp.diags(1.0 / cell_areas(mesh))
    for k, (i, j) in enumerate(((0, 0), (1, 1), (0, 1))):
        ref = (inv_a @ cellwise_vector_operator(mech_forms.strain_component(i, j), bases["vector"]).T).tocsr()
        ref.sort_indices()
        new = p1.strain_operators(mesh)[k]
        assert_same_structure(new, ref)
        np.testing.assert_allclose(new.data, ref.data, rtol=0.0, atol=CLOSED_FORM_RTOL * np.abs(ref.data).max())


def test_gradient_operators_equal_the_basis_gradients(mesh):
    """[TEST_2] cell gradients of a P1 field: exact for a linear field, equal to scikit-fem's."""
    gx, gy = p1.gradient_operators(mesh)
    f = 3.0 * mesh.p[0] - 2.0 * mesh.p[1] + 1.0
    np.testing.assert_allclose(gx @ f, 3.0, rtol=1e-12)  # 1e-12: a few ulps of the affine map
    np.testing.assert_allclose(gy @ f, -2.0, rtol=1e-12)
    b0 = Basis(mesh, ElementTriP1(), intorder=0)
    for k, g in enumerate((gx, gy)):
        ref = sp.csr_matrix((np.concatenate([b0.basis[a][0].grad[k][:, 0] for a in range(3)]),
                             (np.tile(np.arange(mesh.t.shape[1]), 3), mesh.t.reshape(-1))), shape=g.shape)
        np.testing.assert_allclose(g.toarray(), ref.toarray(), rtol=0.0, atol=CLOSED_FORM_RTOL * abs(ref).max())


def test_closed_form_stiffness_is_p1_elasticity(mesh):
    """[TEST_3] rigid modes have zero energy; u = G x has energy (λ tr(ε)² + 2μ ε:ε)·area."""
    lam_op, mu_op = p1.elasticity_operators(mesh)
    nt = mesh.t.shape[1]
    lam, mu = 2.0, 3.0
    K = lam_op.matrix(np.full(nt, lam)) + mu_op.matrix(np.full(nt, mu))
    x, y = mesh.p

    def field(ux, uy):
        u = np.empty(2 * x.size)
        u[0::2], u[1::2] = ux, uy
        return u

    rigid = [field(np.ones_like(x), 0 * x), field(0 * x, np.ones_like(x)), field(-y, x)]
    scale = np.abs(K.data).max() * np.abs(x).max() ** 2
    for r in rigid:
        assert np.abs(K @ r).max() <= 1e-12 * scale  # 1e-12: round-off of sums of O(1) entries
    G = np.array([[0.3, -0.7], [1.1, 0.4]])
    u = field(G[0, 0] * x + G[0, 1] * y, G[1, 0] * x + G[1, 1] * y)
    eps = 0.5 * (G + G.T)
    area = cell_areas(mesh).sum()
    expected = (lam * np.trace(eps) ** 2 + 2 * mu * np.sum(eps * eps)) * area
    assert u @ (K @ u) == pytest.approx(expected, rel=1e-12)  # exact for P1 up to round-off


def test_p2_and_partial_bases_fall_back_to_the_reference(mesh):
    """[TEST_4]"""
    p2 = Basis(mesh, ElementVector(ElementTriP2()), intorder=2)
    assert p1.p1_components(p2) is None
    part = Basis(mesh, ElementTriP1(), elements=np.arange(10))
    assert p1.p1_components(part) is None
    assert_same_operator(CellwiseMatrix.from_form(mech_forms.lambda_part, p2),
                         reference(mech_forms.lambda_part, p2), rtol=0.0)


def test_p1_mesh_is_cached_per_mesh_object(mesh):
    assert p1.p1_mesh(mesh) is p1.p1_mesh(mesh)
    other = MeshTri(mesh.p.copy(), mesh.t.copy())
    assert p1.p1_mesh(other) is not p1.p1_mesh(mesh)


def test_non_triangle_mesh_is_refused():
    from skfem import MeshQuad

    with pytest.raises(ValueError, match="P1 triangles need 3"):
        p1.p1_mesh(MeshQuad())


def test_closed_form_mechanics_operators_equal_the_quadrature(mesh, bases):
    """[TEST_2] the closed-form λ, μ, Biot and strain operators the P1 solver takes equal scikit-fem's
    quadrature of the forms (:func:`forms.skfem_cellwise_operators`, the path of other elements)."""
    lam, mu = p1.elasticity_operators(mesh)
    fast = mech_forms.CellwiseOperators(lam=lam, mu=mu, biot=p1.biot_operator(mesh),
                                        strain=p1.strain_operators(mesh))
    ref = mech_forms.skfem_cellwise_operators(bases["vector"], bases["pressure"])
    for name in ("lam", "mu", "biot"):
        assert_same_operator(getattr(fast, name), getattr(ref, name), rtol=CLOSED_FORM_RTOL)
    # the closed form differs from the quadrature in the last bits somewhere: it is another computation
    assert not np.array_equal(fast.mu.weights.data, ref.mu.weights.data)
    for a, b in zip(fast.strain, ref.strain, strict=True):
        b = b.copy()
        b.sort_indices()
        assert_same_structure(a, b)
        np.testing.assert_allclose(a.data, b.data, rtol=0.0, atol=CLOSED_FORM_RTOL * np.abs(b.data).max())

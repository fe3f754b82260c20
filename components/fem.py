"""Finite-element plumbing shared by the components: cell-wise operators and factorisations.

The expensive part of a coupled step must be linear solves only (physics.md §1 of
performance.md). Matrices whose coefficients change per cell (damage ρ, permeability k,
Biot α) are therefore assembled **once** per unit coefficient: for a bilinear form
``a_c(u, v) = Σ_T c_T a_T(u, v)`` the CSR data vector is a fixed sparse matrix ``P``
(nnz × n_cells) times the coefficient vector ``c``. Re-weighting after a damage update is one
sparse mat-vec instead of an assembly.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray
from skfem import Basis, BilinearForm, LinearForm

__all__ = [
    "CellwiseMatrix",
    "Factorization",
    "cell_areas",
    "cell_average_operator",
    "cellwise_vector_operator",
]


def cell_areas(mesh) -> NDArray[np.float64]:
    """Areas of the triangles of ``mesh`` [m^2]."""
    p, t = mesh.p, mesh.t
    a = p[:, t[1]] - p[:, t[0]]
    b = p[:, t[2]] - p[:, t[0]]
    return 0.5 * np.abs(a[0] * b[1] - a[1] * b[0])


def cell_average_operator(mesh) -> sp.csr_matrix:
    """Sparse (n_cells × n_vertices) matrix giving the cell mean of a P1 nodal field."""
    nt = mesh.t.shape[1]
    rows = np.repeat(np.arange(nt), 3)
    cols = mesh.t.T.reshape(-1)
    return sp.csr_matrix((np.full(3 * nt, 1.0 / 3.0), (rows, cols)), shape=(nt, mesh.p.shape[1]))


@dataclass
class CellwiseMatrix:
    """A sparse matrix ``Σ_T c_T A_T`` with a fixed pattern, re-weighted by one mat-vec.

    Examples
    --------
    >>> from skfem import MeshTri, Basis, ElementTriP1, BilinearForm
    >>> from skfem.helpers import dot, grad
    >>> basis = Basis(MeshTri(), ElementTriP1())
    >>> lap = BilinearForm(lambda u, v, w: dot(grad(u), grad(v)))
    >>> op = CellwiseMatrix.from_form(lap, basis)
    >>> A = op.matrix(np.ones(basis.mesh.t.shape[1]))
    >>> bool(np.allclose(A.toarray().sum(axis=1), 0.0))
    True
    """

    pattern: sp.csr_matrix
    weights: sp.csr_matrix  # nnz × n_cells

    @classmethod
    def from_form(
        cls, form: BilinearForm, ubasis: Basis, vbasis: Basis | None = None, **kwargs
    ) -> CellwiseMatrix:
        """Assemble ``form`` element by element and record which cell feeds which entry."""
        vb = ubasis if vbasis is None else vbasis
        idx, data, shape, _ = form._assemble(ubasis, vb, **kwargs)
        cell = np.arange(data.size) % ubasis.nelems
        return cls.from_coo(idx[0], idx[1], data, cell, shape, ubasis.nelems)

    @classmethod
    def from_coo(cls, rows, cols, data, cell, shape, n_cells: int) -> CellwiseMatrix:
        """Build from element-wise COO triplets tagged with the cell they come from."""
        n_rows, n_cols = shape
        # unique (row, col) pairs in row-major order are exactly the CSR data order
        key = np.asarray(rows, dtype=np.int64) * n_cols + np.asarray(cols, dtype=np.int64)
        ukey, inv = np.unique(key, return_inverse=True)
        weights = sp.csr_matrix((data, (inv, cell)), shape=(ukey.size, n_cells))
        weights.sum_duplicates()
        prow, pcol = ukey // n_cols, ukey % n_cols
        pattern = sp.csr_matrix((np.ones(ukey.size), (prow, pcol)), shape=(n_rows, n_cols))
        pattern.sort_indices()
        if pattern.nnz != ukey.size:  # pragma: no cover - safety
            raise RuntimeError("CellwiseMatrix: pattern construction lost entries")
        return cls(pattern=pattern, weights=weights)

    @classmethod
    def cell_mean_mass(cls, mesh) -> CellwiseMatrix:
        """``Σ_T c_T |T| p̄_T q̄_T``: the mass matrix of cell means (entries c|T|/9)."""
        t = mesh.t
        nt = t.shape[1]
        a = cell_areas(mesh)
        rows = np.concatenate([t[i] for i in range(3) for _ in range(3)])
        cols = np.concatenate([t[j] for _ in range(3) for j in range(3)])
        data = np.tile(a / 9.0, 9)
        cell = np.tile(np.arange(nt), 9)
        n = mesh.p.shape[1]
        return cls.from_coo(rows, cols, data, cell, (n, n), nt)

    def matrix(self, coeff: NDArray[np.float64]) -> sp.csr_matrix:
        """Return ``Σ_T coeff_T A_T`` as CSR (a fresh matrix sharing the index arrays)."""
        out = self.pattern.copy()
        out.data = self.weights @ np.asarray(coeff, dtype=float)
        return out


def cellwise_vector_operator(form: LinearForm, basis: Basis, **kwargs) -> sp.csr_matrix:
    """Sparse (n_dofs × n_cells) matrix G with ``G @ c = assemble(Σ_T c_T ℓ_T)``."""
    idx, data, shape, _ = form._assemble(basis, **kwargs)
    nt = basis.nelems
    cell = np.arange(data.size) % nt
    g = sp.csr_matrix((data, (idx[0], cell)), shape=(shape[0], nt))
    g.sum_duplicates()
    return g


class Factorization:
    """A direct factorisation reused for every right-hand side until the matrix changes.

    Uses CHOLMOD (scikit-sparse) when importable and the matrix is declared SPD, otherwise
    SuperLU with the ``MMD_AT_PLUS_A`` ordering, which performance.md measured 2× faster than
    SuperLU's default COLAMD on these matrices.
    """

    def __init__(self, A: sp.spmatrix, *, spd: bool = True) -> None:
        A = sp.csc_matrix(A)
        self.shape = A.shape
        self.n_factorizations = 1
        self._solve: Callable[[NDArray[np.float64]], NDArray[np.float64]]
        self.backend = "superlu"
        if spd:
            try:  # pragma: no cover - optional dependency
                from sksparse.cholmod import cholesky

                f = cholesky(A)
                self._solve = f
                self.backend = "cholmod"
                return
            except ImportError:
                pass
        if spd:
            lu = spla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                           options={"SymmetricMode": True})
        else:
            lu = spla.splu(A, permc_spec="COLAMD")
        self._solve = lu.solve

    def solve(self, b: NDArray[np.float64]) -> NDArray[np.float64]:
        """Solve ``A x = b``."""
        x = self._solve(np.asarray(b, dtype=float))
        return np.asarray(x).reshape(np.shape(b))

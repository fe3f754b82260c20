"""Finite-element plumbing shared by the components: cell-wise operators and factorisations.

The expensive part of a coupled step must be linear solves only (physics.md §1 of
performance.md). Matrices whose coefficients change per cell (damage ρ, permeability k,
Biot α) are therefore assembled **once** per unit coefficient: for a bilinear form
``a_c(u, v) = Σ_T c_T a_T(u, v)`` the CSR data vector is a fixed sparse matrix ``P``
(nnz × n_cells) times the coefficient vector ``c``. Re-weighting after a damage update is one
sparse mat-vec instead of an assembly.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray
from scipy.sparse import _sparsetools
from skfem import Basis, BilinearForm, LinearForm

__all__ = [
    "UPDATE_RESIDUAL_TOL",
    "CellwiseMatrix",
    "Factorization",
    "FixedPattern",
    "cell_areas",
    "cell_average_operator",
    "cellwise_vector_operator",
    "congruent_cellwise",
    "definite_blocks",
    "definite_low_rank",
    "factorization_counts",
    "matvec_add",
    "refactor",
    "signed_low_rank",
]


def cell_areas(mesh) -> NDArray[np.float64]:
    """Areas of the triangles of ``mesh`` [m^2]."""
    p, t = mesh.p, mesh.t
    a = p[:, t[1]] - p[:, t[0]]
    b = p[:, t[2]] - p[:, t[0]]
    return 0.5 * np.abs(a[0] * b[1] - a[1] * b[0])


#: (row, col) → CSR slot maps per pair of bases (weak: dropped with the basis)
_PATTERNS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _entry_map(rows, cols, shape) -> tuple[NDArray[np.int64], sp.csr_matrix]:
    """The CSR slot of every COO triplet and the CSR pattern (ones), duplicates merged.

    A row-wise counting sort (scipy's ``coo_tocsr``) and a sort within each row replace a
    global sort of the triplet keys: O(N) plus short per-row sorts.

    Examples
    --------
    >>> inv, pat = _entry_map(np.array([1, 0, 1, 0]), np.array([0, 1, 0, 0]), (2, 2))
    >>> inv.tolist(), pat.indices.tolist(), pat.indptr.tolist()
    ([2, 1, 2, 0], [0, 1, 0], [0, 2, 3])
    """
    n_rows, n_cols = shape
    r = np.asarray(rows, dtype=np.int64)
    c = np.asarray(cols, dtype=np.int64)
    n = r.size
    indptr = np.empty(n_rows + 1, dtype=np.int64)
    indices = np.empty(n, dtype=np.int64)
    origin = np.empty(n, dtype=np.int64)
    _sparsetools.coo_tocsr(n_rows, n_cols, n, r, c, np.arange(n, dtype=np.int64), indptr, indices, origin)
    _sparsetools.csr_sort_indices(n_rows, indptr, indices, origin)
    row_of = np.repeat(np.arange(n_rows, dtype=np.int64), np.diff(indptr))
    first = np.ones(n, dtype=bool)
    first[1:] = (indices[1:] != indices[:-1]) | (row_of[1:] != row_of[:-1])
    slot = np.cumsum(first) - 1
    inv = np.empty(n, dtype=np.int64)
    inv[origin] = slot
    u_indices = indices[first]
    u_indptr = np.concatenate([[0], np.cumsum(np.bincount(row_of[first], minlength=n_rows))])
    pattern = sp.csr_matrix((np.ones(u_indices.size), u_indices, u_indptr), shape=(n_rows, n_cols))
    return inv, pattern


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
        from .p1_assembly import form_entry_layout

        vb = ubasis if vbasis is None else vbasis
        idx, data, shape, _ = form._assemble(ubasis, vb, **kwargs)
        nt = ubasis.nelems
        # every form on the same pair of bases has the same (row, col) triplets: map them once
        cache = _PATTERNS.setdefault(ubasis, {})
        hit = cache.get(id(vb))
        if hit is None or not (np.array_equal(hit[0], idx[0]) and np.array_equal(hit[1], idx[1])):
            p1 = form_entry_layout(ubasis, vb, idx)  # P1: slots from the vertex adjacency, no sort
            hit = (idx[0], idx[1], p1 if p1 is not None else _entry_map(idx[0], idx[1], shape), p1 is not None)
            cache[id(vb)] = hit
        if hit[3]:
            layout, pattern = hit[2]
            return cls(pattern=pattern, weights=layout.weights(data.reshape(-1, nt).T))
        return cls._from_map(hit[2], data, np.arange(data.size) % nt, shape, nt)

    @classmethod
    def from_coo(cls, rows, cols, data, cell, shape, n_cells: int) -> CellwiseMatrix:
        """Build from element-wise COO triplets tagged with the cell they come from."""
        return cls._from_map(_entry_map(rows, cols, shape), data, cell, shape, n_cells)

    @classmethod
    def _from_map(cls, entry_map: tuple[NDArray[np.int64], sp.csr_matrix], data, cell, shape,
                  n_cells: int) -> CellwiseMatrix:
        inv, pattern = entry_map
        weights = sp.csr_matrix((data, (inv, cell)), shape=(pattern.nnz, n_cells))
        weights.sum_duplicates()
        return cls(pattern=pattern, weights=weights)

    @classmethod
    def cell_mean_mass(cls, mesh) -> CellwiseMatrix:
        """``Σ_T c_T |T| p̄_T q̄_T``: the mass matrix of cell means (entries c|T|/9), on the P1
        pattern of the vertex adjacency (:func:`components.p1_assembly.cell_mean_mass_operator`)."""
        from .p1_assembly import cell_mean_mass_operator

        return cell_mean_mass_operator(mesh)

    def matrix(self, coeff: NDArray[np.float64]) -> sp.csr_matrix:
        """Return ``Σ_T coeff_T A_T`` as CSR (a fresh matrix, copies of the pattern's index arrays)."""
        P = self.pattern
        out = sp.csr_matrix((self.weights @ np.asarray(coeff, dtype=float), P.indices.copy(), P.indptr.copy()),
                            shape=P.shape)
        out.has_sorted_indices = P.has_sorted_indices
        return out

    def rematrix(self, old: sp.csr_matrix, old_coeff: NDArray[np.float64], coeff: NDArray[np.float64],
                 *, max_fraction: float = 0.05) -> sp.csr_matrix:
        """:meth:`matrix` of ``coeff`` from ``old`` = :meth:`matrix` of ``old_coeff``, recomputing
        only the entries the changed cells feed: a copy of the data vector and the weight rows of
        those entries, instead of the mat-vec over all the weights (about 2.5 per
        nonzero for P1 TᵀB); a fresh :meth:`matrix` if more than ``max_fraction`` of the cells changed.

        Bit for bit :meth:`matrix` of ``coeff``: an entry's value is its row of the weights times
        ``coeff``, the same sum in the same order as the whole mat-vec. ``old`` is not changed
        (its index arrays are shared with the result).

        >>> from skfem import MeshTri, Basis, ElementTriP1, BilinearForm
        >>> from skfem.helpers import dot, grad
        >>> op = CellwiseMatrix.from_form(BilinearForm(lambda u, v, w: dot(grad(u), grad(v))),
        ...                               Basis(MeshTri().refined(2), ElementTriP1()))
        >>> c0 = np.ones(32); c1 = c0.copy(); c1[5] = 1e-3
        >>> A = op.rematrix(op.matrix(c0), c0, c1, max_fraction=0.5)
        >>> bool(np.array_equal(A.data, op.matrix(c1).data))
        True
        """
        coeff, old_coeff = np.asarray(coeff, dtype=float), np.asarray(old_coeff, dtype=float)
        if old_coeff.shape != coeff.shape or old.shape != self.pattern.shape or old.nnz != self.weights.shape[0]:
            return self.matrix(coeff)
        cells = np.flatnonzero(coeff != old_coeff)
        if cells.size > max_fraction * coeff.size:
            return self.matrix(coeff)
        data = old.data.copy()
        if cells.size:
            by_cell = self._entries_by_cell
            starts, lengths = by_cell.indptr[cells], np.diff(by_cell.indptr)[cells]
            first = np.cumsum(lengths) - lengths  # where each cell's run starts in the gathered list
            pos = np.unique(by_cell.indices[np.arange(lengths.sum()) + np.repeat(starts - first, lengths)])
            data[pos] = self.weights[pos] @ coeff
        out = sp.csr_matrix((data, old.indices, old.indptr), shape=old.shape)
        out.has_sorted_indices = old.has_sorted_indices
        return out

    @cached_property
    def _entries_by_cell(self) -> sp.csc_matrix:
        """The weights by column: the entries each cell feeds (``indices[indptr[c]:indptr[c+1]]``)."""
        return self.weights.tocsc()


def congruent_cellwise(parts: list[tuple[CellwiseMatrix, NDArray[np.float64]]], reduce: NDArray[np.int64],
                       n_red: int, *, col_reduce: NDArray[np.int64] | None = None,
                       n_red_cols: int | None = None) -> CellwiseMatrix:
    """The cell-wise operator of ``Tᵀ (Σ_k Σ_T s_kT c_T A_kT) T`` for a selection-type ``T``.

    ``parts`` are operators on one pattern with fixed per-cell scales ``s_k`` (material
    constants); ``T`` maps reduced dof ``reduce[i]`` to full dof ``i`` with weight 1
    (``reduce[i] = −1``: the dof is eliminated; several full dofs may share one reduced dof, a
    rigid plate). Its data is one mat-vec of the cell coefficients ``c`` on a pattern fixed by
    the mesh: no sparse products, and no entries dropped where they cancel, so the pattern, the
    factor's ordering and its rounding do not depend on the damage. ``col_reduce`` and
    ``n_red_cols`` reduce the columns by another selection (default: the rows'), e.g. the
    identity for ``Tᵀ B`` of a rectangular coupling operator.

    >>> from skfem import MeshTri, Basis, ElementTriP1, BilinearForm
    >>> from skfem.helpers import dot, grad
    >>> basis = Basis(MeshTri(), ElementTriP1())
    >>> op = CellwiseMatrix.from_form(BilinearForm(lambda u, v, w: dot(grad(u), grad(v))), basis)
    >>> red = np.array([-1, 0, 1, 2])                       # dof 0 fixed
    >>> T = sp.csr_matrix((np.ones(3), ([1, 2, 3], [0, 1, 2])), shape=(4, 3))
    >>> c, s = np.array([2.0, 3.0]), np.array([1.0, 10.0])
    >>> A = congruent_cellwise([(op, s), (op, s)], red, 3).matrix(c).toarray()
    >>> bool(np.allclose(A, (T.T @ op.matrix(2 * s * c) @ T).toarray()))
    True
    """
    P = parts[0][0].pattern
    if any(not _same_pattern(o.pattern, P) for o, _ in parts[1:]):
        raise ValueError("congruent_cellwise: the operators must share one pattern")
    n = P.shape[0]
    rows = np.repeat(np.arange(n, dtype=np.int64), np.diff(P.indptr))
    cr = reduce if col_reduce is None else np.asarray(col_reduce, dtype=np.int64)
    ri, rj = reduce[rows], cr[P.indices]
    keep = np.flatnonzero((ri >= 0) & (rj >= 0))
    shape = (n_red, n_red if n_red_cols is None else n_red_cols)
    fast = _selected_rows(parts, keep, ri, rj, shape)
    if fast is not None:
        return fast
    inv, pattern = _entry_map(ri[keep], rj[keep], shape)
    slot = np.full(P.nnz, -1, dtype=np.int64)
    slot[keep] = inv
    data, row, col = [], [], []
    for op, scale in parts:
        W = op.weights.tocoo()
        s_ = slot[W.row]
        m = s_ >= 0
        data.append(W.data[m] * np.asarray(scale, dtype=float)[W.col[m]])
        row.append(s_[m])
        col.append(W.col[m])
    weights = sp.csr_matrix((np.concatenate(data), (np.concatenate(row), np.concatenate(col))),
                            shape=(pattern.nnz, parts[0][0].weights.shape[1]))
    weights.sum_duplicates()
    return CellwiseMatrix(pattern=pattern, weights=weights)


def _selected_rows(parts: list[tuple[CellwiseMatrix, NDArray[np.float64]]], keep: NDArray[np.int64],
                   ri: NDArray[np.int64], rj: NDArray[np.int64], shape: tuple[int, int]) -> CellwiseMatrix | None:
    """:func:`congruent_cellwise` when T only drops dofs and keeps their order (no plate): the
    kept entries are already in CSR order, so the weights are a row selection; None otherwise.

    This is the rebuild path after every crack-tip refinement: at 1.5e5 cells the general
    path (a COO round trip of the 5e6 weights per part) cost about as much as the assembly.
    """
    first = parts[0][0].weights
    same = all(o.weights.nnz == first.nnz and np.array_equal(o.weights.indptr, first.indptr)
               and np.array_equal(o.weights.indices, first.indices) for o, _ in parts[1:])
    rows_red, cols_red = ri[keep], rj[keep]
    row_start = np.r_[True, rows_red[1:] != rows_red[:-1]]
    in_order = (np.all(np.diff(rows_red) >= 0)
                and np.all(np.diff(cols_red)[~row_start[1:]] > 0))  # rows ascending, columns within a row
    if not (same and in_order):
        return None
    data = np.zeros(first.nnz)
    for op, scale in parts:  # one pattern: combine on the data vectors
        data += op.weights.data * np.asarray(scale, dtype=float)[first.indices]
    combined = sp.csr_matrix((data, first.indices, first.indptr), shape=first.shape)
    weights = combined[keep]
    counts = np.bincount(rows_red, minlength=shape[0])
    indptr = np.concatenate([[0], np.cumsum(counts)])
    pattern = sp.csr_matrix((np.ones(keep.size), cols_red, indptr), shape=shape)
    return CellwiseMatrix(pattern=pattern, weights=weights)


def cellwise_vector_operator(form: LinearForm, basis: Basis, **kwargs) -> sp.csr_matrix:
    """Sparse (n_dofs × n_cells) matrix G with ``G @ c = assemble(Σ_T c_T ℓ_T)``."""
    idx, data, shape, _ = form._assemble(basis, **kwargs)
    nt = basis.nelems
    cell = np.arange(data.size) % nt
    g = sp.csr_matrix((data, (idx[0], cell)), shape=(shape[0], nt))
    g.sum_duplicates()
    return g


#: relative residual ‖b − A x‖/‖b‖ above which a solve with an *updated* factorisation is
#: refined and, if that does not help, refactorised: 100× what a fresh factorisation reaches on
#: the damaged elasticity matrices (≈ 1e-11 with ρ0 = 1e-5), so only a degraded update triggers it
UPDATE_RESIDUAL_TOL: float = 1e-9
#: a change touching more rows than this (or a tenth of the matrix) is refactorised, not updated.
#: The §6.2 contact update after a quiet step changes more rows of the mechanics than 600 (the
#: limit before), so each was a refactorisation, and §6.2 case 2's quiet steps 73-75 took
#: 12.2-12.4 s of CPU against 9.5-9.6 s with 2000 (docs/paper-reproduction.md)
UPDATE_MAX_ROWS: int = 2000
#: eigenvalues of the changed block below this fraction of the largest are rounding noise of
#: the exactly rank-deficient element stiffnesses (rigid modes), not part of the change
_RANK_TOL: float = 1e-13


#: process-wide tally of factorisations, low-rank updates, fallbacks and solves (benchmark diagnostics,
#: read with :func:`factorization_counts`; components keep their own counters for logic)
_COUNTS: dict[str, int] = {"factorizations": 0, "updates": 0, "fallbacks": 0,
                           "refactor_large_change": 0, "refactor_no_split": 0, "solves": 0}


def factorization_counts() -> dict[str, int]:
    """Copy of the process-wide tally of factorisations, low-rank updates and fallbacks."""
    return dict(_COUNTS)


def _cholmod():
    """``sksparse.cholmod.cholesky`` or None (scikit-sparse is an optional dependency)."""
    try:  # pragma: no cover - optional dependency
        from sksparse.cholmod import cholesky
    except ImportError:
        return None
    return cholesky


def _cholmod_analyze():  # pragma: no cover - optional dependency
    """``sksparse.cholmod.analyze`` (only called once :func:`_cholmod` found scikit-sparse)."""
    from sksparse.cholmod import analyze

    return analyze


def _same_pattern(a: sp.csc_matrix, b: sp.csc_matrix) -> bool:
    return (a.shape == b.shape and a.nnz == b.nnz and np.array_equal(a.indptr, b.indptr)
            and np.array_equal(a.indices, b.indices))


def _pivot_free_ldl(block: NDArray[np.float64], rows: NDArray[np.int64], n: int, *, signed: bool,
                    rank_tol: float, growth: float = 1e4) -> tuple[sp.csc_matrix, NDArray[np.float64]] | None:
    """Columns C and pivot signs with ``block = C diag(signs) Cᵀ`` (rows already in elimination
    order; C on the global ``rows`` of an n-row matrix), or None.

    Pivots below ``rank_tol`` of the largest diagonal are the exact rank deficiency of element
    stiffnesses (rigid modes) in round-off; their columns are dropped, so the rank is that of
    the change (≤ 3 per P1 elasticity cell), not |S|. Not ``signed``: a negative pivot means
    indefinite (None). A zero pivot with a non-zero column (breakdown) and, when ``signed``,
    growth of a column far above the block's scale give None.
    """
    out = _ldl_columns(block, signed=signed, rank_tol=rank_tol, growth=growth)
    if out is None:
        return None
    cols, signs = out
    c = sp.csc_matrix(cols)
    return sp.csc_matrix((c.data, rows[c.indices], c.indptr), shape=(n, cols.shape[1])), signs


def _ldl_columns(block: NDArray[np.float64], *, signed: bool, rank_tol: float,
                 growth: float = 1e4) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """The dense columns and pivot signs of :func:`_pivot_free_ldl` (zero pivots dropped), or None."""
    work = 0.5 * (block + block.T)
    scale = float(np.abs(np.diag(work)).max(initial=0.0)) if not signed else float(np.abs(work).max(initial=0.0))
    tol = rank_tol * scale
    m = block.shape[0]
    cols = np.zeros((m, m))
    signs = np.zeros(m)
    for j in range(m):
        dj = work[j, j]
        if not signed and dj < -tol:
            return None  # indefinite
        if abs(dj) <= tol:
            if np.abs(work[j + 1:, j]).max(initial=0.0) > np.sqrt(tol * scale):
                return None  # a zero pivot with a non-zero column
            continue
        col = work[j:, j] / np.sqrt(abs(dj))
        if signed and float(col @ col) > growth * scale * (j + 1):
            return None
        cols[j:, j] = col
        signs[j] = np.sign(dj)
        work[j:, j:] -= signs[j] * np.outer(col, col)
    keep = np.flatnonzero(signs != 0.0)
    return cols[:, keep], signs[keep]


def _touched_block(delta: sp.spmatrix,
                   order: NDArray[np.int64] | None) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """The dense block of ``delta`` on the rows it touches, in elimination ``order``, and those rows."""
    d = sp.csr_matrix(delta)
    rows = np.unique(d.nonzero()[0])
    if order is not None:
        rows = rows[np.argsort(np.asarray(order)[rows], kind="stable")]
    return d[rows][:, rows].toarray(), rows


def definite_low_rank(delta: sp.spmatrix, order: NDArray[np.int64] | None = None, *,
                      rank_tol: float = _RANK_TOL) -> tuple[sp.csc_matrix, int] | None:
    """``(C, sign)`` with ``delta = sign·C Cᵀ`` for a semidefinite sparse change; None if indefinite.

    The change is supported on the rows it touches, S. Its block ``sign·delta[S, S]`` is
    factorised by a pivot-free LDLᵀ in the elimination ``order`` of the factor to be updated
    (``order[i]`` = position of row i), so the columns of C have the pattern of a Cholesky
    factor of a principal submatrix, which lies inside the pattern of the big factor: the
    update creates no fill, and changes far apart (two crack tips) stay uncoupled. Pivots
    below ``rank_tol`` of the largest diagonal are the exact rank deficiency of element
    stiffnesses (rigid modes) in round-off; their columns are dropped, so the rank is that of
    the change (≤ 3 per P1 elasticity cell), not |S|.

    Examples
    --------
    >>> d = sp.csc_matrix(-np.array([[2.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 0.0]]))
    >>> c, sign = definite_low_rank(d)
    >>> bool(np.allclose(sign * (c @ c.T).toarray(), d.toarray())), sign, c.shape[1]
    (True, -1, 2)
    """
    n = delta.shape[0]
    block, rows = _touched_block(delta, order)
    if rows.size == 0:
        return sp.csc_matrix((n, 0)), 1
    return _definite_split(block, rows, n, rank_tol=rank_tol)


def _trace_sign(block: NDArray[np.float64]) -> int:
    """The sign a semidefinite block has: −1 if its trace is negative, else 1."""
    return -1 if np.diag(block).sum() < 0 else 1


def _definite_split(block, rows, n, *, rank_tol) -> tuple[sp.csc_matrix, int] | None:
    """(C, sign) of a semidefinite dense block (sign from its trace), or None."""
    sign = _trace_sign(block)
    out = _pivot_free_ldl(sign * block, rows, n, signed=False, rank_tol=rank_tol)
    return None if out is None else (out[0], sign)


def signed_low_rank(delta: sp.spmatrix, order: NDArray[np.int64] | None = None, *,
                    rank_tol: float = _RANK_TOL, growth: float = 1e4) -> tuple[sp.csc_matrix, sp.csc_matrix] | None:
    """``(P, N)`` with ``delta = P Pᵀ − N Nᵀ`` by a pivot-free LDLᵀ of the touched block in the
    elimination ``order``; None where that breaks down.

    The columns have the pattern of :func:`definite_low_rank`'s (no fill in the big factor);
    positive pivots go to P, negative ones to N. Without pivoting an indefinite LDLᵀ can break
    down (a zero pivot with a non-zero column) or grow (entries far above the block's own
    scale, which the update and downdate would then cancel in round-off): both give None, and
    the caller refactorises.

    >>> d = sp.csc_matrix(np.array([[2.0, 1.0], [1.0, -1.0]]))
    >>> p, q = signed_low_rank(d)
    >>> bool(np.allclose((p @ p.T - q @ q.T).toarray(), d.toarray())), p.shape[1], q.shape[1]
    (True, 1, 1)
    """
    block, rows = _touched_block(delta, order)
    return _signed_split(block, rows, delta.shape[0], rank_tol=rank_tol, growth=growth)


def _signed_split(block, rows, n, *, rank_tol, growth=1e4) -> tuple[sp.csc_matrix, sp.csc_matrix] | None:
    out = _pivot_free_ldl(block, rows, n, signed=True, rank_tol=rank_tol, growth=growth)
    if out is None:
        return None
    c, signs = out
    return c[:, np.flatnonzero(signs > 0)], c[:, np.flatnonzero(signs < 0)]


def definite_blocks(delta: sp.spmatrix, order: NDArray[np.int64] | None = None, *,
                    rank_tol: float = _RANK_TOL) -> tuple[sp.csc_matrix, sp.csc_matrix] | None:
    """``(P, N)`` with ``delta = P Pᵀ − N Nᵀ``, block by connected block of the change; None if
    a block has no stable pivot-free split.

    Contact toggles soften the cells that open and stiffen the ones that close: the change is
    indefinite as a whole, but each group of touching toggled cells usually switches one way.
    Each block is split by a pivot-free LDLᵀ in the factor's elimination ``order``
    (:func:`definite_low_rank`), so the columns create no fill. A block in which cells switch
    both ways (neighbours, one opening and one closing) is indefinite; it is split by
    :func:`signed_low_rank`, and if that breaks down the caller refactorises. Works on the
    touched rows only: its cost does not grow with the matrix.

    Examples
    --------
    >>> d = sp.csc_matrix(np.diag([2.0, -1.0, 0.0]))
    >>> pos, neg = definite_blocks(d)
    >>> bool(np.allclose((pos @ pos.T - neg @ neg.T).toarray(), d.toarray())), pos.shape[1], neg.shape[1]
    (True, 1, 1)
    >>> definite_blocks(sp.csc_matrix(np.array([[0.0, 2.0], [2.0, 0.0]]))) is None  # needs a 2×2 pivot
    True
    """
    from scipy.sparse.csgraph import connected_components

    d = sp.coo_matrix(delta)
    n = d.shape[0]
    keep = d.data != 0.0
    u, inv = np.unique(np.concatenate([d.row[keep], d.col[keep]]), return_inverse=True)
    k = int(np.count_nonzero(keep))
    small = sp.csr_matrix((d.data[keep], (inv[:k], inv[k:])), shape=(u.size, u.size))
    _, label = connected_components(small, directed=False)
    # a nucleation touches tens to hundreds of rows: its blocks are then taken by index from one
    # dense matrix, without sparse slicing per block (the same entries)
    dense = small.toarray() if u.size <= 800 else None
    pos_order = None if order is None else np.asarray(order)[u]
    # dense columns per block and sign, stacked into one sparse matrix per sign at the end (the
    # matrices sp.hstack of each block's sparse columns gives, without a small matrix per block)
    parts: dict[int, list[tuple[NDArray[np.int64], NDArray[np.float64]]]] = {1: [], -1: []}
    for c in range(label.max(initial=-1) + 1):
        idx = np.flatnonzero(label == c)
        if pos_order is not None:
            idx = idx[np.argsort(pos_order[idx], kind="stable")]
        block = dense[np.ix_(idx, idx)] if dense is not None else small[idx][:, idx].toarray()
        rows = u[idx]
        sign = _trace_sign(block)
        one = _ldl_columns(sign * block, signed=False, rank_tol=rank_tol)
        if one is not None:
            parts[sign].append((rows, one[0]))
            continue
        two = _ldl_columns(block, signed=True, rank_tol=rank_tol)  # cells switching both ways
        if two is None:
            return None
        cols, signs = two
        parts[1].append((rows, cols[:, signs > 0]))
        parts[-1].append((rows, cols[:, signs < 0]))

    def stack(blocks: list[tuple[NDArray[np.int64], NDArray[np.float64]]]) -> sp.csc_matrix:
        data, indices, counts = [], [], []
        for rows, cols in blocks:
            j, i = np.nonzero(cols.T)  # by column, rows ascending within it (as csc of the dense block)
            data.append(cols[i, j])
            indices.append(rows[i])
            counts.append(np.bincount(j, minlength=cols.shape[1]))
        if not counts:
            return sp.csc_matrix((n, 0))
        k = np.concatenate(counts)
        indptr = np.concatenate([[0], np.cumsum(k)])
        return sp.csc_matrix((np.concatenate(data), np.concatenate(indices), indptr), shape=(n, k.size))

    return stack(parts[1]), stack(parts[-1])


def _change(old: sp.csc_matrix, new: sp.csc_matrix) -> sp.coo_matrix:
    """``new − old`` as COO with its non-zero entries only; on one pattern (the mechanics' fixed
    one) a difference of the data vectors, without a sparse subtraction over the whole matrix."""
    if _same_pattern(old, new):
        dd = new.data - old.data
        nz = np.flatnonzero(dd)
        cols = np.searchsorted(new.indptr, nz, side="right") - 1
        return sp.coo_matrix((dd[nz], (new.indices[nz], cols)), shape=new.shape)
    d = (new - old).tocoo()
    d.eliminate_zeros()
    return d


class FixedPattern:
    """A sparsity pattern kept for every matrix of one operator, explicit zeros included.

    Sparse products and sums drop entries that cancel to zero, so the pattern of an assembled
    matrix depends on its coefficients: where two cells of equal stiffness cancel an entry and
    one of them is damaged, the entry appears. A refactorisation on a changed pattern repeats
    the symbolic analysis (the ordering): 0.10 s against 0.036 s numeric-only for 2e4 unknowns
    in the §6.2 contact iterations. The mechanics builds its reduced stiffness on the fixed
    pattern of :func:`congruent_cellwise` directly; this class embeds the one matrix that still
    comes from sparse sums and products (with the undrained split's term) in that pattern.

    >>> S = FixedPattern(sp.csc_matrix(np.ones((2, 2))))
    >>> S.embed(sp.csc_matrix(np.diag([1.0, 2.0]))).nnz
    4
    """

    def __init__(self, pattern: sp.spmatrix) -> None:
        S = sp.csc_matrix(pattern, copy=True)
        S.sum_duplicates()
        S.sort_indices()
        S.data = np.ones(S.nnz)
        self.pattern = S
        self._keys: NDArray[np.int64] | None = None

    def _entry_keys(self, A: sp.csc_matrix) -> NDArray[np.int64]:
        cols = np.repeat(np.arange(A.shape[1], dtype=np.int64), np.diff(A.indptr))
        return cols * A.shape[0] + A.indices

    def embed(self, A: sp.spmatrix) -> sp.csc_matrix:
        """``A`` (pattern inside this one) as a CSC matrix with exactly this pattern."""
        A = sp.csc_matrix(A)
        A.sort_indices()
        S = self.pattern
        if A.shape != S.shape:
            raise ValueError(f"FixedPattern: matrix of shape {A.shape}, pattern of shape {S.shape}")
        if _same_pattern(A, S):
            return A
        if self._keys is None:
            self._keys = self._entry_keys(S)
        ka = self._entry_keys(A)
        pos = np.searchsorted(self._keys, ka)
        if np.any(pos >= self._keys.size) or np.any(self._keys[np.minimum(pos, self._keys.size - 1)] != ka):
            raise ValueError("FixedPattern: the matrix has entries outside the structural pattern")
        data = np.zeros(S.nnz)
        data[pos] = A.data
        return sp.csc_matrix((data, S.indices, S.indptr), shape=S.shape)


class Factorization:
    """A direct factorisation reused for every right-hand side until the matrix changes.

    Uses CHOLMOD (scikit-sparse) when importable and the matrix is declared SPD, otherwise
    SuperLU with the ``MMD_AT_PLUS_A`` ordering, which performance.md measured 2× faster than
    SuperLU's default COLAMD on these matrices.

    :meth:`refreshed` turns it into a factorisation of a changed matrix. With CHOLMOD, a change
    of low rank (a damage update ρ → ρ0 in a few cells) is an exact rank update/downdate of the
    Cholesky factor (``cholmod_updown``), milliseconds instead of a refactorisation; the first
    solve after each update checks its residual against :data:`UPDATE_RESIDUAL_TOL`, refines
    once and refactorises if it is still above (counted in ``n_fallbacks``). Later solves with
    the same factor skip the check: it would cost a mat-vec per coupling iteration.
    """

    def __init__(self, A: sp.spmatrix, *, spd: bool = True, backend: str = "auto", ldl: bool = False) -> None:
        if backend not in ("auto", "superlu", "cholmod"):
            raise ValueError(f"Factorization backend = {backend!r}: allowed 'auto', 'superlu', 'cholmod'")
        if ldl and backend != "cholmod":
            raise ValueError("Factorization ldl=True (a quasi-definite LDLᵀ) needs backend='cholmod'")
        A = sp.csc_matrix(A)
        self.shape = A.shape
        self.spd = spd
        #: CHOLMOD's simplicial LDLᵀ without pivoting, for symmetric quasi-definite matrices
        #: (a positive definite and a negative definite diagonal block, as the Biot block system):
        #: every symmetric ordering has such a factorisation, and it takes low-rank updates
        self.ldl = ldl
        self._backend_request = backend
        self.n_factorizations = 1
        #: low-rank updates applied over this object's life, and their summed rank
        self.n_updates = 0
        self.update_rank = 0
        self.n_fallbacks = 0
        self._updated = False  # the factor was just updated: the next solve checks its residual
        _COUNTS["factorizations"] += 1
        self._solve: Callable[[NDArray[np.float64]], NDArray[np.float64]]
        self.backend = "superlu"
        self._A = A
        self._chol = None
        self._symbolic = None  # CHOLMOD's symbolic analysis of the pattern, once refactorised after updates
        self._simplicial = False  # an update converted the CHOLMOD factor to simplicial LDLᵀ
        self._order: NDArray[np.int64] | None = None
        cholesky = _cholmod() if (spd and backend != "superlu") else None
        if backend == "cholmod" and cholesky is None:
            raise ImportError("Factorization backend 'cholmod' needs scikit-sparse (sksparse.cholmod)")
        if cholesky is not None:  # pragma: no cover - optional dependency
            self._chol = cholesky(A, mode="simplicial") if ldl else cholesky(A)
            self._solve = self._chol
            self.backend = "cholmod"
            return
        if spd:
            lu = spla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                           options={"SymmetricMode": True})
        else:
            lu = spla.splu(A, permc_spec="COLAMD")
        self._solve = lu.solve

    @property
    def updatable(self) -> bool:
        """True if :meth:`refreshed` can update this factorisation in place (CHOLMOD)."""
        return self._chol is not None

    def refreshed(self, A: sp.spmatrix, *, max_rank: int | None = None,
                  delta: sp.coo_matrix | None = None) -> Factorization:
        """A factorisation of ``A``: this one, updated in place, when ``A`` differs from the
        factorised matrix by a symmetric change touching ≤ ``max_rank`` rows (default
        :data:`UPDATE_MAX_ROWS`, read at the call) and at most a tenth
        of them, and the backend can update (CHOLMOD); otherwise a fresh one (numeric
        refactorisation when the pattern is the same).

        An updated factor solves to rounding (its first solve is residual-checked), not bit
        for bit like a fresh one; a change of a tenth of the rows or more is refactorised,
        since the update would cost about as much.

        ``delta`` is ``A`` minus the factorised matrix (COO, non-zero entries) when the caller
        knows it: the data vectors are then not compared. It is required when ``A`` holds the
        factorised matrix's data, changed in place."""
        A = sp.csc_matrix(A)
        if delta is None and np.may_share_memory(A.data, self._A.data):
            raise ValueError("Factorization.refreshed: the factorised matrix changed in place needs its delta")
        if A.shape != self.shape or not self.updatable:
            return Factorization(A, spd=self.spd, backend=self._backend_request, ldl=self.ldl)
        if delta is None:
            delta = _change(self._A, A)
        if delta.nnz == 0:
            self._A = A
            return self
        limit = UPDATE_MAX_ROWS if max_rank is None else max_rank
        if np.unique(delta.row).size > min(limit, self.shape[0] // 10):  # rank ≤ rows touched
            _COUNTS["refactor_large_change"] += 1
            return self._refactorised(A)
        if self._order is None:  # pragma: no cover - optional dependency
            self._order = np.argsort(self._chol.P())
        blocks = definite_blocks(delta, self._order)
        if blocks is None:  # a block switching both ways (not damage or contact): refactorise
            _COUNTS["refactor_no_split"] += 1
            return self._refactorised(A)
        pos, neg = blocks
        rank = pos.shape[1] + neg.shape[1]
        # stiffening first: the matrix stays positive definite after each of the two steps
        if pos.shape[1]:  # pragma: no cover - optional dependency
            self._chol.update_inplace(pos)
        if neg.shape[1]:  # pragma: no cover - optional dependency
            self._chol.update_inplace(neg, subtract=True)
        self._A = A
        self._simplicial = True
        self.n_updates += 1
        self.update_rank += rank
        self._updated = True
        _COUNTS["updates"] += 1
        return self

    def _refactorised(self, A: sp.csc_matrix) -> Factorization:
        if self._chol is not None and _same_pattern(A, self._A):  # pragma: no cover - optional
            if self._simplicial and not self.ldl:
                # an update turned the factor simplicial (cholmod_updown needs LDLᵀ), and
                # cholesky_inplace would refactorise it simplicially, several times slower than
                # supernodally: start again from the (supernodal) symbolic analysis, kept per
                # pattern, with the same fill-reducing permutation
                if self._symbolic is None:
                    self._symbolic = _cholmod_analyze()(A)
                self._chol = self._symbolic.cholesky(A)
                self._solve = self._chol
                self._order = None
                self._simplicial = False
            else:
                self._chol.cholesky_inplace(A)  # keeps the symbolic analysis (simplicial LDLᵀ stays so)
            self._A = A
            self.n_factorizations += 1
            self._updated = False
            _COUNTS["factorizations"] += 1
            return self
        return Factorization(A, spd=self.spd, backend=self._backend_request, ldl=self.ldl)

    def solve(self, b: NDArray[np.float64]) -> NDArray[np.float64]:
        """Solve ``A x = b``."""
        b = np.asarray(b, dtype=float)
        x = np.asarray(self._solve(b)).reshape(np.shape(b))
        _COUNTS["solves"] += 1
        if self._updated:  # once per update: later solves reuse the same, verified factor
            x = self._checked(b, x)
            self._updated = False
        return x

    def _residual(self, b: NDArray[np.float64], x: NDArray[np.float64]) -> float:
        nb = float(np.linalg.norm(b))
        return float(np.linalg.norm(b - self._A @ x)) / (nb if nb > 0 else 1.0)

    def _checked(self, b: NDArray[np.float64], x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Residual check after updates: one refinement step, else refactorise and re-solve."""
        if self._residual(b, x) <= UPDATE_RESIDUAL_TOL:
            return x
        x = x + np.asarray(self._solve(b - self._A @ x)).reshape(np.shape(b))
        if self._residual(b, x) <= UPDATE_RESIDUAL_TOL:
            return x
        self.n_fallbacks += 1
        _COUNTS["fallbacks"] += 1
        fresh = Factorization(self._A, spd=self.spd, backend=self._backend_request, ldl=self.ldl)
        self._chol, self._solve, self._order = fresh._chol, fresh._solve, None
        self._simplicial = False
        self.n_factorizations += 1
        self._updated = False
        return np.asarray(self._solve(b)).reshape(np.shape(b))


def refactor(old: Factorization | None, A: sp.spmatrix, *, spd: bool = True,
             delta: sp.coo_matrix | None = None) -> Factorization:
    """Factorisation of ``A``, updating ``old`` (the factorisation of the previous matrix) when it
    can (``delta``: ``A`` minus that matrix, if known; see :meth:`Factorization.refreshed`).

    Examples
    --------
    >>> A = sp.csc_matrix(np.array([[4.0, 1.0], [1.0, 3.0]]))
    >>> f = refactor(None, A)
    >>> g = refactor(f, A * 2.0)
    >>> bool(np.allclose(g.solve(np.array([1.0, 2.0])), np.linalg.solve(2 * A.toarray(), [1.0, 2.0])))
    True
    """
    if old is None or old.spd != spd:
        return Factorization(A, spd=spd)
    return old.refreshed(A, delta=delta)


def matvec_add(A: sp.csr_matrix, x: NDArray[np.float64], out: NDArray[np.float64]) -> NDArray[np.float64]:
    """``out += A @ x`` in one pass over ``A`` and ``out``, without a temporary (CSR, float64).

    The row sums start from ``out``'s entries, so the result equals ``out + A @ x`` to rounding.

    Examples
    --------
    >>> A = sp.csr_matrix(np.array([[1.0, 2.0], [0.0, 3.0]]))
    >>> matvec_add(A, np.array([1.0, 1.0]), np.array([10.0, 20.0]))
    array([13., 23.])
    """
    if A.format != "csr" or A.dtype != np.float64 or out.dtype != np.float64 or not out.flags.c_contiguous:
        raise TypeError("matvec_add: needs a float64 CSR matrix and a contiguous float64 output")
    if x.shape != (A.shape[1],) or out.shape != (A.shape[0],):
        raise ValueError(f"matvec_add: shapes {A.shape}, {x.shape} -> {out.shape} do not match")
    _sparsetools.csr_matvec(A.shape[0], A.shape[1], A.indptr, A.indices, A.data,
                            np.ascontiguousarray(x, dtype=np.float64), out)
    return out

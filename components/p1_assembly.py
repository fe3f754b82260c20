r"""P1 triangle operators for :class:`components.fem.CellwiseMatrix` without sorting triplets.

**Pattern.** Every P1 operator couples the dofs of the vertices of a cell, so its CSR pattern is
the vertex adjacency (a vertex and the other ends of its edges), with 1 or 2 dofs per vertex.
The slot of every element entry follows from the edge numbering (:mod:`components.edges`), so
the 9 (scalar) or 36 (vector) triplets of every cell need no sort (``components.fem._entry_map``
sorts them; it took 0.2–0.4 s per operator at 1e5 cells). :func:`form_entry_map` gives these
slots to ``CellwiseMatrix.from_form``, which then builds bit for bit the matrices it built before.

**Closed forms.** The gradients g_a = ∇λ_a of the P1 basis functions are constant in a cell, so
the mechanics operators have closed-form element matrices in the vertex coordinates (|T| the
area, i, j vertices, c, d components), equal to scikit-fem's quadrature of the forms of
:mod:`components.mechanics.forms` to rounding and about 5× faster:

=====================================  ==============================================
operator                               entry of cell T
=====================================  ==============================================
λ-part ∫ div u div v                   |T| g_i[c] g_j[d]
μ-part ∫ 2 ε(u):ε(v)                   |T| ((g_i·g_j) δ_cd + g_i[d] g_j[c])
Biot ∫ p div v                         |T| g_i[c]/3
cell-mean strain ε_xx, ε_yy, ε_xy      g_j[0] (d = x), g_j[1] (d = y), ½ g_j[1-d]
cell-mean mass |T| p̄ q̄                 |T|/9
cell gradient ∂p/∂x_k                  g_j[k]
=====================================  ==============================================

Dofs are numbered as scikit-fem numbers ``ElementTriP1`` and ``ElementVector(ElementTriP1())``:
dof k·i + c is component c of vertex i. Tests: ``tests/components/test_p1_assembly.py``.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse import _sparsetools
from skfem import ElementTriP1, ElementVector
from skfem.quadrature import get_quadrature
from skfem.refdom import RefTri

from .edges import with_edges
from .fem import CellwiseMatrix, _entry_map

__all__ = [
    "EntryLayout",
    "P1Mesh",
    "biot_operator",
    "block_slots",
    "cell_mean_mass_operator",
    "darcy_operator",
    "elasticity_operators",
    "form_entry_layout",
    "gradient_operators",
    "mass_operator",
    "p1_components",
    "p1_mesh",
    "reduced_biot_operator",
    "reduced_elasticity_operator",
    "strain_operators",
]

Array = NDArray[np.float64]
Index = NDArray[np.integer]


@dataclass(frozen=True, kw_only=True)
class P1Mesh:
    """Geometry and scalar P1 pattern of a triangle mesh, shared by all its P1 operators.

    ``grads[j, a, k]`` is component k of ∇λ_a in cell j (a the local vertex ``t[a, j]``), computed
    as scikit-fem's affine mapping computes it; ``slot[j, a, b]`` is the position of the entry
    (t[a, j], t[b, j]) in the data of ``pattern`` (vertex × vertex CSR, sorted, ones).
    """

    t: NDArray[np.int32]
    n_nodes: int
    areas: Array
    grads: Array
    pattern: sp.csr_matrix
    slot: Index

    @property
    def n_cells(self) -> int:
        return int(self.t.shape[1])


@dataclass(frozen=True)
class EntryLayout:
    """CSR structure (slot × cell) of the weights of element entries given cell by cell, as
    (n_cells, k) arrays with at most one entry per slot and cell (distinct dofs in every cell).

    ``origin`` is the position in the flattened (n_cells, k) array of every CSR entry, so that
    operators on the same slots (λ and μ parts) share the structure and differ by one gather.
    Rows are sorted by cell and have nothing to sum: the canonical CSR that ``sp.csr_matrix((data,
    (slot, cell)))`` followed by ``sum_duplicates`` builds.
    """

    indptr: NDArray[np.int32]
    indices: NDArray[np.int32]
    origin: NDArray[np.int32]
    shape: tuple[int, int]

    @classmethod
    def of(cls, slots: Index, nnz: int) -> EntryLayout:
        """Layout of the entries with slots ``slots`` (n_cells, k) in a pattern of ``nnz`` entries;
        entries with a negative slot are left out (rows a selection drops)."""
        nt, k = slots.shape
        if nnz >= 2**31 or nt * k >= 2**31:
            raise ValueError(f"EntryLayout: {nt * k} entries in {nnz} slots exceed 32-bit CSR indices")
        rows = slots.reshape(-1).astype(np.int32, copy=False)
        n = rows.size
        dropped = rows < 0
        n_rows = nnz
        if dropped.any():  # into one extra last row, cut off after the sort
            rows = np.where(dropped, np.int32(nnz), rows)
            n_rows = nnz + 1
        cells = np.repeat(np.arange(nt, dtype=np.int32), k)
        indptr = np.empty(n_rows + 1, dtype=np.int32)
        indices = np.empty(n, dtype=np.int32)
        origin = np.empty(n, dtype=np.int32)
        # a stable counting sort by slot: entries walked cell by cell stay sorted by cell
        _sparsetools.coo_tocsr(n_rows, nt, n, rows, cells, np.arange(n, dtype=np.int32), indptr, indices, origin)
        end = int(indptr[nnz])
        return cls(indptr=indptr[:nnz + 1], indices=indices[:end], origin=origin[:end], shape=(nnz, nt))

    def weights(self, values: Array) -> sp.csr_matrix:
        """The (nnz × n_cells) weights for entry values (n_cells, k) (index arrays shared)."""
        data = np.ascontiguousarray(values, dtype=float).reshape(-1)[self.origin]
        w = sp.csr_matrix((data, self.indices, self.indptr), shape=self.shape)
        w.has_canonical_format = True
        return w


#: P1Mesh per live mesh object (by id; the entry is dropped with the mesh)
_CACHE: dict[int, P1Mesh] = {}


def p1_mesh(mesh) -> P1Mesh:
    """The :class:`P1Mesh` of a scikit-fem triangle ``mesh``, computed once per mesh object."""
    hit = _CACHE.get(id(mesh))
    if hit is not None and hit.t is mesh.t:
        return hit
    t = np.asarray(mesh.t)
    if t.shape[0] != 3:
        raise ValueError(f"p1_mesh: cells with {t.shape[0]} vertices, P1 triangles need 3")
    areas, grads = _gradients(np.asarray(mesh.p, dtype=float), t)
    mesh = with_edges(mesh)
    pattern, slot = _scalar_pattern(t, mesh.p.shape[1], mesh.facets, mesh.t2f)
    out = P1Mesh(t=mesh.t, n_nodes=int(mesh.p.shape[1]), areas=areas, grads=grads, pattern=pattern, slot=slot)
    if hit is None:
        weakref.finalize(mesh, _CACHE.pop, id(mesh), None)
    _CACHE[id(mesh)] = out
    return out


def _gradients(p: Array, t: NDArray[np.int32]) -> tuple[Array, Array]:
    """Areas and ∇λ_a (cells, 3, 2), from the inverse Jacobian as scikit-fem's MappingAffine forms it."""
    x0 = p[:, t[0]]
    a = np.stack([p[:, t[1]] - x0, p[:, t[2]] - x0], axis=1)  # a[i, j] = ∂x_i/∂X_j
    det = a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]
    inv = np.empty_like(a)
    inv[0, 0] = a[1, 1] / det
    inv[0, 1] = -a[0, 1] / det
    inv[1, 0] = -a[1, 0] / det
    inv[1, 1] = a[0, 0] / det
    grads = np.empty((t.shape[1], 3, 2))
    grads[:, 1] = inv[0].T  # reference gradient (1, 0)
    grads[:, 2] = inv[1].T  # (0, 1)
    grads[:, 0] = (-inv[0] - inv[1]).T  # (-1, -1)
    return 0.5 * np.abs(det), grads


def _scalar_pattern(t: NDArray[np.int32], n: int, edges: NDArray[np.int32],
                    t2f: NDArray[np.int64]) -> tuple[sp.csr_matrix, Index]:
    """Vertex-adjacency CSR pattern and the slot (cells, 3, 3) of every local pair (a, b).

    ``edges`` (lo < hi) and ``t2f`` are the mesh's edges of the local pairs (0, 1), (1, 2), (0, 2).
    """
    used = np.zeros(n, dtype=bool)
    used[t.reshape(-1)] = True
    verts = np.flatnonzero(used)
    nv, ne = verts.size, edges.shape[1]
    lo, hi = edges[0].astype(np.int64), edges[1].astype(np.int64)
    # entries: the diagonal of every vertex of a cell, then each edge forward (lo, hi) and backward
    inv, pattern = _entry_map(np.concatenate([verts, lo, hi]), np.concatenate([verts, hi, lo]), (n, n))
    diag = np.full(n, -1, dtype=np.int32)
    diag[verts] = inv[:nv]
    fwd, bwd = inv[nv:nv + ne], inv[nv + ne:]
    slot = np.empty((t.shape[1], 3, 3), dtype=np.int32)
    for a in range(3):
        slot[:, a, a] = diag[t[a]]
    for k, (a, b) in enumerate(((0, 1), (1, 2), (0, 2))):
        up = t[a] < t[b]
        e = t2f[k]
        slot[:, a, b] = np.where(up, fwd[e], bwd[e])
        slot[:, b, a] = np.where(up, bwd[e], fwd[e])
    return pattern, slot


def _block_pattern(m: P1Mesh, kr: int, kc: int) -> tuple[sp.csr_matrix, Index, Index]:
    """Pattern of the (kr·n × kc·n) matrix with kr dofs per row vertex and kc per column vertex.

    Row kr·i + c holds, for every scalar entry (i, j) in order, the columns kc·j + d, so the slot
    of scalar entry s, components (c, d), is ``base[s] + c·step[s] + d``; returns (pattern, base,
    step).
    """
    s = m.pattern
    n = m.n_nodes
    if kr * kc * s.nnz >= 2**31:
        raise ValueError(f"P1 pattern of {kr * kc * s.nnz} entries: exceeds 32-bit CSR indices")
    ip = s.indptr.astype(np.int32)
    row_len = np.diff(ip)
    row = np.repeat(np.arange(n, dtype=np.int32), row_len)
    within = np.arange(s.nnz, dtype=np.int32) - ip[row]
    base = kr * kc * ip[row] + kc * within  # slot of (kr i, kc j) for scalar entry s = (i, j)
    step = kc * row_len[row]  # from row kr i + c to kr i + c + 1
    indices = np.empty(kr * kc * s.nnz, dtype=np.int32)
    for c in range(kr):
        for d in range(kc):
            indices[base + c * step + d] = kc * s.indices + d
    indptr = np.zeros(kr * n + 1, dtype=np.int64)
    indptr[1:] = np.cumsum(np.repeat(kc * row_len, kr))
    pattern = sp.csr_matrix((np.ones(indices.size), indices, indptr), shape=(kr * n, kc * n))
    return pattern, base, step


def block_slots(m: P1Mesh, kr: int, kc: int) -> tuple[sp.csr_matrix, Index]:
    """Pattern and slots (cells, 3, kr, 3, kc) of the entry (vertex a comp c, vertex b comp d)."""
    if kr == kc == 1:
        return m.pattern, m.slot[:, :, None, :, None]
    pattern, base, step = _block_pattern(m, kr, kc)
    s = m.slot[:, :, None, :, None]  # (cells, a, 1, b, 1)
    c = np.arange(kr, dtype=np.int32)[:, None, None]
    d = np.arange(kc, dtype=np.int32)
    return pattern, base[s] + c * step[s] + d


def p1_components(basis) -> int | None:
    """1 for a scalar and 2 for a vector P1 basis on a whole triangle mesh with the standard dof
    numbering (dof k·i + c = component c of vertex i); None for anything else."""
    elem = basis.elem
    if isinstance(elem, ElementVector) and type(elem.elem) is ElementTriP1 and elem.dim == 2:
        k = 2
    elif type(elem) is ElementTriP1:
        k = 1
    else:
        return None
    t = basis.mesh.t
    dofs = basis.element_dofs
    if t.shape[0] != 3 or dofs.shape != (3 * k, t.shape[1]):
        return None
    expected = (k * t[:, None, :] + np.arange(k)[None, :, None]).reshape(3 * k, -1)
    return k if np.array_equal(dofs, expected) else None


def form_entry_layout(ubasis, vbasis, idx: Index) -> tuple[EntryLayout, sp.csr_matrix] | None:
    """Weights layout and pattern of the triplets of ``form._assemble(ubasis, vbasis)``, for P1
    bases on one mesh (else None): the pattern and slots ``components.fem._entry_map`` finds,
    from the vertex adjacency instead of a sort of the triplets.

    scikit-fem lays the triplets out as (trial local dof j, test local dof i, cell), with rows the
    test dofs; the layout is checked against ``idx`` (None if it differs). The layout's entries
    are in the order of ``data.reshape(-1, n_cells).T``.
    """
    if ubasis.mesh is not vbasis.mesh:
        return None
    kc, kr = p1_components(ubasis), p1_components(vbasis)
    if kc is None or kr is None:
        return None
    m = p1_mesh(ubasis.mesh)
    pattern, slots = block_slots(m, kr, kc)  # [cell, a, c, b, d] for row (a, c), column (b, d)
    nu, nv, nt = 3 * kc, 3 * kr, m.n_cells
    rows = np.broadcast_to(vbasis.element_dofs[None], (nu, nv, nt))
    cols = np.broadcast_to(ubasis.element_dofs[:, None], (nu, nv, nt))
    if idx.shape != (2, rows.size) or not (np.array_equal(idx[0].reshape(rows.shape), rows)
                                             and np.array_equal(idx[1].reshape(cols.shape), cols)):
        return None
    by_trial = np.ascontiguousarray(np.broadcast_to(slots, (nt, 3, kr, 3, kc)).reshape(nt, nv, nu).transpose(0, 2, 1))
    return EntryLayout.of(by_trial.reshape(nt, nu * nv), pattern.nnz), pattern


def _operator(pattern: sp.csr_matrix, slots: Index, values: Array) -> CellwiseMatrix:
    nt = slots.shape[0]
    layout = EntryLayout.of(slots.reshape(nt, -1), pattern.nnz)
    return CellwiseMatrix(pattern=pattern, weights=layout.weights(np.broadcast_to(values, slots.shape)))


def _quadrature(pointwise: Array, m: P1Mesh, intorder: int) -> Array:
    """Σ_q v_q(a, b) |det J| w_q per cell (cells, 3, 3), as scikit-fem's ``BilinearForm`` sums it.

    ``pointwise`` (n_q, cells or 1, 3, 3) holds the integrand at the points of scikit-fem's rule of
    ``intorder``; the products with ``|det J| w_q`` and their sum over q (in order) are the
    operations of scikit-fem's kernel, so the result is its quadrature bit for bit (numpy sums
    fewer than 8 terms in order; larger rules are refused).
    """
    _, w = get_quadrature(RefTri, intorder)
    if w.size >= 8:
        raise ValueError(f"_quadrature: intorder {intorder} has {w.size} points; at most 7 sum in order")
    absdet = 2.0 * m.areas  # |det J|, exactly (areas are |det J|/2)
    out = pointwise[0] * (absdet * w[0])[:, None, None]
    for q in range(1, w.size):
        out = out + pointwise[q] * (absdet * w[q])[:, None, None]
    return out


def darcy_operator(mesh) -> CellwiseMatrix:
    """``Σ_T c_T ∫_T ∇p·∇q``: bit for bit ``CellwiseMatrix.from_form(flow.forms.darcy, Basis(mesh,
    ElementTriP1(), intorder=2))`` (the same products and sums), without building the basis."""
    m = p1_mesh(mesh)
    g = m.grads  # test a (row), trial b (column): the form's dot(grad u, grad v), u the trial
    v = g[:, None, :, 0] * g[:, :, None, 0] + g[:, None, :, 1] * g[:, :, None, 1]
    npts = get_quadrature(RefTri, 2)[1].size
    return _operator(m.pattern, m.slot, _quadrature(np.broadcast_to(v, (npts, *v.shape)), m, 2))


def mass_operator(mesh) -> CellwiseMatrix:
    """``Σ_T c_T ∫_T p q``: bit for bit ``CellwiseMatrix.from_form(flow.forms.mass, Basis(mesh,
    ElementTriP1(), intorder=2))``, without building the basis."""
    m = p1_mesh(mesh)
    x, _ = get_quadrature(RefTri, 2)
    elem = ElementTriP1()
    phi = np.stack([elem.lbasis(x, a)[0] for a in range(3)])  # (3 vertices, n_q)
    v = (phi[None, :, :] * phi[:, None, :]).transpose(2, 0, 1)[:, None]  # (n_q, 1, a, b): u_b v_a
    return _operator(m.pattern, m.slot, _quadrature(v, m, 2))


def cell_mean_mass_operator(mesh) -> CellwiseMatrix:
    """``Σ_T c_T |T| p̄_T q̄_T``: entries |T|/9 (as ``CellwiseMatrix.cell_mean_mass`` built them
    from COO triplets, the same values)."""
    m = p1_mesh(mesh)
    return _operator(m.pattern, m.slot, (m.areas / 9.0)[:, None, None])


def _elasticity_entries(m: P1Mesh, lam: Array | None = None,
                        mu: Array | None = None) -> tuple[sp.csr_matrix, Index, Array, Array | None]:
    """Pattern, slots (cells, 36) and the λ- and μ-part entries (cells, 36) of vector P1; with
    per-cell scales ``lam`` and ``mu``, the one array (0 + λ_T a) + μ_T b instead (and None), in
    place, by the same products and sums as scaling a and b and adding them to zeros."""
    pattern, slots = block_slots(m, 2, 2)
    nt = m.n_cells
    g, area = m.grads, m.areas[:, None, None, None, None]
    gi = g[:, :, :, None, None]  # g_i[c] at [cell, i, c, ·, ·]
    a = (area * gi) * g[:, None, None, :, :]  # |T| g_i[c] g_j[d]
    if lam is not None:
        a *= lam[:, None, None, None, None]
        a += 0.0
    b = (area * g[:, :, None, None, :]) * g.transpose(0, 2, 1)[:, None, :, :, None]  # |T| g_i[d] g_j[c]
    gx, gy = g[:, :, 0], g[:, :, 1]
    dots = area[:, :, 0, :, 0] * (gx[:, :, None] * gx[:, None, :] + gy[:, :, None] * gy[:, None, :])  # |T| g_i·g_j
    for c in range(2):
        b[:, :, c, :, c] += dots
    if mu is None:
        return pattern, slots.reshape(nt, 36), a.reshape(nt, 36), b.reshape(nt, 36)
    b *= mu[:, None, None, None, None]
    a += b
    return pattern, slots.reshape(nt, 36), a.reshape(nt, 36), None


def elasticity_operators(mesh) -> tuple[CellwiseMatrix, CellwiseMatrix]:
    """(λ-part ∫ div u div v, μ-part ∫ 2ε(u):ε(v)) on vector P1, unit coefficients, one structure."""
    pattern, slots, lam, mu = _elasticity_entries(p1_mesh(mesh))
    layout = EntryLayout.of(slots, pattern.nnz)
    # λ and μ parts: one pattern object and one weights structure
    return (CellwiseMatrix(pattern=pattern, weights=layout.weights(lam)),
            CellwiseMatrix(pattern=pattern, weights=layout.weights(mu)))


def _biot_entries(m: P1Mesh) -> tuple[sp.csr_matrix, Index, Array]:
    """Pattern, slots (cells, 6) and entries (cells, 6) of the vector P1 × P1 Biot operator."""
    pattern, slots = block_slots(m, 2, 1)
    nt = m.n_cells
    values = np.broadcast_to((m.areas[:, None, None] / 3.0 * m.grads)[:, :, :, None, None], slots.shape)
    return pattern, slots.reshape(nt, -1), values.reshape(nt, -1)


def biot_operator(mesh) -> CellwiseMatrix:
    """``Σ_T α_T ∫_T p div v`` (rows vector P1 test dofs, columns P1 pressure): |T| g_i[c]/3."""
    pattern, slots, values = _biot_entries(p1_mesh(mesh))
    return _operator(pattern, slots, values)


def _monotone_selection(reduce: Index) -> bool:
    """True if ``reduce`` (full dof → reduced dof, −1 dropped) keeps distinct dofs in their order."""
    kept = reduce[reduce >= 0]
    return bool(np.all(np.diff(kept) > 0))


def _selected_operator(pattern: sp.csr_matrix, slots: Index, values: Array, row_reduce: Index,
                       col_reduce: Index, shape: tuple[int, int]) -> CellwiseMatrix:
    """The operator of the entries (rows, columns) of ``pattern`` that both selections keep,
    renumbered, from the element ``values`` (cells, k) on ``slots`` (cells, k); the selections
    keep their order (:func:`_monotone_selection`)."""
    n = pattern.shape[0]
    rows = np.repeat(np.arange(n, dtype=np.int64), np.diff(pattern.indptr))
    ri, rj = row_reduce[rows], col_reduce[pattern.indices]
    keep = np.flatnonzero((ri >= 0) & (rj >= 0))
    # as components.fem._selected_rows lays out the reduced pattern (same dtypes)
    rows_red, cols_red = ri[keep], rj[keep]
    indptr = np.concatenate([[0], np.cumsum(np.bincount(rows_red, minlength=shape[0]))])
    reduced = sp.csr_matrix((np.ones(keep.size), cols_red, indptr), shape=shape)
    renumber = np.full(pattern.nnz, -1, dtype=np.int32)
    renumber[keep] = np.arange(keep.size, dtype=np.int32)
    layout = EntryLayout.of(renumber[slots], keep.size)
    return CellwiseMatrix(pattern=reduced, weights=layout.weights(values))


def reduced_elasticity_operator(mesh, lam: Array, mu: Array, reduce: Index, n_red: int) -> CellwiseMatrix | None:
    """``components.fem.congruent_cellwise([(λ-part, lam), (μ-part, mu)], reduce, n_red)``
    without the two full operators: the same pattern and weights bit for bit, from the entries
    combined per cell (λ_T a + μ_T b, the products and the sum that function forms entry by
    entry) and gathered once into the kept rows; None unless ``reduce`` only drops dofs and
    keeps their order (no rigid plate), where that function takes the same row selection.

    ``lam``, ``mu``: per-cell scales (material constants).
    """
    reduce = np.asarray(reduce, dtype=np.int64)
    if not _monotone_selection(reduce):
        return None
    # (0 + λa) + μb: the accumulation from zeros of congruent_cellwise, signed zeros included
    pattern, slots, values, _ = _elasticity_entries(p1_mesh(mesh), np.asarray(lam, dtype=float),
                                                    np.asarray(mu, dtype=float))
    return _selected_operator(pattern, slots, values, reduce, reduce, (n_red, n_red))


def reduced_biot_operator(mesh, reduce: Index, n_red: int) -> CellwiseMatrix | None:
    """``congruent_cellwise([(biot_operator(mesh), 1)], reduce, n_red, col_reduce=identity)``
    (TᵀB with unit α) bit for bit without the full operator; None as for
    :func:`reduced_elasticity_operator`."""
    reduce = np.asarray(reduce, dtype=np.int64)
    if not _monotone_selection(reduce):
        return None
    m = p1_mesh(mesh)
    pattern, slots, values = _biot_entries(m)
    values = values * 1.0 + 0.0  # the unit scale and the accumulation from zeros, as there
    n_p = m.n_nodes
    return _selected_operator(pattern, slots, values, reduce, np.arange(n_p, dtype=np.int64), (n_red, n_p))


def strain_operators(mesh) -> tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix]:
    """(D_xx, D_yy, D_xy): cell-mean ε_xx, ε_yy and tensor ε_xy of a vector P1 field (cell × dof).

    Entries that are exactly zero (an edge parallel to an axis) are left out, as in the matrices
    from ``cellwise_vector_operator`` divided by the areas.
    """
    m = p1_mesh(mesh)
    g, t = m.grads, m.t.T.astype(np.int64)  # (cells, 3, 2), (cells, 3)
    nt, ndof = m.n_cells, 2 * m.n_nodes

    def op(cols: list[Index], vals: list[Array]) -> sp.csr_matrix:
        c, v = np.stack(cols, axis=-1).reshape(nt, -1), np.stack(vals, axis=-1).reshape(nt, -1)
        order = np.argsort(c, axis=1)  # 3 or 6 columns per row, sorted
        a = sp.csr_matrix((np.take_along_axis(v, order, 1).reshape(-1), np.take_along_axis(c, order, 1).reshape(-1),
                           np.arange(0, c.size + 1, c.shape[1])), shape=(nt, ndof))
        a.eliminate_zeros()
        return a

    x, y = 2 * t, 2 * t + 1
    return op([x], [g[:, :, 0]]), op([y], [g[:, :, 1]]), op([x, y], [0.5 * g[:, :, 1], 0.5 * g[:, :, 0]])


def gradient_operators(mesh) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """(G_x, G_y): the cell value of ∂p/∂x and ∂p/∂y of a P1 nodal field (cell × vertex)."""
    m = p1_mesh(mesh)
    nt = m.n_cells
    rows, cols = np.repeat(np.arange(nt), 3), m.t.T.reshape(-1)
    return tuple(sp.csr_matrix((m.grads[:, :, k].reshape(-1), (rows, cols)), shape=(nt, m.n_nodes))
                 for k in range(2))

r"""Normal release of a cell: a smeared crack whose faces carry no effective normal stress.

A cell with release factor r ∈ [0, 1) and crack normal n = (cos θ, sin θ) has the effective
stress

.. math::

    \sigma' = \rho\mathbb C(e - w\,n\otimes n) + \zeta\sigma_0,\qquad
    w = \frac{r\, n\cdot(\rho\mathbb C e + \zeta\sigma_0)\cdot n}{\rho(\lambda + 2\mu)},

i.e. the opening strain w removes the fraction r of the normal effective stress:
n·σ'·n = (1 − r) n·(ρCe + ζσ0)·n, while the shear traction on the crack plane and the
stiffness along it are kept (C(n⊗n) = λI + 2μ n⊗n has no shear component on the plane).
With α = 1 in the cell the total normal stress on the faces is then −p (up to the residual
1 − r): the faces carry the fluid pressure. The opening w is part of the total strain e, so the
fluid content α tr e of the cell counts the crack volume and the Biot coupling is unchanged.

Linear in u: with a_c the row of n·Ce·n = (C n⊗n):e of the cell's P1 strain,

* stiffness: ρ K_c − (r ρ |T| / (λ + 2μ)) a_c a_cᵀ, a rank-1 change per released cell;
* prestress: ζσ0 − r (C n⊗n) n·ζσ0·n / (λ + 2μ), with (C n⊗n)_zz = λ in plane strain;
* mean of the stress: lower by r K_b (ρ a_c·u + n·ζσ0·n)/(λ + 2μ), since tr(C n⊗n)/3 = K_b. The
  mechanics' ``mean_total_stress`` output does not take this term: it is the fixed-stress exchange
  ζσ̄0 + ρK_b ε_v − αp̄, which keeps the flow's fluid content α ε_v of the total strain exact, so
  the split converges to the monolithic solution.

The opening is the normal-gap law of :mod:`topology.contact` (``law = "gap"``): its energy,
min over w ≥ 0, is convex in e, so the open set is the solution of a convex problem.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

__all__ = ["NormalRelease", "normal_stiffness"]

Array = NDArray[np.float64]


def normal_stiffness(angle: Array, lam: Array, mu: Array) -> tuple[Array, Array]:
    """(C n⊗n as (xx, yy, xy, zz) per cell, n·C·n = λ + 2μ) for the normals at ``angle`` [rad].

    >>> cnn, m = normal_stiffness(np.array([0.0]), np.array([1.0]), np.array([1.0]))
    >>> cnn.round(12).tolist(), m.tolist()
    ([[3.0, 1.0, 0.0, 1.0]], [3.0])
    """
    nx, ny = np.cos(angle), np.sin(angle)
    lam, mu = np.broadcast_to(lam, nx.shape), np.broadcast_to(mu, nx.shape)
    cnn = np.stack([lam + 2 * mu * nx * nx, lam + 2 * mu * ny * ny, 2 * mu * nx * ny, lam], axis=1)
    return cnn, lam + 2 * mu


@dataclass(frozen=True)
class NormalRelease:
    """The released cells of one set of inputs and their operators (full dofs)."""

    #: released cells
    cells: NDArray[np.intp]
    #: C n⊗n per released cell, (k, 4): xx, yy, xy (tensor), zz
    cnn: Array
    #: r/(λ + 2μ) per released cell [1/Pa]
    factor: Array
    #: crack normals (k, 2)
    normals: Array
    #: the cell strain operators (Dxx, Dyy, Dxy) on the full dofs, for :attr:`A` (None: the
    #: per-cell arrays only, e.g. of a subset of the cells)
    strain: tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix] | None = field(default=None, repr=False)

    @classmethod
    def of(cls, release: Array, angle: Array, *, lam: Array, mu: Array,
           strain: tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix] | None = None) -> NormalRelease:
        cells = np.flatnonzero(np.asarray(release) > 0.0)
        lam = np.broadcast_to(np.asarray(lam, dtype=float), release.shape)[cells]
        mu = np.broadcast_to(np.asarray(mu, dtype=float), release.shape)[cells]
        th = np.asarray(angle, dtype=float)[cells]
        cnn, m = normal_stiffness(th, lam, mu)
        return cls(cells=cells, cnn=cnn, factor=np.asarray(release, dtype=float)[cells] / m,
                   normals=np.stack([np.cos(th), np.sin(th)], axis=1), strain=strain)

    @cached_property
    def A(self) -> sp.csr_matrix:
        """(k × n_dofs) rows a_c: a_c·u = n·Ce·n of the cell (C of the rock, without ρ); built on
        first use (the prestress and the mean stress need only the per-cell arrays)."""
        if self.strain is None:
            raise ValueError("NormalRelease.A: built without the strain operators")
        Dxx, Dyy, Dxy = (D[self.cells] for D in self.strain)
        c = self.cnn
        return (sp.diags(c[:, 0]) @ Dxx + sp.diags(c[:, 1]) @ Dyy + sp.diags(2.0 * c[:, 2]) @ Dxy).tocsr()

    @property
    def empty(self) -> bool:
        return self.cells.size == 0

    def stiffness(self, rho: Array, areas: Array, T: sp.csr_matrix | None = None) -> sp.csr_matrix:
        """Σ_c (r ρ |T| / (λ + 2μ)) a_c a_cᵀ, to subtract from K (on ũ if ``T`` is given)."""
        A = self.A if T is None else (self.A @ T).tocsr()
        w = self.factor * np.asarray(rho)[self.cells] * np.asarray(areas)[self.cells]
        return (A.T @ sp.diags(w) @ A).tocsr()

    def normal_prestress(self, prestress: Array) -> Array:
        """n·ζσ0·n per released cell, from the (n_cells, 4) prestress ζσ0."""
        s = prestress[self.cells]
        n = self.normals
        return n[:, 0] ** 2 * s[:, 0] + n[:, 1] ** 2 * s[:, 1] + 2 * n[:, 0] * n[:, 1] * s[:, 2]

    def released_prestress(self, prestress: Array) -> Array:
        """ζσ0 − r (C n⊗n) n·ζσ0·n/(λ + 2μ): the prestress of the weak form, (n_cells, 4)."""
        out = np.array(prestress, dtype=float, copy=True)
        if not self.empty:
            out[self.cells] -= (self.factor * self.normal_prestress(prestress))[:, None] * self.cnn
        return out

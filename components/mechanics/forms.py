"""Weak forms of the mechanics component, each a small named factory (unit coefficients).

Per-cell coefficients (ρλ, ρμ, α) are applied by :class:`components.fem.CellwiseMatrix`, so
every form here is assembled once per mesh with a unit coefficient. For vector P1 the solver
takes the closed forms of :mod:`components.p1_assembly` (equal to the quadrature of these forms
to rounding); :func:`skfem_cellwise_operators` assembles them for any other element.
"""

from __future__ import annotations

from dataclasses import dataclass

import scipy.sparse as sp
from skfem import Basis, BilinearForm, LinearForm
from skfem.helpers import ddot, div, dot, sym_grad

from ..fem import CellwiseMatrix, cell_areas, cellwise_vector_operator

__all__ = [
    "CellwiseOperators",
    "biot_coupling",
    "lambda_part",
    "mu_part",
    "skfem_cellwise_operators",
    "strain_component",
    "traction_load",
]


@BilinearForm
def lambda_part(u, v, w):
    """λ-part of plane-strain elasticity with λ = 1: div u div v."""
    return div(u) * div(v)


@BilinearForm
def mu_part(u, v, w):
    """μ-part of plane-strain elasticity with μ = 1: 2 ε(u):ε(v)."""
    return 2.0 * ddot(sym_grad(u), sym_grad(v))


@BilinearForm
def biot_coupling(p, v, w):
    """Biot term with α = 1: ∫ p div v (trial p scalar, test v vector)."""
    return p * div(v)


def strain_component(i: int, j: int) -> LinearForm:
    """∫_T ε_ij(v) per cell; divided by |T| it gives the cell-mean strain operator."""

    @LinearForm
    def form(v, w):
        return sym_grad(v)[i, j]

    return form


@LinearForm
def traction_load(v, w):
    """∫_Γ t·v ds for a traction vector passed as ``t`` (shape (2, ...))."""
    return dot(w["t"], v)


@dataclass(frozen=True, kw_only=True)
class CellwiseOperators:
    """The mechanics operators with per-cell coefficients, assembled once per mesh."""

    lam: CellwiseMatrix  #: :func:`lambda_part`
    mu: CellwiseMatrix  #: :func:`mu_part`
    biot: CellwiseMatrix  #: :func:`biot_coupling` (rows: displacement dofs, columns: pressure)
    strain: tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix]  #: cell-mean ε_xx, ε_yy, ε_xy (cell × dof)


def skfem_cellwise_operators(basis: Basis, p_basis: Basis) -> CellwiseOperators:
    """:class:`CellwiseOperators` by scikit-fem's quadrature of the forms of this module (any element)."""
    inv_a = sp.diags(1.0 / cell_areas(basis.mesh))
    strain = tuple((inv_a @ cellwise_vector_operator(strain_component(i, j), basis).T).tocsr()
                   for i, j in ((0, 0), (1, 1), (0, 1)))
    return CellwiseOperators(lam=CellwiseMatrix.from_form(lambda_part, basis),
                             mu=CellwiseMatrix.from_form(mu_part, basis),
                             biot=CellwiseMatrix.from_form(biot_coupling, p_basis, basis),
                             strain=strain)

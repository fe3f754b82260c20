"""Weak forms of the mechanics component, each a small named factory (unit coefficients).

Per-cell coefficients (ρλ, ρμ, α) are applied by :class:`components.fem.CellwiseMatrix`, so
every form here is assembled once per mesh with a unit coefficient.
"""

from __future__ import annotations

from skfem import BilinearForm, LinearForm
from skfem.helpers import ddot, div, dot, sym_grad

__all__ = [
    "biot_coupling",
    "lambda_part",
    "mu_part",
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

"""Weak forms of the flow component (unit coefficients; cell factors via CellwiseMatrix)."""

from __future__ import annotations

from skfem import BilinearForm
from skfem.helpers import dot, grad

__all__ = ["darcy", "mass"]


@BilinearForm
def darcy(p, q, w):
    """Darcy term with k/μ_f = 1: ∫ ∇p·∇q."""
    return dot(grad(p), grad(q))


@BilinearForm
def mass(p, q, w):
    """Consistent mass with unit coefficient: ∫ p q (storage 1/M)."""
    return p * q

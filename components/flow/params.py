"""Parameters of the flow component (SI units)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

__all__ = ["FlowParams"]


@dataclass(frozen=True, kw_only=True)
class FlowParams:
    """Flow settings.

    * ``well``: name of a boundary or region where p = ``well_pressure`` (input);
    * ``drained``: names of boundaries or regions where p = 0;
    * no-flow everywhere else.

    Fixed-stress stabilisation L(x) = ``stabilisation_scale`` · α(x)² / K_dr(x), with
    K_dr = ρ(x)·K(x) of kind ``bulk_modulus`` (``3d`` λ+2μ/3, the seed's K_b, for which the
    scheme is exactly seed eq. (28); ``2d`` λ+μ; ``oedometric`` λ+2μ). ``stabilisation =
    "global"`` uses one L from the intact rock everywhere, the variant that diverges inside a
    damaged band (physics.md §4.3); it is kept for the stability studies.
    """

    well: str | None = None
    drained: tuple[str, ...] = ()
    stabilisation: Literal["cellwise", "global"] = "cellwise"
    stabilisation_scale: float = 1.0
    bulk_modulus: Literal["3d", "2d", "oedometric"] = "3d"
    #: form of the mean total stress received from the mechanics: "cell_mean" (one value per cell,
    #: exact for P1 mechanics) or "vertices" (σ̄_t at the three vertices of each cell, linear in
    #: the cell: exact for P2 mechanics, whose div u is linear in a cell); the source term and the
    #: α²/K_b and L(x) mass terms are then integrated exactly (consistent P1 mass)
    stress_exchange: Literal["cell_mean", "vertices"] = "cell_mean"
    #: Aguilar et al. perturbation β(∇∂_t p, ∇q), β = factor · h²/(4ρ(λ+2μ)) with h the
    #: longest edge of the cell (so on right triangles factor 0.5 is the 1D value of
    #: Aguilar et al.); 0 = off. In damaged cells β grows like 1/ρ0.
    pressure_stabilisation: float = 0.0

    def __post_init__(self) -> None:
        if self.stabilisation not in ("cellwise", "global"):
            raise ValueError(f"flow.stabilisation = {self.stabilisation!r}: allowed 'cellwise', 'global'")
        if not (math.isfinite(self.stabilisation_scale) and self.stabilisation_scale >= 0):
            raise ValueError(
                f"flow.stabilisation_scale = {self.stabilisation_scale!r}: must be finite and >= 0"
            )
        if self.stress_exchange not in ("cell_mean", "vertices"):
            raise ValueError(f"flow.stress_exchange = {self.stress_exchange!r}: allowed 'cell_mean', 'vertices'")
        if self.bulk_modulus not in ("3d", "2d", "oedometric"):
            raise ValueError(f"flow.bulk_modulus = {self.bulk_modulus!r}: allowed '3d', '2d', 'oedometric'")
        if not (math.isfinite(self.pressure_stabilisation) and self.pressure_stabilisation >= 0):
            raise ValueError(f"flow.pressure_stabilisation = {self.pressure_stabilisation!r}: must be >= 0")

"""Parameters and boundary conditions of the mechanics component (SI units)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

__all__ = ["Fixed", "MechanicsParams", "RigidPlate", "Roller", "Traction"]


@dataclass(frozen=True, kw_only=True)
class Fixed:
    """Prescribed displacement ``value`` [m] on the listed components of a named boundary."""

    boundary: str
    value: tuple[float, float] = (0.0, 0.0)
    components: tuple[str, ...] = ("x", "y")

    def __post_init__(self) -> None:
        bad = [c for c in self.components if c not in ("x", "y")]
        if bad or not self.components:
            raise ValueError(f"Fixed({self.boundary}).components = {self.components!r}: allowed 'x', 'y'")


@dataclass(frozen=True, kw_only=True)
class Roller:
    """u·n = 0 on a named, axis-aligned boundary; tangential motion free."""

    boundary: str


@dataclass(frozen=True, kw_only=True)
class Traction:
    """Surface traction vector ``traction`` = (t_x, t_y) [Pa] on a named boundary.

    Tension positive: a compressive load on a top face is ``(0, -q)``.
    """

    boundary: str
    traction: tuple[float, float]


@dataclass(frozen=True, kw_only=True)
class RigidPlate:
    """A rigid, frictionless plate: uniform normal displacement carrying a resultant force.

    ``force`` [N/m] is the compressive resultant per unit thickness pushing the plate into
    the body (Mandel: F on the quarter model). Tangential motion is free.
    """

    boundary: str
    force: float

    def __post_init__(self) -> None:
        if not math.isfinite(self.force):
            raise ValueError(f"RigidPlate({self.boundary}).force = {self.force!r}: must be finite")


BoundaryCondition = Fixed | Roller | Traction | RigidPlate


@dataclass(frozen=True, kw_only=True)
class MechanicsParams:
    """Mechanics settings.

    The in-situ stress ``insitu_stress`` is (σxx, σyy, σxy, σzz) [Pa], tension positive,
    either one tuple for the whole domain or an (n_cells, 4) array. It enters the weak form
    as seed eq. (27): ``∫ σ(u):∇ˢη = ∫ α p div η − ∫ ζ σ0:∇ˢη`` with the per-cell prestress
    factor ζ = ζ_in·ρ^[follows], ζ_in the input ``prestress_factor`` (default 1):

    * ``prestress_follows_damage = False``: ζ = ζ_in (1 unless set: every cell carries σ0);
    * ``True``: ζ = ζ_in·ρ(x) (a damaged cell sheds its in-situ stress, physics.md §1.3b);
    * ``"open"``: ζ = ζ_in, written per cell by the topology contact rule
      (:mod:`topology.contact`: a damaged cell sheds σ0 only while it is open).
    """

    element: Literal["P1", "P2"] = "P1"
    boundary_conditions: tuple[BoundaryCondition, ...] = ()
    insitu_stress: tuple[float, float, float, float] | np.ndarray = (0.0, 0.0, 0.0, 0.0)
    prestress_follows_damage: bool | Literal["open"] = False
    #: solve equilibrium with the initial inputs during setup (undrained start)
    equilibrate_at_start: bool = False
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.element not in ("P1", "P2"):
            raise ValueError(f"mechanics.element = {self.element!r}: allowed 'P1', 'P2'")
        if self.prestress_follows_damage not in (True, False, "open"):
            raise ValueError(f"mechanics.prestress_follows_damage = {self.prestress_follows_damage!r}: "
                             "allowed true, false, 'open'")
        s = np.asarray(self.insitu_stress, dtype=float)
        if s.shape[-1] != 4 or not np.all(np.isfinite(s)):
            raise ValueError(
                f"mechanics.insitu_stress: expected 4 finite components (xx, yy, xy, zz), got {s.shape}"
            )

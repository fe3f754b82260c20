"""Per-cell poroelastic material data with SI units.

Heterogeneous, layered and noisy media are all just per-cell arrays here; scenes build them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

__all__ = ["PoroMaterial", "lame"]


def lame(E, nu):
    """Plane-strain Lamé parameters (λ, μ) [Pa] from Young's modulus E [Pa] and ν [-].

    >>> lam, mu = lame(10e9, 0.25)
    >>> float(lam) / 1e9, float(mu) / 1e9
    (4.0, 4.0)
    """
    E = np.asarray(E, dtype=float)
    nu = np.asarray(nu, dtype=float)
    return E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))


def _cells(name: str, value, n: int, *, lower: float, strict: bool = True, upper=None,
           allow_inf: bool = False) -> NDArray[np.float64]:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"material.{name}: expected a scalar or {n} cell values, got shape {arr.shape}")
    if np.any(np.isnan(arr)) or (not allow_inf and np.any(np.isinf(arr))):
        raise ValueError(f"material.{name}: values must be finite{' or inf' if allow_inf else ''}")
    bad = (arr <= lower) if strict else (arr < lower)
    if upper is not None:
        bad |= arr >= upper
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        rng = f"{'>' if strict else '>='} {lower}" + (f" and < {upper}" if upper is not None else "")
        raise ValueError(f"material.{name} = {arr[i]!r} (cell {i}) out of range: must be {rng}")
    arr = arr.copy()
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, kw_only=True)
class PoroMaterial:
    """Intact poroelastic properties, one value per cell.

    Examples
    --------
    >>> m = PoroMaterial.uniform(4, E=10e9, nu=0.25, alpha=0.8, biot_modulus=math.inf,
    ...                          permeability=1e-15, viscosity=1e-3)
    >>> float(m.K_b[0]) / 1e9
    6.666666666666666
    """

    #: Young's modulus [Pa]
    E: NDArray[np.float64]
    #: Poisson ratio [-], 0 < ν < 0.5
    nu: NDArray[np.float64]
    #: Biot–Willis coefficient [-], 0 < α ≤ 1
    alpha: NDArray[np.float64]
    #: Biot modulus M [Pa]; ``inf`` for incompressible constituents
    biot_modulus: NDArray[np.float64]
    #: intrinsic permeability [m^2]
    permeability: NDArray[np.float64]
    #: fluid viscosity [Pa s]
    viscosity: float

    def __post_init__(self) -> None:
        n = np.asarray(self.E).size
        object.__setattr__(self, "E", _cells("E", self.E, n, lower=0.0))
        object.__setattr__(self, "nu", _cells("nu", self.nu, n, lower=0.0, strict=False, upper=0.5))
        object.__setattr__(self, "alpha", _cells("alpha", self.alpha, n, lower=0.0, strict=False))
        if np.any(self.alpha > 1.0):
            raise ValueError(f"material.alpha = {self.alpha.max()!r} out of range: must be <= 1")
        object.__setattr__(
            self, "biot_modulus", _cells("biot_modulus", self.biot_modulus, n, lower=0.0, allow_inf=True)
        )
        object.__setattr__(self, "permeability", _cells("permeability", self.permeability, n, lower=0.0))
        if not (math.isfinite(self.viscosity) and self.viscosity > 0):
            raise ValueError(f"fluid.viscosity = {self.viscosity!r} out of range: must be > 0")

    @classmethod
    def uniform(cls, n_cells: int, **kw) -> PoroMaterial:
        """Broadcast scalar properties to ``n_cells`` cells."""
        arrays = {k: np.full(n_cells, float(v)) for k, v in kw.items() if k != "viscosity"}
        return cls(viscosity=float(kw["viscosity"]), **arrays)

    @property
    def n_cells(self) -> int:
        return int(self.E.size)

    @cached_property
    def lam(self) -> NDArray[np.float64]:
        return lame(self.E, self.nu)[0]

    @cached_property
    def mu(self) -> NDArray[np.float64]:
        return lame(self.E, self.nu)[1]

    @cached_property
    def K_b(self) -> NDArray[np.float64]:
        """Drained bulk modulus of the seed, eq. (20): (3λ + 2μ)/3 [Pa]."""
        return self.lam + 2.0 * self.mu / 3.0

    def bulk_modulus(self, kind: str) -> NDArray[np.float64]:
        """K_dr for the fixed-stress stabilisation: ``3d`` λ+2μ/3, ``2d`` λ+μ, ``oedometric`` λ+2μ."""
        if kind == "3d":
            return self.K_b
        if kind == "2d":
            return self.lam + self.mu
        if kind == "oedometric":
            return self.lam + 2.0 * self.mu
        raise ValueError(f"bulk modulus kind {kind!r}: allowed '3d', '2d', 'oedometric'")

    def subset(self, cells: NDArray[np.int64]) -> PoroMaterial:
        """Material of a subset of cells (used when transferring to a refined mesh)."""
        return PoroMaterial(
            E=self.E[cells], nu=self.nu[cells], alpha=self.alpha[cells],
            biot_modulus=self.biot_modulus[cells], permeability=self.permeability[cells],
            viscosity=self.viscosity,
        )

"""Coupling settings and reports."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

__all__ = ["CouplingDidNotConverge", "CouplingSettings", "IterationResidual", "StepReport"]

Scheme = Literal["fixed_stress", "fixed_strain", "drained", "undrained", "monolithic"]
SCHEMES = ("fixed_stress", "fixed_strain", "drained", "undrained", "monolithic")


@dataclass(frozen=True, kw_only=True)
class CouplingSettings:
    """How mechanics and flow are coupled within a time step.

    Convergence is preCICE-like: for pressure and for mean total stress separately, the
    iteration stops when ``‖Δx‖₂ ≤ max(rel_tol·‖x‖₂, abs_tol·√n)`` for *both*, where Δx is
    the change between two iterates.
    """

    scheme: Scheme = "fixed_stress"
    #: relative tolerance on the iterate change [-]
    rel_tol: float = 1e-8
    #: absolute tolerance on the pressure change, RMS [Pa]
    abs_tol_pressure: float = 1e-3
    #: absolute tolerance on the mean-total-stress change, RMS [Pa]
    abs_tol_stress: float = 1e-3
    max_iterations: int = 200
    acceleration: Literal["none", "aitken", "anderson"] = "anderson"
    anderson_depth: int = 5
    #: number of earlier time steps whose Anderson columns are reused (0: none)
    reuse: int = 0
    #: relaxation of the first iteration (and of plain iterations) [-]
    relaxation: float = 1.0
    #: raise early when the residual grows by this factor over its first value
    divergence_factor: float = 1e8
    #: the fixed-point iterate: "stacked" (pressure and σ̄ together; always so for 'undrained')
    #: or "pressure" (the pressure the mechanics receives, σ̄ follows from it: a 3× shorter
    #: vector for the acceleration, but Anderson fits p alone and the σ̄ measure is the change
    #: between passes, so it takes more iterations — Mandel +9 %, damaged band +20-50 %)
    iterate: Literal["pressure", "stacked"] = "stacked"
    #: factorisation of the monolithic block: "superlu" (LU with a symmetric ordering, refactorised
    #: whenever the block changes), "cholmod" (CHOLMOD's LDLᵀ of the quasi-definite block, updated
    #: by low rank when few rows change, e.g. a contact toggle; needs scikit-sparse) or "auto"
    #: (CHOLMOD when scikit-sparse is importable, else SuperLU; as the mechanics' factorisation)
    block_solver: Literal["auto", "superlu", "cholmod"] = "auto"

    def __post_init__(self) -> None:
        if self.scheme not in SCHEMES:
            raise ValueError(f"coupling.scheme = {self.scheme!r}: allowed {', '.join(SCHEMES)}")
        if self.block_solver not in ("auto", "superlu", "cholmod"):
            raise ValueError(f"coupling.block_solver = {self.block_solver!r}: allowed 'auto', 'superlu', 'cholmod'")
        for k in ("rel_tol", "abs_tol_pressure", "abs_tol_stress"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"coupling.{k} = {v!r}: must be finite and >= 0")
        if self.rel_tol == 0 and self.abs_tol_pressure == 0:
            raise ValueError("coupling: rel_tol and abs_tol_pressure cannot both be 0")
        if not (isinstance(self.max_iterations, int) and 1 <= self.max_iterations <= 100000):
            raise ValueError(f"coupling.max_iterations = {self.max_iterations!r}: must be an integer in [1, 100000]")
        if self.acceleration not in ("none", "aitken", "anderson"):
            raise ValueError(
                f"coupling.acceleration = {self.acceleration!r}: allowed 'none', 'aitken', 'anderson'"
            )
        if not (isinstance(self.anderson_depth, int) and 1 <= self.anderson_depth <= 100):
            raise ValueError(f"coupling.anderson_depth = {self.anderson_depth!r}: must be in [1, 100]")
        if not (isinstance(self.reuse, int) and 0 <= self.reuse <= 100):
            raise ValueError(f"coupling.reuse = {self.reuse!r}: must be in [0, 100]")
        if self.iterate not in ("pressure", "stacked"):
            raise ValueError(f"coupling.iterate = {self.iterate!r}: allowed 'pressure', 'stacked'")
        if not (0 < self.relaxation <= 2):
            raise ValueError(f"coupling.relaxation = {self.relaxation!r}: must be in (0, 2]")


@dataclass(frozen=True)
class IterationResidual:
    """Change between two iterates: absolute RMS and relative norms [Pa, -]."""

    iteration: int
    pressure_rms: float
    pressure_rel: float
    stress_rms: float
    stress_rel: float


@dataclass(frozen=True)
class StepReport:
    """What one coupled step did."""

    time: float
    dt: float
    iterations: int
    converged: bool
    history: tuple[IterationResidual, ...] = field(default=())


class CouplingDidNotConverge(RuntimeError):
    """A coupled step did not converge; carries the residual history."""

    def __init__(self, message: str, *, time: float, dt: float,
                 history: tuple[IterationResidual, ...]) -> None:
        lines = [message, f"step t = {float(time)!r} s, dt = {float(dt)!r} s; residual history (iteration: "
                 "pressure RMS [Pa] / rel, stress RMS [Pa] / rel):"]
        shown = history if len(history) <= 12 else (*history[:6], *history[-6:])
        for h in shown:
            lines.append(f"  {h.iteration:4d}: {h.pressure_rms:.3e} / {h.pressure_rel:.3e}, "
                         f"{h.stress_rms:.3e} / {h.stress_rel:.3e}")
        super().__init__("\n".join(lines))
        self.time, self.dt, self.history = float(time), float(dt), history

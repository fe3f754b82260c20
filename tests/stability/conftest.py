"""Set-ups and measures shared by the stability tests and ``benchmarks/stability_charts.py``.

Everything here is a plain function (the chart script loads this file by path, so that the
charts come from exactly the set-ups the tests assert on); the fixtures at the bottom only
hand the functions to the tests.

* :func:`column` — Terzaghi column one element wide on rollers (uniaxial strain), for the
  split-against-τ study and for the first step of P1-P1 from rest (physics.md §5.3);
* :func:`footing` — the intact-rock footing of physics.md §4.3 for the L-scale study;
* :func:`damaged_band` — the band of ``tests/coupler/test_damaged_band.py``;
* :func:`run_one_step` — one coupled step that returns the residual history whether or not
  it converged; :func:`contraction_factor` — the asymptotic contraction read from it;
* :func:`first_step_profile`, :func:`overshoot`, :func:`rise_toward_drained_face` — the
  P1-P1 oscillation measures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from numpy.typing import NDArray

from components.flow import FlowParams
from components.materials import PoroMaterial, lame
from components.mechanics import Fixed, MechanicsParams, Roller, Traction
from components.mesh import rectangle, with_rectangle_boundaries
from coupler import CouplingDidNotConverge, CouplingSettings, Simulation
from coupler.settings import IterationResidual

#: drained elastic constants of every set-up here: E [Pa], ν [-] (λ = μ = 1e9 Pa)
E, NU = 2.5e9, 0.25
LAM, MU = (float(v) for v in lame(E, NU))
#: oedometric (constrained) modulus λ + 2μ [Pa], the drained stiffness of uniaxial strain
K_V = LAM + 2 * MU
#: plane-strain in-plane bulk modulus λ + μ [Pa], the K_dr of the L scale study
K_2D = LAM + MU
#: 3D bulk modulus λ + 2μ/3 [Pa], the flow component's default K_dr (``bulk_modulus="3d"``)
K_3D = LAM + 2 * MU / 3
VISCOSITY = 1e-3
PERMEABILITY = 1e-16
#: mobility κ = k/μ_f [m^2/(Pa s)]
KAPPA = PERMEABILITY / VISCOSITY
LOAD = 1e6


def plain(scheme: str = "fixed_stress", *, max_iterations: int = 400, rel_tol: float = 1e-10,
          divergence_factor: float = 1e6, acceleration: str = "none", anderson_depth: int = 5) -> CouplingSettings:
    """Coupling settings for contraction measurements: only the relative tolerance stops."""
    return CouplingSettings(scheme=scheme, acceleration=acceleration, anderson_depth=anderson_depth,
                            rel_tol=rel_tol, abs_tol_pressure=0.0, abs_tol_stress=0.0,
                            max_iterations=max_iterations, divergence_factor=divergence_factor)


def _column_mechanics(element: str) -> MechanicsParams:
    return MechanicsParams(element=element, boundary_conditions=(
        Fixed(boundary="bottom"), Roller(boundary="left"), Roller(boundary="right"),
        Traction(boundary="top", traction=(0.0, -LOAD))))


def column(*, n: int = 20, biot_modulus: float = math.inf, element: str = "P1",
           coupling: CouplingSettings | None = None, flow: FlowParams | None = None) -> Simulation:
    """Unit column, ``n`` square cells (two triangles each) high and one wide, from rest.

    Base fixed and impermeable, sides on rollers (so u_x ≡ 0: uniaxial strain), top drained
    and loaded by −``LOAD`` from t = 0⁺; the initial state is p = 0, u = 0 (sudden load).
    """
    h = 1.0 / n
    d = rectangle(h, 1.0, h)
    mat = PoroMaterial.uniform(d.n_cells, E=E, nu=NU, alpha=1.0, biot_modulus=biot_modulus,
                               permeability=PERMEABILITY, viscosity=VISCOSITY)
    return Simulation.build(d, mat, _column_mechanics(element), flow or FlowParams(drained=("top",)),
                            coupling or CouplingSettings(scheme="monolithic"))


def footing(*, scale: float, storage_mu: float, kappa_dt: float, n: int = 16, element: str = "P1",
            coupling: CouplingSettings | None = None) -> tuple[Simulation, float]:
    """The footing of physics.md §4.3 with L = ``scale``·α²/K_2D; returns (sim, Δt).

    Unit square, α = 1, μ = 1e9 Pa, ν = 0.25; bottom fixed, sides on rollers, a load −``LOAD``
    on the top for x < 0.5, the whole top drained. ``storage_mu`` = S·μ with S = 1/M and
    ``kappa_dt`` = κ μ Δt / H² (the dimensionless groups of the physics.md table).
    """
    d = rectangle(1.0, 1.0, 1.0 / n)
    d = with_rectangle_boundaries(d, (0.0, 0.0, 1.0, 1.0),
                                  extra={"footing": lambda x: (np.abs(x[1] - 1.0) < 1e-9) & (x[0] < 0.5)})
    mat = PoroMaterial.uniform(d.n_cells, E=E, nu=NU, alpha=1.0, biot_modulus=MU / storage_mu,
                               permeability=PERMEABILITY, viscosity=VISCOSITY)
    mech = MechanicsParams(element=element, boundary_conditions=(
        Fixed(boundary="bottom"), Roller(boundary="left"), Roller(boundary="right"),
        Traction(boundary="footing", traction=(0.0, -LOAD))))
    flow = FlowParams(drained=("top",), bulk_modulus="2d", stabilisation_scale=scale)
    sim = Simulation.build(d, mat, mech, flow, coupling or plain())
    return sim, kappa_dt / (KAPPA * MU)


#: the band of tests/coupler/test_damaged_band.py (and physics.md §4.3, h = 1/24)
BAND = dict(E=2.5e9, nu=0.25, alpha_r=0.8, alpha_f=1.0, biot_modulus=1e11, k_r=1e-16, load=1e6, dt=1.0)


def damaged_band(*, rho0: float, stabilisation: str, k_contrast: float = 1e3, scale: float = 1.0,
                 n: int = 24, coupling: CouplingSettings | None = None) -> Simulation:
    """Unit square with the damaged band |y − 0.5| < 0.05, 0.25 < x < 0.75 (stiffness ρ0C).

    α_r = 0.8 (α_f = 1 in the band), M = 1e11 Pa (S·μ = 0.01), k_f = ``k_contrast``·k_r,
    κ_r μ Δt = 1e-4 for Δt = 1 s; bottom fixed, sides on rollers, top loaded and drained.
    L(x) = ``scale``·α(x)²/(ρ(x)K_3D) cell-wise, or ``scale``·α_r²/K_3D everywhere (global).
    """
    b = BAND
    d = rectangle(1.0, 1.0, 1.0 / n)
    c = d.centroids
    band = (np.abs(c[:, 1] - 0.5) < 0.05) & (c[:, 0] > 0.25) & (c[:, 0] < 0.75)
    mat = PoroMaterial.uniform(d.n_cells, E=b["E"], nu=b["nu"], alpha=b["alpha_r"],
                               biot_modulus=b["biot_modulus"], permeability=b["k_r"], viscosity=VISCOSITY)
    mech = MechanicsParams(boundary_conditions=(
        Fixed(boundary="bottom"), Roller(boundary="left"), Roller(boundary="right"),
        Traction(boundary="top", traction=(0.0, -b["load"]))))
    flow = FlowParams(drained=("top",), stabilisation=stabilisation, stabilisation_scale=scale)
    sim = Simulation.build(d, mat, mech, flow, coupling or plain())
    sim.set_cell_inputs(stiffness_factor=np.where(band, rho0, 1.0),
                        biot_alpha=np.where(band, b["alpha_f"], b["alpha_r"]),
                        permeability=np.where(band, b["k_r"] * k_contrast, b["k_r"]))
    return sim


@dataclass(frozen=True)
class StepOutcome:
    """One coupled step: did it converge, in how many iterations, with which residuals."""

    converged: bool
    diverged: bool
    iterations: int
    history: tuple[IterationResidual, ...]

    @property
    def contraction(self) -> float:
        return contraction_factor(self.history)


def run_one_step(sim: Simulation, dt: float) -> StepOutcome:
    """One step; a :class:`CouplingDidNotConverge` is caught and its history kept."""
    try:
        r = sim.step(dt)
    except CouplingDidNotConverge as err:
        return StepOutcome(False, "diverged" in str(err), len(err.history), err.history)
    return StepOutcome(True, False, r.iterations, r.history)


def contraction_factor(history, *, window: int = 10, floor: float = 1e-9) -> float:
    """Asymptotic contraction ρ = (r_k / r_{k−m})^{1/m} of the pressure-change RMS r_k.

    The last ``m`` ≤ ``window`` ratios are taken before the residual first drops below
    ``floor`` × its maximum (round-off then dominates the ratio). Iterations whose change is
    exactly 0 (the first pass of a flow-first split from rest) are skipped. ρ > 1 means the
    iteration diverges, ρ < 1 that it contracts.
    """
    r = np.array([h.pressure_rms for h in history], dtype=float)
    r = r[np.isfinite(r) & (r > 0)]
    if r.size < 3:
        return 0.0
    below = np.flatnonzero(r < floor * r.max())
    if below.size:
        r = r[: max(below[0], 3)]
    m = min(window, r.size - 2)  # skip the first ratio (start-up transient)
    return float((r[-1] / r[-1 - m]) ** (1.0 / m))


def first_step_profile(r: float, *, element: str = "P1", pressure_stabilisation: float = 0.0,
                       n: int = 20) -> tuple[Simulation, NDArray[np.float64]]:
    """Terzaghi's first step from rest with r = c_vΔt/h² (physics.md §5.3); returns (sim, p/p0).

    Incompressible constituents (1/M = 0) and α = 1, so p0 = σ0 = ``LOAD`` and
    c_v = κ(λ+2μ); h = 1/n is the cell height (the legs of the right triangles).
    Monolithic scheme: one block solve of the same discretisation, no split error.
    """
    h = 1.0 / n
    flow = FlowParams(drained=("top",), pressure_stabilisation=pressure_stabilisation)
    sim = column(n=n, element=element, flow=flow, coupling=CouplingSettings(scheme="monolithic"))
    sim.step(r * h * h / (KAPPA * K_V))
    return sim, sim.field("pressure") / LOAD


def overshoot(p_rel: NDArray[np.float64]) -> float:
    """max p/p0 − 1 (≤ 0 when no node exceeds the undrained pressure)."""
    return float(np.max(p_rel) - 1.0)


def rise_toward_drained_face(sim: Simulation, p_rel: NDArray[np.float64]) -> float:
    """Largest increase of p/p0 toward the drained top along any vertical line of nodes.

    A monotone first-step profile decreases toward the drained face, so this is ≤ 0 then.
    """
    x, z = sim.domain.mesh.p
    worst = -np.inf
    for xl in np.unique(np.round(x, 12)):
        line = np.flatnonzero(np.isclose(x, xl))
        line = line[np.argsort(z[line])]
        worst = max(worst, float(np.max(np.diff(p_rel[line]))))
    return worst


@pytest.fixture(scope="session")
def cases():
    """The set-ups and measures of this module, as one namespace."""
    import types

    return types.SimpleNamespace(
        column=column, footing=footing, damaged_band=damaged_band, plain=plain,
        run_one_step=run_one_step, contraction_factor=contraction_factor,
        first_step_profile=first_step_profile, overshoot=overshoot,
        rise_toward_drained_face=rise_toward_drained_face,
        K_V=K_V, K_2D=K_2D, K_3D=K_3D, KAPPA=KAPPA, MU=MU, BAND=BAND,
    )

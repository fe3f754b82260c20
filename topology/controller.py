r"""Topology controller: topological-derivative nucleation and propagation (seed Algorithm 1).

The controller sits *between* coupling steps and never reaches into a solver. After every
step it reads component outputs (cell strain, the nodal pressure the mechanics used) and
writes the per-cell inputs back through the component interface:

* stiffness factor ρ: 1 intact, ρ0 damaged;
* Biot coefficient α: α_m (the material's) intact, α^f damaged;
* permeability k: k_r (the material's) intact, k_f damaged.

Topological derivative
----------------------
Per cell outside the damaged set ω (cell means of strain and pressure), with the checked
form of physics.md §1.3/§1.3b, γ = ρ0 and the eigenstress jump of the inclusion
ΔS = (ζ−1)s0 + (α_m−α^f) p I (ζ = ρ0 when the in-situ stress s0 follows the damage,
ζ = 1 otherwise)::

    D_T J = P_γ C e·e + (1+a)/(1+aγ) ΔS_m tr e + (1+b)/(1+bγ) ΔS_dev·e
            − ΔS_m²/(2μ(1+aγ)) − b|ΔS_dev|²/(4μ(1+bγ)),

which is :func:`topology.derivative.topological_derivative_prestress` with ``s0 = ΔS`` and
``ζ = 2``; for s0 = 0 it reduces exactly to seed eq. (39) with ρ = 1. Then
``D_T F = D_T J + κ_δ`` outside ω (seed eqs. 37–38).

Nucleation (Algorithm 1, lines 3–15)
------------------------------------
With the nucleation area ``A_n = f·π d²/4`` (d the inclusion diameter, default δ; f the
nucleation fraction, default 1):

1. ω* = {cells ∉ ω : D_T F < 0}; if |ω*| < A_n the step is done;
2. (optional) refine the mesh around the cells about to be nucleated (:mod:`topology.refine`);
3. β ∈ [0, 1] by bisection so that ω^β = {x ∈ ω* : D_T F ≤ (1−β) min D_T F} has the largest
   area ≤ A_n (if a single cell is already larger, ω^β is that cell);
4. ω ← ω ∪ ω^β (irreversible), write ρ, α, k, re-solve the mechanics at *frozen pressure*
   and go back to 1.

The frozen-pressure re-solve goes through the component interface only: the mechanics
state from the start of the step is restored with ``set_state``, the new ρ/α and the
pressure of the end of the step are set, and the same interval is stepped again. The flow's
``reference_mean_total_stress`` is then set to the new mechanics ``mean_total_stress`` (see
the docstring of :mod:`components.flow.solver`).

Critical pressure
-----------------
Along a step the state is interpolated affinely, e(s) = e_n + s(e_{n+1} − e_n) (and p,
and the well pressure p̄), s ∈ [0, 1]. D_T J is a quadratic form of (e, p), so D_T F(s) is
exactly quadratic in s (physics.md §1.3); :func:`topology.derivative.quadratic_in_load`
gives each cell's onset s, and the first nucleation is at the smallest s where the cells
already negative reach the area A_n. The critical (well) pressure p̄(s*) and time are
therefore located inside the step, not at step resolution. For a linear quasi-static
problem under a pressure scale the interpolation is exact.

κ ↔ G_c
-------
``κ_δ = c G_c/δ`` with the constant :data:`CALIBRATION_C`, calibrated once against
Griffith's p_c = √(E′G_c/(πa)) (see ``docs/topology.md``).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from components.interface import mean_stress_names
from components.threads import single_blas_thread

from .derivative import (
    fit_quadratic,
    kappa_from_fracture_energy,
    topological_derivative_prestress,
)

__all__ = [
    "CALIBRATION_C",
    "ControllerState",
    "NucleationEvent",
    "NucleationForecast",
    "RefinementSettings",
    "TopologyController",
    "TopologySettings",
    "critical_load_factor",
    "fault_mask",
    "select_beta",
    "topological_derivative_cells",
]

#: Calibrated constant c of κ_δ = c·G_c/δ [-]. Obtained once with the quasi-static
#: pressurised-crack test (tests/topology/test_griffith.py::test_calibration_constant):
#: crack half-length a = 16δ, domain 80a × 80a, tip element size δ/4, ρ0 = 1e-5,
#: E = 10 GPa, ν = 1/3, α = α^f = 1. The sharp-crack asymptotics of physics.md §1.5(b)
#: give 0.54 for the area criterion |ω*| = πδ²/4 used here and 2/π = 0.64 for a single point
#: at r = δ/2; see docs/topology.md.
CALIBRATION_C: float = 0.59

Array = NDArray[np.float64]


# ---------------------------------------------------------------------------------------------
# settings, events, state
# ---------------------------------------------------------------------------------------------
#: the choices of :attr:`RefinementSettings.direction`
TRACK_DIRECTIONS: tuple[str, ...] = ("damage", "candidates")


@dataclass(frozen=True, kw_only=True)
class RefinementSettings:
    """Crack-tip refinement (Algorithm 1, line 6).

    When a cell coarser than ``size`` lies within ``trigger`` of a cell about to be
    nucleated, every cell within ``radius`` of those cells and of a track of length ``ahead``
    ahead of each tip is refined (conforming red-green-blue) until its longest edge is
    ≤ ``size`` (:func:`topology.refine.refine_around`). The track refines ahead of the tip, so
    the mesh is rebuilt only every ~10 nucleations. ``candidates`` also refines around the
    candidate cells D_T F < 0 near those cells (docs/rebuild-cost.md, last section).
    """

    #: refine at all; False on fixed meshes (FMUs): use a pre-refined band instead
    enabled: bool = True
    #: target longest edge near the tip [m]; None: δ/4 (the calibration's resolution)
    size: float | None = None
    #: refinement radius around the cells about to be nucleated and the track ahead of them [m];
    #: None: 2.5d
    radius: float | None = None
    #: length of the straight track refined ahead of each tip, along the growth direction [m];
    #: None: 10d
    ahead: float | None = None
    #: refine only if a coarse cell lies this close to them [m]; None: 1.5d
    trigger: float | None = None
    #: never refine beyond this many cells [-]
    max_cells: int = 2_000_000
    #: where the track ahead of a tip points: ``"damage"``, from the damaged cells behind the tip
    #: to the tip; ``"candidates"``, from the tip to the candidate cells ω* = {D_T F < 0} ahead of
    #: it (where the topological derivative says the crack goes; the damage behind when there are
    #: none)
    direction: str = "damage"
    #: also refine around the candidate cells ω* within this distance of the cells about to be
    #: nucleated [m]; None: not
    candidates: float | None = None

    def __post_init__(self) -> None:
        for k in ("size", "radius", "trigger", "ahead", "candidates"):
            v = getattr(self, k)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"topology.refinement.{k} = {v!r}: must be finite and > 0")
        if self.max_cells < 1:
            raise ValueError(f"topology.refinement.max_cells = {self.max_cells!r}: must be >= 1")
        if self.direction not in TRACK_DIRECTIONS:
            raise ValueError(f"topology.refinement.direction = {self.direction!r}: must be one of "
                             f"{', '.join(map(repr, TRACK_DIRECTIONS))}")


#: allowed values of :attr:`TopologySettings.on_unsettled`
ON_UNSETTLED = ("continue", "stop")


@dataclass(frozen=True, kw_only=True)
class TopologySettings:
    """Damage model and nucleation settings (SI units)."""

    #: Griffith fracture energy G_c [J/m^2]
    fracture_energy: float
    #: width δ of the damaged band (pre-existing fault width) [m]
    delta: float
    #: stiffness contrast γ = ρ0 of damaged cells [-]
    rho0: float = 1e-5
    #: Biot coefficient α^f of damaged cells [-]
    alpha_f: float = 1.0
    #: permeability contrast k_f/k_r of damaged cells [-] (used when ``permeability_f`` is None)
    permeability_contrast: float = 1e3
    #: permeability k_f of damaged cells [m^2]; overrides the contrast
    permeability_f: float | None = None
    #: inclusion diameter d [m]; nucleation area A_n = fraction·πd²/4; None: δ
    inclusion_diameter: float | None = None
    #: target |ω^β| as a fraction of πd²/4 [-]
    nucleation_fraction: float = 1.0
    #: constant c of κ_δ = c·G_c/δ [-]
    calibration: float = CALIBRATION_C
    #: the mechanics scales the in-situ stress of a damaged cell by ρ (ζ = ρ, physics.md §1.3b)
    prestress_follows_damage: bool = False
    #: include the in-situ stress shed by the inclusion in D_T (ζ = ρ0 in physics.md §1.3b).
    #: False (default) is seed eq. (39): the inclusion keeps σ0 and the in-situ stress acts on
    #: D_T through the strain only; True adds −s0²/(2μ)-type terms that are the same at every
    #: intact point and nucleate damage everywhere once |s0| ≳ √(2μκ_δ)
    insitu_in_derivative: bool = False
    #: one inclusion per connected part of ω* that alone reaches A_n (each tip, each branch)
    per_front: bool = True
    #: unilateral gate: no nucleation where the strain is volumetrically compressive (tr e ≤ 0),
    #: i.e. ahead of a closed crack; off in the seed's model
    unilateral: bool = False
    #: safety cap on nucleations per coupling step [-]
    max_inner_iterations: int = 400
    #: what a step that ends at the cap with |ω*| ≥ A_n left (growth not settled) does:
    #: ``"continue"`` the run, or ``"stop"`` it after that step (:attr:`TopologyController.stop_reason`)
    on_unsettled: str = "continue"
    refinement: RefinementSettings = field(default_factory=lambda: RefinementSettings(enabled=False))

    def __post_init__(self) -> None:
        def pos(name: str, v: float | None, *, allow_none: bool = False) -> None:
            if v is None and allow_none:
                return
            if v is None or not (math.isfinite(v) and v > 0):
                raise ValueError(f"topology.{name} = {v!r}: must be finite and > 0")

        pos("fracture_energy", self.fracture_energy)
        pos("delta", self.delta)
        pos("rho0", self.rho0)
        if self.rho0 >= 1:
            raise ValueError(f"topology.rho0 = {self.rho0!r}: must be < 1")
        if not (math.isfinite(self.alpha_f) and 0 <= self.alpha_f <= 1):
            raise ValueError(f"topology.alpha_f = {self.alpha_f!r}: must be in [0, 1]")
        pos("permeability_contrast", self.permeability_contrast)
        pos("permeability_f", self.permeability_f, allow_none=True)
        pos("inclusion_diameter", self.inclusion_diameter, allow_none=True)
        pos("nucleation_fraction", self.nucleation_fraction)
        pos("calibration", self.calibration)
        if self.max_inner_iterations < 1:
            raise ValueError(f"topology.max_inner_iterations = {self.max_inner_iterations!r}: must be >= 1")
        if self.on_unsettled not in ON_UNSETTLED:
            raise ValueError(f"topology.on_unsettled = {self.on_unsettled!r}: allowed {ON_UNSETTLED}")

    @property
    def diameter(self) -> float:
        """Inclusion diameter d [m]."""
        return float(self.inclusion_diameter or self.delta)

    @property
    def nucleation_area(self) -> float:
        """A_n = fraction·πd²/4 [m^2]."""
        return self.nucleation_fraction * math.pi * self.diameter**2 / 4.0

    @property
    def kappa(self) -> float:
        """κ_δ = c·G_c/δ [J/m^3]."""
        return float(kappa_from_fracture_energy(self.fracture_energy, self.delta, c=self.calibration))


@dataclass(frozen=True)
class NucleationEvent:
    """One nucleation ω ← ω ∪ ω^β."""

    #: time at which it happened (end of the coupling step) [s]
    time: float
    #: well pressure p̄(t) [Pa]
    pressure: float
    #: cell indices on the mesh of that moment (see ``centroids`` after a refinement)
    cells: NDArray[np.int64]
    #: centroids of those cells, (k, 2) [m]
    centroids: Array
    #: |ω^β| [m^2]
    area: float
    #: the β that was selected [-]
    beta: float
    #: min D_T F before the nucleation [J/m^3]
    min_td: float
    #: inner iteration within the step (1-based)
    iteration: int
    #: number of mesh cells when it happened
    n_cells: int

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly summary."""
        return {"time_s": self.time, "pressure_Pa": self.pressure, "n_cells_nucleated": int(self.cells.size),
                "area_m2": self.area, "beta": self.beta, "min_td_J_m3": self.min_td,
                "iteration": self.iteration, "mesh_cells": self.n_cells,
                "centroid_m": [float(x) for x in self.centroids.mean(axis=0)]}


@dataclass(frozen=True)
class ControllerState:
    """A deep-copied snapshot of everything the controller evolves.

    ``mesh`` is ``None`` until a refinement changed the mesh; then it holds the current
    mesh (``points``, ``cells``) so that a resumed run can rebuild on it.
    """

    damage: NDArray[np.bool_]
    initial_damage: NDArray[np.bool_]
    events: tuple[NucleationEvent, ...]
    critical_pressure: float | None
    critical_pressure_step: float | None
    nucleation_time: float | None
    previous: Mapping[str, Any]
    mechanics_state: Any
    mesh_history: tuple[tuple[float, int, float], ...]
    mesh: Mapping[str, Any] | None = None
    #: the fixed crack normal of each damaged cell (NaN: none yet), for the gap contact law
    crack_normals: NDArray[np.float64] | None = None
    #: times of the steps whose inner loop reached ``max_inner_iterations`` with |ω*| ≥ A_n left
    capped_times: tuple[float, ...] = ()

    def copy(self) -> ControllerState:
        """Independent deep copy."""
        ms = self.mechanics_state
        return ControllerState(
            damage=self.damage.copy(),
            initial_damage=self.initial_damage.copy(),
            events=tuple(self.events),
            critical_pressure=self.critical_pressure,
            critical_pressure_step=self.critical_pressure_step,
            nucleation_time=self.nucleation_time,
            previous={k: (np.array(v, copy=True) if isinstance(v, np.ndarray) else v)
                      for k, v in self.previous.items()},
            mechanics_state=ms.copy() if hasattr(ms, "copy") else ms,
            mesh_history=tuple(self.mesh_history),
            mesh=None if self.mesh is None else _copy_mesh_dict(self.mesh),
            crack_normals=None if self.crack_normals is None else self.crack_normals.copy(),
            capped_times=tuple(self.capped_times),
        )


def _copy_mesh_dict(m: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in m.items():
        if isinstance(v, np.ndarray):
            out[k] = v.copy()
        elif isinstance(v, Mapping):
            out[k] = {kk: np.array(vv, copy=True) for kk, vv in v.items()}
        else:
            out[k] = v
    return out


# ---------------------------------------------------------------------------------------------
# pure helpers
# ---------------------------------------------------------------------------------------------
def topological_derivative_cells(
    strain: ArrayLike,
    pressure: ArrayLike,
    *,
    lam: ArrayLike,
    mu: ArrayLike,
    alpha: ArrayLike,
    alpha_f: ArrayLike,
    rho0: ArrayLike,
    insitu_stress: ArrayLike | None = None,
    prestress_follows_damage: bool = False,
) -> Array:
    """D_T J per cell for nucleating a damaged inclusion (ρ0, α^f) in intact rock.

    Parameters
    ----------
    strain : array_like, shape (n, 3)
        Cell-mean strain (e_xx, e_yy, e_xy), tensor shear [-].
    pressure : array_like, shape (n,)
        Cell-mean pore pressure [Pa].
    lam, mu, alpha : array_like
        Intact Lamé parameters [Pa] and Biot coefficient α_m [-].
    alpha_f, rho0 : array_like
        Biot coefficient and stiffness factor of the inclusion [-].
    insitu_stress : array_like, shape (n, 3+) or (3+,), optional
        In-situ stress s0 (σxx, σyy, σxy[, σzz]) of the intact rock [Pa], tension positive.
    prestress_follows_damage : bool
        ζ = ρ0 in the inclusion (it sheds the in-situ stress); otherwise ζ = 1.

    Returns
    -------
    ndarray, shape (n,)
        D_T J [J/m^3].

    Examples
    --------
    Row 3 of the table of physics.md §1.3 (γ = 1e-3, γ_α = 1.25, α = 0.8, p = 1e-3):

    >>> d = topological_derivative_cells([[1e-3, -4e-4, 3e-4]], [1e-3], lam=0.4, mu=0.4,
    ...                                  alpha=0.8, alpha_f=1.0, rho0=1e-3)
    >>> print(f"{d[0]:.5e}")
    -2.22772e-06
    """
    e = np.asarray(strain, dtype=float)
    p = np.asarray(pressure, dtype=float)
    n = e.shape[0]
    ds = np.zeros((n, 3))
    jump = (np.asarray(alpha, dtype=float) - np.asarray(alpha_f, dtype=float)) * p
    ds[:, 0] = jump
    ds[:, 1] = jump
    if insitu_stress is not None and prestress_follows_damage:
        s0 = np.asarray(insitu_stress, dtype=float)
        s0 = np.broadcast_to(s0, (n, s0.shape[-1]))[:, :3]
        ds += (np.broadcast_to(np.asarray(rho0, dtype=float), (n,)) - 1.0)[:, None] * s0
    # (ζ−1)s0 with ζ = 2 and s0 = ΔS is the general eigenstress jump ΔS
    return topological_derivative_prestress(e, lam=lam, mu=mu, gamma=rho0, s0=ds, zeta=2.0)


def _area_of(mask: NDArray[np.bool_], areas: Array) -> float:
    return float(areas[mask].sum())


def select_beta(td: Array, areas: Array, target: float, *, tol: float = 1e-12,
                max_iter: int = 200) -> tuple[float, NDArray[np.bool_]]:
    """β by bisection: the largest β with |ω^β| ≤ ``target`` (seed eq. 44).

    ω^β = {x : td(x) ≤ (1−β) min td} among the cells with td < 0 (``td = inf`` excludes a
    cell). |ω^β| grows with β, from the cell(s) at the minimum (β = 0) to all of ω* (β = 1).
    If even the minimum cell is larger than ``target``, β = 0 and that cell is returned.

    Returns
    -------
    beta : float
    mask : ndarray of bool
        ω^β.

    Examples
    --------
    >>> td = np.array([-4.0, -3.0, -2.0, -1.0, 5.0])
    >>> beta, m = select_beta(td, np.ones(5), 2.5)
    >>> m.tolist(), bool(0.25 <= beta < 0.5)
    ([True, True, False, False, False], True)
    """
    td = np.asarray(td, dtype=float)
    star = td < 0
    if not star.any():
        return 0.0, star
    dmin = float(td[star].min())

    def mask(beta: float) -> NDArray[np.bool_]:
        return star & (td <= (1.0 - beta) * dmin)

    if _area_of(mask(1.0), areas) <= target:
        return 1.0, mask(1.0)
    lo, hi = 0.0, 1.0
    if _area_of(mask(0.0), areas) > target:
        return 0.0, mask(0.0)
    for _ in range(max_iter):
        mid = 0.5 * (lo + hi)
        if _area_of(mask(mid), areas) <= target:
            lo = mid
        else:
            hi = mid
        if hi - lo < tol:
            break
    return lo, mask(lo)


def critical_load_factor(coefficients: tuple[Array, Array, Array], kappa: float | Array, areas: Array,
                         target: float, *, exclude: NDArray[np.bool_] | None = None,
                         gate: tuple[Array, Array] | Callable[[float], NDArray[np.bool_]] | None = None,
                         grid: int = 64, tol: float = 1e-12) -> float | None:
    """Smallest s in [0, 1] after which |{D_T J(s) + κ < 0}| ≥ ``target`` holds up to s = 1.

    ``D_T J(s) = A + Bs + Cs²`` per cell (exact along an affine path between two states).
    The area of the negative set is evaluated on a grid of s and the *last* entry into
    |ω*| ≥ target before s = 1 is refined by bisection, so per-cell non-monotone behaviour
    (a set that is critical at s = 0, stops being so and becomes critical again) is
    handled. Returns None if |ω*(1)| < target. ``gate = (g0, g1)`` admits a cell only where
    g0 + s·g1 > 0 (the unilateral condition tr e(s) > 0); a callable ``gate(s)`` returns the
    admitted cells (all cells) at s, for gates that are not affine in s (the contact gate).

    Examples
    --------
    Two unit cells with D_T J(s) = −4s² and −s², κ = 1, target 1.5: the second cell
    turns negative at s = 1, the first at s = 0.5; both are needed.

    >>> critical_load_factor((np.zeros(2), np.zeros(2), np.array([-4.0, -1.0])), 1.0,
    ...                      np.ones(2), 1.5) is None
    True
    >>> round(critical_load_factor((np.zeros(2), np.zeros(2), np.array([-4.0, -1.2])), 1.0,
    ...                            np.ones(2), 1.5), 6)
    0.912871
    """
    a, b, c = (np.asarray(x, dtype=float) for x in coefficients)
    ok = np.ones(a.shape, dtype=bool) if exclude is None else ~np.asarray(exclude, dtype=bool)
    k = np.broadcast_to(np.asarray(kappa, dtype=float), ok.shape)
    a, b, c, w = a[ok] + k[ok], b[ok], c[ok], np.asarray(areas)[ok]
    if callable(gate):
        def admitted(s: float) -> NDArray[np.bool_]:
            return np.asarray(gate(s), dtype=bool)[ok]
    else:
        g0, g1 = (np.zeros_like(a) + 1.0, np.zeros_like(a)) if gate is None else (gate[0][ok], gate[1][ok])

        def admitted(s: float) -> NDArray[np.bool_]:
            return g0 + s * g1 > 0

    def area(s: float) -> float:
        return float(w[((a + s * (b + s * c)) < 0) & admitted(s)].sum())

    if area(1.0) < target:
        return None
    ss = np.linspace(0.0, 1.0, grid + 1)
    vals = np.array([area(x) for x in ss])
    below = np.flatnonzero(vals < target)
    if below.size == 0:
        return 0.0
    lo, hi = float(ss[below[-1]]), float(ss[below[-1] + 1])
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if area(mid) >= target:
            hi = mid
        else:
            lo = mid
    return hi


def _components(mesh: Any, mask: NDArray[np.bool_]) -> tuple[int, NDArray[np.int64]]:
    """Connected parts (cells sharing an edge) of the cells in ``mask``; label −1 outside."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    f2t = mesh.f2t
    inner = (f2t[1] >= 0)
    a, b = f2t[0, inner], f2t[1, inner]
    keep = mask[a] & mask[b]
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return 0, -np.ones(mask.size, dtype=np.int64)
    local = -np.ones(mask.size, dtype=np.int64)
    local[idx] = np.arange(idx.size)
    g = coo_matrix((np.ones(int(keep.sum())), (local[a[keep]], local[b[keep]])), shape=(idx.size, idx.size))
    n, lab = connected_components(g, directed=False)
    label = -np.ones(mask.size, dtype=np.int64)
    label[idx] = lab
    return int(n), label


def fault_mask(centroids: ArrayLike, *, center: Sequence[float], length: float, width: float,
               angle_deg: float = 0.0, shape: str = "stadium") -> NDArray[np.bool_]:
    """Cells of a straight fault of ``length`` and ``width`` δ (centroid test).

    ``shape = "stadium"``: within δ/2 of the segment (rounded tips, the smooth notch the
    calibration uses); ``"rectangle"``: |along| ≤ length/2 and |across| ≤ δ/2.

    Examples
    --------
    >>> c = np.array([[0.0, 0.0], [0.55, 0.0], [0.0, 0.2]])
    >>> fault_mask(c, center=(0, 0), length=1.0, width=0.2).tolist()
    [True, True, False]
    """
    c = np.asarray(centroids, dtype=float)
    th = math.radians(angle_deg)
    dx, dy = c[:, 0] - center[0], c[:, 1] - center[1]
    along = math.cos(th) * dx + math.sin(th) * dy
    across = -math.sin(th) * dx + math.cos(th) * dy
    half = 0.5 * length
    if shape == "rectangle":
        return (np.abs(along) <= half) & (np.abs(across) <= 0.5 * width)
    if shape != "stadium":
        raise ValueError(f"fault shape {shape!r}: allowed 'stadium', 'rectangle'")
    t = np.clip(along, -half, half)
    return np.hypot(along - t, across) <= 0.5 * width


def principal_direction(points: ArrayLike, weights: ArrayLike | None = None) -> float:
    """Angle [deg, in (−90, 90]] of the principal axis of a point cloud (area-weighted PCA).

    Examples
    --------
    >>> round(principal_direction([[0, 0], [1, 1], [2, 2]]), 6)
    45.0
    """
    x = np.asarray(points, dtype=float)
    w = np.ones(len(x)) if weights is None else np.asarray(weights, dtype=float)
    m = (w[:, None] * x).sum(axis=0) / w.sum()
    d = x - m
    cov = (w[:, None, None] * d[:, :, None] * d[:, None, :]).sum(axis=0)
    vals, vecs = np.linalg.eigh(cov)
    v = vecs[:, np.argmax(vals)]
    ang = math.degrees(math.atan2(v[1], v[0]))
    if ang <= -90:
        ang += 180
    if ang > 90:
        ang -= 180
    return ang


# ---------------------------------------------------------------------------------------------
# the controller
# ---------------------------------------------------------------------------------------------
class TopologyController:
    """Damage evolution between coupling steps (seed Algorithm 1).

    Parameters
    ----------
    sim
        A coupled :class:`coupler.api.Simulation` or a
        :class:`topology.quasistatic.QuasiStaticSimulation`: anything with ``mechanics``
        (and optionally ``flow``) components, ``domain``, ``material``, ``schedule``,
        ``time`` and ``set_cell_inputs``.
    settings
        The damage model.
    initial_damage
        Per-cell mask of the pre-existing fault ω_0 (None: no damage).
    insitu_stress
        In-situ stress (σxx, σyy, σxy, σzz) as given to the mechanics, one tuple or per cell;
        only used when ``settings.prestress_follows_damage``.

    After construction and after every :meth:`after_step`, :attr:`simulation` is the
    simulation to step next. It is a *new* object when the fault was applied at the start
    or when the mesh was refined; the runner must then continue with it.

    Examples
    --------
    See ``tests/topology/test_controller.py``.
    """

    def __init__(self, sim: Any, settings: TopologySettings, *,
                 initial_damage: NDArray[np.bool_] | None = None,
                 insitu_stress: ArrayLike | None = None,
                 log: Callable[[str], None] | None = None, contact: Any = None) -> None:
        self.settings = settings
        #: :class:`topology.contact.ContactRule` writing ζ per cell, or None (ζ left to the mechanics)
        self.contact = contact
        self.simulation = sim
        self.log = log
        n = sim.domain.n_cells
        dmg = np.zeros(n, dtype=bool) if initial_damage is None else np.asarray(initial_damage, bool).copy()
        if dmg.shape != (n,):
            raise ValueError(f"initial_damage: expected {n} cells, got {dmg.shape}")
        self._damage = dmg
        self._initial = dmg.copy()
        #: fixed crack normal per cell, set when a cell is first damaged (NaN: not yet; the gap
        #: contact law's, :meth:`topology.contact.ContactRule.crack_normals`)
        self.crack_normals = np.full((n, 2), np.nan)
        self._insitu = None if insitu_stress is None else np.broadcast_to(
            np.asarray(insitu_stress, dtype=float), (n, np.shape(insitu_stress)[-1])).copy()
        self.events: list[NucleationEvent] = []
        #: times of the steps that ended at the cap of nucleations with |ω*| ≥ A_n left (the
        #: inner loop of Algorithm 1 did not settle: unstable growth at frozen pressure)
        self.capped_times: list[float] = []
        #: why the run should stop after the last :meth:`after_step` (``on_unsettled = "stop"``), or None
        self.stop_reason: str | None = None
        self.critical_pressure: float | None = None
        self.critical_pressure_step: float | None = None
        self.nucleation_time: float | None = None
        self.mesh_history: list[tuple[float, int, float]] = [(float(sim.time), n, self.damaged_length)]
        self._mesh_changed = False
        self.refinements = 0
        self._apply_initial_damage()
        self._snapshot()

    # -- public properties ---------------------------------------------------------------
    @property
    def damage(self) -> Array:
        """Per-cell damage on the current mesh: 1.0 damaged, 0.0 intact."""
        return self._damage.astype(float)

    @property
    def damaged_area(self) -> float:
        """|ω| including the initial fault [m^2]."""
        return float(self.simulation.domain.areas[self._damage].sum())

    @property
    def nucleated_area(self) -> float:
        """|ω \\ ω_0| [m^2]."""
        return float(self.simulation.domain.areas[self._damage & ~self._initial].sum())

    @property
    def damaged_length(self) -> float:
        """|ω|/δ: the length of band the damage represents [m]."""
        return float(self.simulation.domain.areas[self._damage].sum()) / self.settings.delta

    @property
    def initial_damage(self) -> NDArray[np.bool_]:
        return self._initial.copy()

    @property
    def kappa(self) -> float:
        """κ_δ [J/m^3]."""
        return self.settings.kappa

    def cell_inputs(self, damage: NDArray[np.bool_] | None = None, sim: Any | None = None) -> dict[str, Array]:
        """ρ, α and k per cell for a damage mask (default: the current one); with a contact rule
        ρ and the prestress factor ζ follow its open set (:mod:`topology.contact`)."""
        s = self.settings
        sim = sim or self.simulation
        d = self._damage if damage is None else damage
        mat = sim.material
        k_f = s.permeability_f if s.permeability_f is not None else s.permeability_contrast * mat.permeability
        out = {
            "stiffness_factor": np.where(d, s.rho0, 1.0),
            "biot_alpha": np.where(d, s.alpha_f, mat.alpha),
            "permeability": np.where(d, k_f, mat.permeability),
        }
        if self.contact is not None:
            out.update(self.contact.cell_inputs(self, self.contact.open_set(d, sim), sim=sim, damage=d))
        return out

    # -- topological derivative -------------------------------------------------------------
    def _cell_pressure(self, p_nodal: Array) -> Array:
        return np.asarray(p_nodal)[self.simulation.domain.mesh.t].mean(axis=0)

    def _td(self, strain: Array, p_cell: Array) -> Array:
        s, mat = self.settings, self.simulation.material
        return topological_derivative_cells(
            strain, p_cell, lam=mat.lam, mu=mat.mu, alpha=mat.alpha, alpha_f=s.alpha_f, rho0=s.rho0,
            insitu_stress=self._insitu, prestress_follows_damage=self._inclusion_sheds_insitu())

    def _inclusion_sheds_insitu(self) -> bool:
        """ζ = ρ0 in D_T: the settings' choice, or the contact rule's (its inclusions are open cracks)."""
        s = self.settings
        if self.contact is not None:
            return bool(self.contact.inclusion_sheds_insitu)
        return s.prestress_follows_damage and s.insitu_in_derivative

    def topological_derivative(self) -> Array:
        """D_T F = D_T J + κ_δ per cell at the current state; +inf inside ω."""
        mech = self.simulation.mechanics
        e = mech.get("strain")
        p = self._cell_pressure(mech.get("pressure"))
        d = self._td(e, p) + self.kappa
        d[self._damage] = np.inf
        if self.settings.unilateral:
            d[e[:, 0] + e[:, 1] <= 0.0] = np.inf
        if self.contact is not None:
            d[self.contact.stays_closed(self, e, p)] = np.inf  # a closed crack releases nothing
        return d

    # -- the step hook ------------------------------------------------------------------------
    def after_step(self, sim: Any | None = None, report: Any = None) -> list[NucleationEvent]:
        """Run Algorithm 1 lines 3–15 at the state just reached; return the new events.

        ``sim`` must be :attr:`simulation` (the argument exists for the runner's callback
        signature). Afterwards continue with :attr:`simulation`, which changes when the
        mesh was refined. Runs with one BLAS thread (:mod:`components.threads`).
        """
        with single_blas_thread():
            return self._after_step(sim)

    def _after_step(self, sim: Any | None) -> list[NucleationEvent]:
        if sim is not None and sim is not self.simulation:
            raise ValueError("after_step: the simulation is not controller.simulation "
                             "(after a refinement, continue with controller.simulation)")
        self._mesh_changed = False
        self.stop_reason = None
        self._frozen_pressure = self.simulation.mechanics.get("pressure")
        if self.contact is not None:
            self.contact.update(self)  # open set at the end-of-step pressure before D_T
        s = self.settings
        td = self.topological_derivative()
        if s.refinement.enabled and _area_of(td < 0, self._areas()) >= s.nucleation_area:
            td, _ = self._refine_ahead(td)  # line 6 before the first nucleation of the step
        if self.critical_pressure is None and _area_of(td < 0, self._areas()) >= s.nucleation_area:
            self._locate_critical()
        new: list[NucleationEvent] = []
        changed = False
        for it in range(1, s.max_inner_iterations + 1):
            if it > 1:
                td = self.topological_derivative()
            star = td < 0
            if _area_of(star, self._areas()) < s.nucleation_area:
                break
            if s.refinement.enabled and it > 1:
                td, star = self._refine_ahead(td)
                if _area_of(star, self._areas()) < s.nucleation_area:
                    break
            beta, omega = self._select(td, star)
            new.append(self._nucleate(omega, beta, float(td[star].min()), it))
            changed = True
        else:
            if _area_of(self.topological_derivative() < 0, self._areas()) >= s.nucleation_area:
                # a controller pickled before this record has none yet
                self.capped_times = [*getattr(self, "capped_times", []), float(self.simulation.time)]
                if s.on_unsettled == "stop":
                    self.stop_reason = (f"growth not settled at t = {self.simulation.time:g} s: "
                                        f"{s.max_inner_iterations} nucleations with |ω*| ≥ A_n left "
                                        "(topology.on_unsettled = 'stop')")
                warnings.warn(f"topology: {s.max_inner_iterations} nucleations in one step at t = "
                              f"{self.simulation.time!r} s; continuing with |ω*| ≥ A_n", RuntimeWarning,
                              stacklevel=2)
        if changed and self.critical_pressure is None:  # located at step resolution only
            self.critical_pressure = self.critical_pressure_step = self._well_pressure(self.simulation.time)
            self.nucleation_time = float(self.simulation.time)
        if changed:
            self._update_flow_reference()
        self.mesh_history.append((float(self.simulation.time), self.simulation.domain.n_cells,
                                  self.damaged_length))
        self._snapshot()
        return new

    # -- internals ------------------------------------------------------------------------------
    def _areas(self) -> Array:
        """Cell areas of the current mesh, computed once per mesh (read many times per step)."""
        dom = self.simulation.domain
        cached = getattr(self, "_areas_cache", None)
        if cached is None or cached[0] is not dom:
            cached = (dom, dom.areas)
            self._areas_cache = cached
        return cached[1]

    def _log(self, msg: str) -> None:
        if self.log is not None:
            self.log(msg)

    def _well_pressure(self, t: float) -> float:
        sched = getattr(self.simulation, "schedule", None)
        return float(sched(t)) if sched is not None else float("nan")

    def _snapshot(self) -> None:
        """Remember the state at the end of the step: start of the next one."""
        mech = self.simulation.mechanics
        t = float(self.simulation.time)
        p = mech.get("pressure")
        self._prev = {"time": t, "strain": mech.get("strain"), "pressure": self._cell_pressure(p),
                      "pressure_nodal": p, "well_pressure": self._well_pressure(t), "on_mesh": True}
        self._mech_state = mech.get_state()

    def _apply_initial_damage(self) -> None:
        if not self._damage.any():
            return
        from .refine import rebuild_simulation

        sim = self.simulation
        want = self.cell_inputs()
        if all(np.allclose(c.get(k), v) for c in (getattr(sim, "flow", None), sim.mechanics) if c is not None
               for k, v in want.items() if k in c.variables):
            return  # the builder already set the fault before initialising (coupler.build)
        try:
            self.simulation = rebuild_simulation(
                sim, domain=sim.domain, material=sim.material, parent=np.arange(sim.domain.n_cells),
                cell_inputs=self.cell_inputs(), pressure=sim.mechanics.get("pressure"), time=sim.time)
        except NotImplementedError:
            # fixed components (FMUs): set the inputs and re-solve at the start time is not possible
            # through the interface; the runner must set controller.cell_inputs() before setup
            sim.set_cell_inputs(**self.cell_inputs())

    def _locate_critical(self) -> None:
        """First nucleation inside the step from the quadratic dependence on the load."""
        prev = self._prev
        mech = self.simulation.mechanics
        e1, p1 = mech.get("strain"), self._cell_pressure(mech.get("pressure"))
        if not prev.get("on_mesh", True):
            self._prev_on_current_mesh()
        e0, p0 = prev["strain"], prev["pressure"]
        if e0.shape != e1.shape:
            return
        vals = [self._td(e0 + s * (e1 - e0), p0 + s * (p1 - p0)) for s in (0.0, 1.0, 2.0)]
        gate = None
        if self.settings.unilateral:
            tr0, tr1 = e0[:, 0] + e0[:, 1], e1[:, 0] + e1[:, 1]
            gate = (tr0, tr1 - tr0)
        if self.contact is not None:  # the same gates as topological_derivative(), at e(s), p(s)
            gate = self._contact_gate(e0, e1, p0, p1, unilateral=self.settings.unilateral)
        s_star = critical_load_factor(fit_quadratic([0.0, 1.0, 2.0], vals), self.kappa,
                                      self.simulation.domain.areas, self.settings.nucleation_area,
                                      exclude=self._damage, gate=gate)
        if s_star is None:
            return
        t0, t1 = prev["time"], float(self.simulation.time)
        w0, w1 = prev["well_pressure"], self._well_pressure(t1)
        self.nucleation_time = t0 + s_star * (t1 - t0)
        self.critical_pressure = w0 + s_star * (w1 - w0)
        self.critical_pressure_step = w1
        self._log(f"topology: first nucleation at s = {s_star:.4f} of the step: p_c = "
                  f"{self.critical_pressure:.6g} Pa, t = {self.nucleation_time:.6g} s")

    def _contact_gate(self, e0: Array, e1: Array, p0: Array, p1: Array, *,
                      unilateral: bool) -> Callable[[float], NDArray[np.bool_]]:
        """Cells admitted at load factor s: a new crack there would be open (and tr e > 0)."""
        def gate(s: float) -> NDArray[np.bool_]:
            e = e0 + s * (e1 - e0)
            ok = ~self.contact.stays_closed(self, e, p0 + s * (p1 - p0))
            return ok & (e[:, 0] + e[:, 1] > 0.0) if unilateral else ok
        return gate

    def _prev_on_current_mesh(self) -> None:
        """Start-of-step strain on a refined mesh: re-solve at the start-of-step pressure."""
        mech = self.simulation.mechanics
        prev = self._prev
        saved = mech.get_state()
        t1 = float(self.simulation.time)
        mech.set_state(_state_at(saved, prev["time"]))
        mech.set("pressure", prev["pressure_nodal"])
        mech.do_step(prev["time"], t1 - prev["time"])
        prev["strain"] = mech.get("strain")
        prev["pressure"] = self._cell_pressure(prev["pressure_nodal"])
        prev["on_mesh"] = True
        mech.set_state(saved)

    def _resolve_mechanics(self) -> None:
        """Re-solve the mechanics at frozen pressure with the current ρ, α (interface only)."""
        mech = self.simulation.mechanics
        st = self._mech_state
        t1 = float(self.simulation.time)
        inputs = self.cell_inputs()  # before the restore: a contact rule reads the current open set
        mech.set_state(st)
        for k, v in inputs.items():
            if k in mech.variables:
                mech.set(k, v)
        mech.set("pressure", self._frozen_pressure)
        t0 = float(st.time) if hasattr(st, "time") else self._prev["time"]
        # the undrained split's α²M term is an iteration device, not part of the drained solve
        und = None
        if "undrained_stabilisation" in mech.variables:
            und = mech.get("undrained_stabilisation")
            if np.any(und > 0):
                mech.set("undrained_stabilisation", 0.0)
            else:
                und = None
        mech.do_step(t0, t1 - t0)
        if und is not None:
            mech.set("undrained_stabilisation", und)

    def _update_flow_reference(self) -> None:
        flow = getattr(self.simulation, "flow", None)
        if flow is None:
            return
        name, ref = mean_stress_names(flow)  # cell means, or vertex values for a P2 exchange
        sig = self.simulation.mechanics.get(name)
        flow.set(ref, sig)
        flow.set(name, sig)

    def _nucleate(self, omega: NDArray[np.bool_], beta: float, min_td: float, it: int) -> NucleationEvent:
        sim = self.simulation
        self._damage = self._damage | omega
        inputs = self.cell_inputs()
        sim.set_cell_inputs(**{k: v for k, v in inputs.items() if self._accepts(k)})
        self._resolve_mechanics()
        if self.contact is not None:
            self.contact.update(self)
        cells = np.flatnonzero(omega)
        ev = NucleationEvent(time=float(sim.time), pressure=self._well_pressure(sim.time), cells=cells,
                             centroids=sim.domain.centroids[cells], area=float(sim.domain.areas[cells].sum()),
                             beta=float(beta), min_td=min_td, iteration=it, n_cells=sim.domain.n_cells)
        self.events.append(ev)
        self._log(f"topology: t = {ev.time:.6g} s, p = {ev.pressure:.6g} Pa: nucleated {cells.size} cells, "
                  f"{ev.area:.4g} m², β = {beta:.4f}")
        return ev

    def _select(self, td: Array, star: NDArray[np.bool_]) -> tuple[float, NDArray[np.bool_]]:
        """ω^β: one inclusion per connected part of ω* that alone reaches A_n (one per active
        tip or branch), else one inclusion in all of ω* (seed eq. 44)."""
        areas = self._areas()
        target = self.settings.nucleation_area
        if self.settings.per_front:
            n, label = _components(self.simulation.domain.mesh, star)
            inside = label >= 0  # the area of every part in one pass (not one mask per part)
            big = np.flatnonzero(np.bincount(label[inside], weights=areas[inside], minlength=n) >= target)
            if len(big) > 1:
                omega = np.zeros_like(star)
                betas = []
                for i in big:
                    b, m = select_beta(np.where(label == i, td, np.inf), areas, target)
                    omega |= m
                    betas.append(b)
                return float(min(betas)), omega
        return select_beta(td, areas, target)

    def _accepts(self, name: str) -> bool:
        sim = self.simulation
        comps = [c for c in (getattr(sim, "flow", None), sim.mechanics) if c is not None]
        return any(name in c.variables for c in comps)

    def _refine_ahead(self, td: Array) -> tuple[Array, NDArray[np.bool_]]:
        """Refine around the cells about to be nucleated; return D_T F and ω* on the new mesh."""
        from .refine import refine_around

        for _ in range(4):
            _, omega = self._select(td, td < 0)  # the same cells the nucleation will take
            res = refine_around(self, omega, td)
            if res is None:
                break
            self._adopt(res)
            td = self.topological_derivative()
        return td, td < 0

    def _adopt(self, res: Any) -> None:
        """Switch to a refined simulation (see :func:`topology.refine.refine_around`)."""
        from .refine import interpolate_p1, split_cells

        parent = res.parent
        old_mesh = self.simulation.domain.mesh
        self._damage = self._damage[parent]
        self._initial = self._initial[parent]
        normals = getattr(self, "crack_normals", None)  # None: a controller pickled before them
        self.crack_normals = np.full((parent.size, 2), np.nan) if normals is None else normals[parent]
        if self._insitu is not None:
            self._insitu = self._insitu[parent]
        for key in ("strain", "pressure"):
            self._prev[key] = self._prev[key][parent]  # placeholders until re-solved
        self._prev["pressure_nodal"] = interpolate_p1(old_mesh, self._prev["pressure_nodal"],
                                                      res.simulation.domain.mesh.p,
                                                      cells=split_cells(parent, old_mesh.t.shape[1]))
        self._prev["on_mesh"] = False
        self.simulation = res.simulation
        self._frozen_pressure = self.simulation.mechanics.get("pressure")
        # the rebuilt mechanics is at time t with the frozen pressure: its start-of-step state
        # for further frozen-pressure re-solves is itself, stepped back in time
        self._mech_state = _state_at(self.simulation.mechanics.get_state(), self._prev["time"])
        self._mesh_changed = True
        self.refinements += 1
        if self.contact is not None:
            self.contact.update(self)
        self._log(f"topology: refined to {self.simulation.domain.n_cells} cells")

    @property
    def mesh_changed(self) -> bool:
        """True if the last :meth:`after_step` refined the mesh (new :attr:`simulation`)."""
        return self._mesh_changed

    # -- state -----------------------------------------------------------------------------------
    def get_state(self) -> ControllerState:
        """Deep-copied snapshot (damage, history, events, the start-of-step mechanics state)."""
        mesh = None
        if self.refinements:
            d = self.simulation.domain
            mesh = {"points": d.mesh.p.copy(), "cells": d.mesh.t.copy(),
                    "boundaries": {k: v.copy() for k, v in d.boundaries.items()},
                    "regions": {k: v.copy() for k, v in d.regions.items()}}
        return ControllerState(
            damage=self._damage.copy(), initial_damage=self._initial.copy(), events=tuple(self.events),
            critical_pressure=self.critical_pressure, critical_pressure_step=self.critical_pressure_step,
            nucleation_time=self.nucleation_time, previous=dict(self._prev),
            mechanics_state=self._mech_state, mesh_history=tuple(self.mesh_history), mesh=mesh,
            crack_normals=self.crack_normals, capped_times=tuple(getattr(self, "capped_times", ())),
        ).copy()

    def set_state(self, state: ControllerState) -> None:
        """Restore a snapshot taken on the same mesh as the current simulation."""
        st = state.copy()
        n = self.simulation.domain.n_cells
        if st.damage.shape != (n,):
            raise ValueError(f"controller.set_state: state has {st.damage.size} cells, the mesh {n}; "
                             "rebuild the simulation on the state's mesh first (state.mesh)")
        self._damage = st.damage
        self._initial = st.initial_damage
        self.crack_normals = st.crack_normals if st.crack_normals is not None else np.full((n, 2), np.nan)
        self.events = list(st.events)
        self.critical_pressure = st.critical_pressure
        self.critical_pressure_step = st.critical_pressure_step
        self.nucleation_time = st.nucleation_time
        self._prev = dict(st.previous)
        self._mech_state = st.mechanics_state
        self.mesh_history = list(st.mesh_history)
        self.capped_times = list(st.capped_times)

    def summary(self) -> dict[str, Any]:
        """JSON-friendly results (for the runner's summary.json)."""
        return {
            "critical_pressure_Pa": self.critical_pressure,
            "critical_pressure_step_Pa": self.critical_pressure_step,
            "nucleation_time_s": self.nucleation_time,
            "damaged_area_m2": self.damaged_area,
            "nucleated_area_m2": self.nucleated_area,
            "kappa_J_m3": self.kappa,
            "calibration_c": self.settings.calibration,
            "events": len(self.events),
            "refinements": self.refinements,
            # steps whose inner loop hit max_inner_iterations with |ω*| ≥ A_n left: not settled
            "capped_steps": len(getattr(self, "capped_times", ())),
            "capped_times_s": list(getattr(self, "capped_times", ())),
            "mesh_cells": self.simulation.domain.n_cells,
            "mesh_history": [{"time_s": t, "cells": n, "damaged_length_m": ell}
                             for t, n, ell in self.mesh_history],
        }

    # -- read-only forecast (for the adaptive stepper) ----------------------------------------
    def nucleation_forecast(self) -> NucleationForecast | None:
        """Would :meth:`after_step` nucleate at the state just reached? Changes nothing.

        Evaluates D_T F on the current fields with the gates :meth:`topological_derivative`
        applies (ω excluded; the unilateral and contact gates), before any refinement or
        contact update, and compares |ω*| with A_n. If it would nucleate, the onset inside
        the step is located from the quadratic dependence of D_T on the load along the
        step, as :meth:`after_step` does for the first nucleation (s = 1 when the
        start-of-step state is not on the current mesh). Returns None if nothing would
        nucleate.
        """
        td = self.topological_derivative()
        cached = getattr(self, "_areas_cache", None)  # read the cache of _areas(), never fill it
        areas = cached[1] if cached is not None and cached[0] is self.simulation.domain else \
            self.simulation.domain.areas
        if _area_of(td < 0, areas) < self.settings.nucleation_area:
            return None
        prev, mech = self._prev, self.simulation.mechanics
        e1, p1 = mech.get("strain"), self._cell_pressure(mech.get("pressure"))
        s_star: float | None = 1.0
        if prev.get("on_mesh", True) and np.shape(prev["strain"]) == e1.shape:
            e0, p0 = prev["strain"], prev["pressure"]
            vals = [self._td(e0 + s * (e1 - e0), p0 + s * (p1 - p0)) for s in (0.0, 1.0, 2.0)]
            gate = None
            if self.settings.unilateral:
                tr0, tr1 = e0[:, 0] + e0[:, 1], e1[:, 0] + e1[:, 1]
                gate = (tr0, tr1 - tr0)
            s_star = critical_load_factor(fit_quadratic([0.0, 1.0, 2.0], vals), self.kappa, areas,
                                          self.settings.nucleation_area, exclude=~np.isfinite(td) | self._damage,
                                          gate=gate)
        s = 1.0 if s_star is None else float(s_star)
        t0, t1 = float(prev["time"]), float(self.simulation.time)
        w0, w1 = float(prev["well_pressure"]), self._well_pressure(t1)
        return NucleationForecast(load_factor=s, time=t0 + s * (t1 - t0), well_pressure=w0 + s * (w1 - w0),
                                  critical_area=_area_of(td < 0, areas), first=self.critical_pressure is None)


@dataclass(frozen=True, kw_only=True)
class NucleationForecast:
    """What :meth:`TopologyController.nucleation_forecast` predicts for the step just taken."""

    #: onset s ∈ [0, 1] along the step (1: at its end, or not located inside it) [-]
    load_factor: float
    #: onset time t0 + s (t1 − t0) [s]
    time: float
    #: well pressure p̄ at the onset [Pa]
    well_pressure: float
    #: |ω*| = |{D_T F < 0}| at the end of the step [m^2]
    critical_area: float
    #: no nucleation has happened yet (the onset would be the critical pressure)
    first: bool


def _state_at(state: Any, time: float) -> Any:
    """The same component state labelled with another time (in-process components only)."""
    return replace(state, time=float(time))

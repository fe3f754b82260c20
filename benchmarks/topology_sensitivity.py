"""Topology sensitivity: how the critical pressure and the crack path depend on the mesh and on δ.

Usage::

    python benchmarks/topology_sensitivity.py [--docs docs] [--quick]

Quasi-static drained path of ``topology.griffith`` (the fault band holds p̄, the matrix none),
κ_δ = c·G_c/δ with c = ``CALIBRATION_C``. Writes ``<docs>/topology-sensitivity.csv`` and
``<docs>/topology-sensitivity.png``; ``tests/stability/test_topology_sensitivity.py`` loads this
file by path and asserts on the same set-ups.

Critical pressure (pressurised straight crack, half-length a = 0.4 m, E = 10 GPa, ν = 1/3):

* ``pc-h``: p_c against the tip element size at fixed δ, h = δ/2, δ/4, δ/8 (h is the refinement
  target of ``crack_domain``; the longest edge of the tip cells is h/√2), for δ/a = 1/16, 1/8, 1/5;
* ``pc-delta``: p_c against δ/a = 0.03 … 0.2 at fixed δ/h = 4 (and δ/h = 8 as a mesh check);
* ``pc-phase``: the crack tip moved by a fraction φ of a tip-cell leg (h/2) relative to the grid
  (a → a + φh/2): the scatter that the discrete stadium band alone causes;
* ``pc-onetip``: the same onsets from one unit-pressure solve, with the nucleation area counted
  over both tips (what the controller does) and at one tip only.

The domain side is 20·h·2^k ≥ 80a (:func:`domain_factor`), so every grading level and the tip
cells are exact halvings of the base cell and the tip mesh is the same in units of δ for every δ
at a given δ/h; only the crack-tip position relative to the grid (the phase) then differs.

Crack path (seed §6.1 geometry, as in ``tests/topology/test_orientation.py``): a fault of
half-length 0.4 m at 30° in an 8 m block, grown at the located p_c with tip refinement:

* ``path-h``, ``path-h-10cm``: uniaxial vertical compression 0.8 MPa, δ = 5 cm (and 10 cm), tip
  refinement size δ/4 (the reference of the series), δ/2, δ/8;
* ``path-delta``: the same at δ/h = 4 for δ = 2.5, 5, 10 cm;
* ``straight-h``: isotropic compression 0.4 MPa (no preferred direction: LEFM grows the crack
  straight at 30°), δ = 5 cm, h = δ/2, δ/4, δ/8: a direct measure of mesh bias in the direction;
* ``straight-angle``: the same with the fault at 0° and −30° (h = δ/4) and at 0° (h = δ/8). The
  structured mesh has edges at 0°, 90° and +45° only, so a bias that depends on the fault angle
  in that pattern is the mesh's.

Per wing the path is the sequence of inclusion centroids (one point per nucleation); measured are
the principal axis of the new damage farther than 0.1 m from the fault (``angle_far_deg``), the
lateral offset of the vertical part from the initial tip, and the largest distance between a
path and the path of the reference run of its series (``path_dev_m``).
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import subprocess
import sys
import time
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "PathResult",
    "PcResult",
    "angle_resolution",
    "crack_case",
    "critical_pressure_run",
    "domain_factor",
    "fit_trend",
    "griffith_unit_stress",
    "grow",
    "lateral_offset",
    "one_tip_run",
    "onset_from_unit_solve",
    "path_deviation",
    "path_rows",
    "polyline_distance",
    "sharp_crack_ratio",
]

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: crack half-length of the p_c studies [m]
A = 0.4
#: the calibration case: δ = 2.5 cm, h = δ/4
DELTA_REF = 0.025
#: δ/a of the δ sweep, 0.03 … 0.2: δ/a = 8/N with N an integer, so that a is a whole number of
#: tip-cell legs δ/8 at δ/h = 4 (the tip sits on a grid node: phase 0, as in the calibration case)
DELTA_OVER_A = tuple(8.0 / n for n in (267, 160, 128, 107, 80, 53, 40))
#: path studies: fault half-length [m], angle [deg], block side [m] as a multiple of A_PATH
A_PATH, ANGLE, PATH_DOMAIN_FACTOR = 0.4, 30.0, 20.0
#: distance from the initial fault beyond which new damage counts as "turned" [m] (2δ at δ = 5 cm)
FAR = 0.1
#: band grown in the uniaxial path studies, both wings together [m] (as the orientation test)
GROWTH = 1.3
#: uniaxial vertical and isotropic in-situ stress of the path studies [Pa], tension positive
UNIAXIAL = (0.0, -0.8e6)
ISOTROPIC = (-0.4e6, -0.4e6)

Array = NDArray[np.float64]


# ---------------------------------------------------------------------------------------------
# critical pressure
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class PcResult:
    """One critical-pressure run (SI units)."""

    study: str
    a: float
    delta: float
    #: refinement target at the tip and along the band [m] (longest tip edge h/√2)
    h: float
    #: tip position relative to the grid, in tip-cell legs h/2 [-]
    phase: float
    domain_factor: float
    cells: int
    p_c: float
    p_lefm: float
    wall_s: float
    cpu_s: float
    #: onset with the nucleation area counted at one tip only [Pa] (``pc-onetip``), else nan
    p_c_one_tip: float = math.nan

    @property
    def ratio(self) -> float:
        return self.p_c / self.p_lefm


def domain_factor(a: float, h: float, *, minimum: float = 80.0) -> float:
    """Domain side / a such that the side is 20·h·2^k (k the smallest with side ≥ ``minimum``·a).

    ``crack_domain`` starts from cells of side/20 and halves them toward the crack, so with this
    side every level, and the tip cells of size h, are exact halvings.

    >>> domain_factor(0.4, 0.025 / 4)
    80.0
    >>> round(domain_factor(0.4, 0.02 / 4), 6)
    128.0
    """
    if not (a > 0 and h > 0 and minimum > 0):
        raise ValueError(f"domain_factor: a = {a!r}, h = {h!r}, minimum = {minimum!r}: all must be > 0")
    k = math.ceil(math.log2(minimum * a / (20.0 * h)) - 1e-9)
    return 20.0 * h * 2.0**k / a


def crack_case(*, delta: float, h: float, a: float = A, phase: float = 0.0):
    """The pressurised-crack case of this study: tip and band at h, self-similar domain.

    ``phase`` ∈ [0, 1) moves the tip by phase·h/2 (a fraction of a tip-cell leg) along the grid.
    """
    from topology.griffith import CrackCase

    if not (0.0 <= phase < 1.0):
        raise ValueError(f"phase = {phase!r}: allowed range [0, 1)")
    if not (0 < h <= delta):
        raise ValueError(f"h = {h!r}: allowed range (0, δ = {delta!r}]")
    a_eff = a + phase * h / 2.0
    return CrackCase(a=a_eff, delta=delta, h_tip=h, h_band=h, domain_factor=domain_factor(a, h) * a / a_eff)


def critical_pressure_run(*, study: str, delta: float, h: float, a: float = A, phase: float = 0.0) -> PcResult:
    """p_c of one case from ``topology.griffith.critical_pressure`` (one step to 2 p_LEFM, located inside)."""
    from topology.griffith import critical_pressure

    case = crack_case(delta=delta, h=h, a=a, phase=phase)
    t0, c0 = time.perf_counter(), time.process_time()
    ctl = critical_pressure(case, steps=1, p_max_factor=2.0)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    if ctl.critical_pressure is None:
        raise RuntimeError(f"{study}: no nucleation up to 2 p_LEFM (δ = {delta}, h = {h}, a = {case.a})")
    return PcResult(study=study, a=case.a, delta=delta, h=h, phase=phase, domain_factor=case.domain_factor,
                    cells=ctl.simulation.domain.n_cells, p_c=float(ctl.critical_pressure), p_lefm=case.lefm,
                    wall_s=wall, cpu_s=cpu)


def onset_from_unit_solve(td_unit: Array, kappa: float, areas: Array, target: float) -> float:
    """Pressure at which the cells with D_T J + κ < 0 first cover ``target`` (D_T J ∝ p̄²).

    ``td_unit`` is D_T J at p̄ = 1 Pa (+inf where excluded).

    >>> onset_from_unit_solve(np.array([-4.0, -1.0]), 1.0, np.ones(2), 1.0)
    0.5
    """
    order = np.argsort(td_unit)
    k = int(np.searchsorted(np.cumsum(areas[order]), target * (1 - 1e-12)))
    return math.sqrt(kappa / -td_unit[order[k]])


def one_tip_run(*, delta: float, h: float, a: float = A) -> PcResult:
    """Onsets from one unit-pressure solve: area over both tips (as the controller) and at one tip."""
    from topology.griffith import pressurized_crack

    case = crack_case(delta=delta, h=h, a=a)
    t0, c0 = time.perf_counter(), time.process_time()
    ctl = pressurized_crack(case, rate=1.0)
    sim = ctl.simulation
    sim.step(1.0)  # p̄ = 1 Pa in the fault
    td = ctl.topological_derivative() - ctl.kappa  # D_T J at unit pressure, +inf in ω
    areas, target = sim.domain.areas, ctl.settings.nucleation_area
    both = onset_from_unit_solve(td, ctl.kappa, areas, target)
    one = onset_from_unit_solve(np.where(sim.domain.centroids[:, 0] > 0, td, np.inf), ctl.kappa, areas, target)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return PcResult(study="pc-onetip", a=case.a, delta=delta, h=h, phase=0.0, domain_factor=case.domain_factor,
                    cells=sim.domain.n_cells, p_c=both, p_lefm=case.lefm, wall_s=wall, cpu_s=cpu,
                    p_c_one_tip=one)


def griffith_unit_stress(x: Array, y: Array, *, a: float = 1.0) -> tuple[Array, Array, Array]:
    """Exact stress (σxx, σyy, σxy) of Sneddon's crack |x| < a, y = 0 under unit internal pressure.

    Westergaard: Z = z/√(z² − a²), σxx = Re Z − y Im Z′ − 1, σyy = Re Z + y Im Z′ − 1,
    σxy = −y Re Z′ (the remote equibiaxial solution minus a uniform unit pressure). Near the
    tip it is the K-field plus −1·I, not a pure T-stress: the faces carry the pressure.

    >>> sxx, syy, sxy = griffith_unit_stress(np.array([0.0]), np.array([1e-12]))
    >>> round(float(syy[0]), 9)  # on the crack face: the applied pressure
    -1.0
    """
    z = np.asarray(x, float) + 1j * np.asarray(y, float)
    root = np.sqrt(z - a) * np.sqrt(z + a)  # branch cut on the crack [−a, a]
    zf, dzf = z / root, -a * a / root**3
    return zf.real - y * dzf.imag - 1.0, zf.real + y * dzf.imag - 1.0, -y * dzf.real


def sharp_crack_ratio(delta_over_a: float, *, c: float, E: float = 10e9, nu: float = 1.0 / 3.0,
                      rho0: float = 1e-5, tips: int = 2, n_theta: int = 721, n_r: int = 800) -> float:
    """p_c/p_LEFM of the controller's criterion applied to the *exact* field of a sharp crack.

    Independent of the FE: D_T J from :func:`topology.derivative.topological_derivative_energy`
    of the Westergaard strain at unit pressure (p = 0 in the matrix), and the onset is the p̄ at
    which {−D_T J ≥ κ_δ} covers πδ²/4 in total over ``tips`` symmetric tips (2: as the
    controller counts it for a two-tip crack; 1: one tip alone). Polar grid around one tip
    out to 3δ (the critical set lies well inside). As δ/a → 0 this tends to √(c/c_s) with the
    sharp-tip constant c_s = √(2∫f²dθ/π)/π·√tips (0.540·√2 = 0.763 for two tips).
    """
    from components.exact import plane_strain_modulus
    from topology.derivative import topological_derivative_energy

    if not (0 < delta_over_a < 1):
        raise ValueError(f"delta_over_a = {delta_over_a!r}: allowed range (0, 1)")
    if tips not in (1, 2):
        raise ValueError(f"tips = {tips!r}: allowed 1, 2")
    d = float(delta_over_a)  # a = 1
    lam, mu = E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))
    th = np.linspace(-math.pi, math.pi, n_theta)[1:-1]
    r = np.geomspace(1e-6 * d, 3 * d, n_r)
    TH, R = np.meshgrid(th, r, indexing="ij")
    y = R * np.sin(TH)
    sxx, syy, sxy = griffith_unit_stress(1.0 + R * np.cos(TH), y)
    strain = np.stack([((1 - nu**2) * sxx - nu * (1 + nu) * syy) / E,
                       ((1 - nu**2) * syy - nu * (1 + nu) * sxx) / E, sxy / (2 * mu)], axis=-1)
    q = -topological_derivative_energy(strain, 0.0, lam=lam, mu=mu, alpha=1.0, gamma=rho0, gamma_alpha=1.0)
    w = R * np.gradient(r)[None, :] * np.gradient(th)[:, None]
    q, w = q.ravel(), w.ravel()
    order = np.argsort(-q)
    k = int(np.searchsorted(np.cumsum(w[order]), math.pi * d * d / 4 / tips))
    # p_c² q_k = κ = c G_c/δ and p_LEFM² = E′G_c/(πa), a = 1
    return math.sqrt(c * math.pi / (d * plane_strain_modulus(E, nu) * q[order[k]]))


def fit_trend(delta_over_a: Array, ratio: Array) -> dict[str, float]:
    """Fits of p_c/p_LEFM against δ/a: a power law and A + B√(δ/a) (the T-stress order).

    >>> x = np.array([0.04, 0.16]); f = fit_trend(x, 0.9 * (1 + 0.5 * np.sqrt(x)))
    >>> round(f["sqrt_intercept"], 6), round(f["sqrt_slope"], 6)
    (0.9, 0.45)
    """
    x, y = np.asarray(delta_over_a, float), np.asarray(ratio, float)
    exponent = float(np.polyfit(np.log(x), np.log(y), 1)[0])
    slope, intercept = (float(v) for v in np.polyfit(np.sqrt(x), y, 1))
    return {"exponent": exponent, "sqrt_slope": slope, "sqrt_intercept": intercept}


# ---------------------------------------------------------------------------------------------
# crack path
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class PathResult:
    """One grown crack: the inclusion-centroid path of each wing and its measures (SI, degrees)."""

    study: str
    delta: float
    #: tip refinement size [m] (base band and tips at δ/2)
    h: float
    stress: tuple[float, float]
    #: initial fault angle [deg]
    angle_deg: float
    p_c: float
    cells: int
    nucleations: int
    wall_s: float
    cpu_s: float
    #: per wing (+1 right, −1 left): principal axis of new damage > FAR from the fault [deg]
    angle_far_deg: dict[int, float] = field(default_factory=dict)
    #: per wing: number of new damaged cells > FAR from the fault
    cells_far: dict[int, int] = field(default_factory=dict)
    #: per wing: inclusion centroids in nucleation order, shape (n, 2) [m]
    path: dict[int, Array] = field(default_factory=dict)


def fault_tips(a: float = A_PATH, angle_deg: float = ANGLE) -> dict[int, Array]:
    """Tip of each wing of the centred fault: +1 right (x > 0), −1 left."""
    th = math.radians(angle_deg)
    return {s: np.array([s * a * math.cos(th), s * a * math.sin(th)]) for s in (1, -1)}


def grow(*, delta: float, h: float, stress: tuple[float, float], growth: float, study: str = "path",
         angle_deg: float = ANGLE, max_steps: int = 80) -> PathResult:
    """Pressurise the fault (at ``angle_deg``) to its located p_c, hold it there and grow ``growth`` metres of band.

    Base mesh: the band and tips at δ/2 in an 8 m block (as in the orientation tests); the
    controller refines ahead of the tips to ``h`` (``RefinementSettings.size``).
    At most four nucleations (per front) per step, as in ``tests/topology/test_orientation.py``.
    """
    from coupler.schedule import WellSchedule
    from topology import RefinementSettings
    from topology.griffith import CrackCase, crack_domain, pressurized_crack

    if not (0 < h <= delta):
        raise ValueError(f"h = {h!r}: allowed range (0, δ = {delta!r}]")
    if growth <= 0:
        raise ValueError(f"growth = {growth!r}: must be > 0")
    t0, c0 = time.perf_counter(), time.process_time()
    case = CrackCase(a=A_PATH, delta=delta, domain_factor=PATH_DOMAIN_FACTOR, angle_deg=angle_deg,
                     insitu_stress=(stress[0], stress[1], 0.0, 0.0))
    d = crack_domain(A_PATH, delta, h_tip=delta / 2, h_band=delta / 2, domain_factor=PATH_DOMAIN_FACTOR,
                     angle_deg=angle_deg)
    ctl = pressurized_crack(case, domain=d, rate=1e6, max_inner_iterations=4,
                            refinement=RefinementSettings(enabled=True, size=h))
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="topology: .* nucleations in one step")
        _ramp_to_onset(ctl)
        ctl.simulation.schedule = WellSchedule(rate=1e6, cap=ctl.critical_pressure)
        for _ in range(max_steps):
            if ctl.damaged_length >= 2 * A_PATH + growth:
                break
            _step(ctl, 0.1)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    far_angle, far_cells = far_direction(ctl, angle_deg)
    return PathResult(study=study, delta=delta, h=h, stress=stress, angle_deg=angle_deg,
                      p_c=float(ctl.critical_pressure),
                      cells=ctl.simulation.domain.n_cells, nucleations=len(ctl.events), wall_s=wall, cpu_s=cpu,
                      angle_far_deg=far_angle, cells_far=far_cells, path=inclusion_paths(ctl))


def angle_resolution(delta: float, growth: float = GROWTH) -> float:
    """How well the direction of a grown band is defined [deg]: atan(δ/(2L)).

    L = growth/2 − FAR is the length of one wing's measured part; a band of width δ and length
    L has its axis defined to within a half-width over that length.

    >>> round(angle_resolution(0.05), 2)
    2.6
    """
    length = growth / 2 - FAR
    if not (delta > 0 and length > 0):
        raise ValueError(f"angle_resolution: δ = {delta!r}, growth = {growth!r}: need δ > 0 and growth > {2 * FAR}")
    return math.degrees(math.atan(delta / (2 * length)))


def _step(ctl, dt: float) -> None:
    sim = ctl.simulation
    sim.step(dt)
    ctl.after_step(sim)


def _ramp_to_onset(ctl, *, dt: float = 0.1, t_max: float = 4.0) -> None:
    """0.1 MPa steps until the first nucleation (p_c located inside the step)."""
    while ctl.critical_pressure is None and ctl.simulation.time < t_max:
        _step(ctl, dt)
    if ctl.critical_pressure is None:
        raise RuntimeError(f"no nucleation up to p̄ = {t_max} MPa")


def far_direction(ctl, angle_deg: float = ANGLE) -> tuple[dict[int, float], dict[int, int]]:
    """Per wing: principal axis [deg] and count of new damaged cells farther than FAR from the fault."""
    from topology import principal_direction
    from topology.griffith import segment_distance

    dom = ctl.simulation.domain
    c = dom.centroids
    new = (ctl.damage > 0) & ~ctl.initial_damage
    far = new & (segment_distance(c.T, half_length=A_PATH, angle_deg=angle_deg) > FAR)
    angles, counts = {}, {}
    for side in (1, -1):
        m = far & (np.sign(c[:, 0]) == side)
        counts[side] = int(m.sum())
        angles[side] = principal_direction(c[m], dom.areas[m]) if m.sum() >= 2 else math.nan
    return angles, counts


def inclusion_paths(ctl) -> dict[int, Array]:
    """Per wing, the area-weighted centroid of each nucleation's cells on that wing, in order."""
    paths: dict[int, list[Array]] = {1: [], -1: []}
    for ev in ctl.events:
        # cell areas are not stored in the event; inclusions are a few equal-size cells, so the
        # plain centroid of their centroids is the inclusion centre to a fraction of a cell
        for side in (1, -1):
            m = np.sign(ev.centroids[:, 0]) == side
            if m.any():
                paths[side].append(ev.centroids[m].mean(axis=0))
    return {s: np.array(p).reshape(-1, 2) for s, p in paths.items()}


def polyline_distance(points: Array, line: Array) -> Array:
    """Distance of each of ``points`` (n, 2) to the polyline through ``line`` (m, 2).

    >>> polyline_distance(np.array([[0.5, 1.0]]), np.array([[0.0, 0.0], [1.0, 0.0]])).tolist()
    [1.0]
    """
    p = np.asarray(points, float)[:, None, :]
    a, b = np.asarray(line, float)[:-1][None], np.asarray(line, float)[1:][None]
    ab = b - a
    t = np.clip(((p - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-300), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1).min(axis=1)


def path_deviation(path: Array, reference: Array) -> float:
    """Largest distance between two paths (symmetric, over their common extent from the tip) [m].

    Both are cut at the smaller of their lengths from the tip, so a run that grew a little
    farther is not penalised for its extra length.
    """
    if len(path) < 2 or len(reference) < 2:
        return math.nan
    reach = min(_reach(path), _reach(reference))
    p, r = path[_dist_from_start(path) <= reach], reference[_dist_from_start(reference) <= reach]
    if len(p) < 2 or len(r) < 2:
        return math.nan
    return float(max(polyline_distance(p, r).max(), polyline_distance(r, p).max()))


def _dist_from_start(path: Array) -> Array:
    return np.linalg.norm(path - path[0], axis=1)


def _reach(path: Array) -> float:
    return float(_dist_from_start(path).max())


def lateral_offset(path: Array, side: int, *, angle_deg: float = ANGLE) -> float:
    """Horizontal distance from the initial tip to the turned part of a wing [m].

    The turned part is the half of the path farthest (vertically) from the tip; under a
    vertical maximum compression it runs vertically, so this is the distance over which the
    crack moved sideways before it turned.
    """
    tip = fault_tips(angle_deg=angle_deg)[side]
    if len(path) < 4:
        return math.nan
    dy = np.abs(path[:, 1] - tip[1])
    outer = path[dy >= np.median(dy)]
    return float(side * (outer[:, 0].mean() - tip[0]))


# ---------------------------------------------------------------------------------------------
# the study
# ---------------------------------------------------------------------------------------------
def pc_studies(*, quick: bool = False) -> list[PcResult]:
    """All critical-pressure runs (``quick``: a reduced set for a smoke run)."""
    rows: list[PcResult] = []
    spans = (1 / 16,) if quick else (1 / 16, 1 / 8, 1 / 5)
    for da in spans:
        delta = da * A
        for n in (2, 4, 8):
            rows.append(critical_pressure_run(study="pc-h", delta=delta, h=delta / n))
    for da in (DELTA_OVER_A[::3] if quick else DELTA_OVER_A):
        rows.append(critical_pressure_run(study="pc-delta", delta=da * A, h=da * A / 4))
        if not quick and da in DELTA_OVER_A[::3]:
            rows.append(critical_pressure_run(study="pc-delta-8", delta=da * A, h=da * A / 8))
        rows.append(one_tip_run(delta=da * A, h=da * A / 4))
    phased = [(DELTA_REF, 4)] if quick else [(DELTA_REF, 2), (DELTA_REF, 4), (DELTA_REF, 8),
                                             (0.2 * A, 4), (0.2 * A, 8)]
    for delta, n in phased:
        for phase in (0.25, 0.5, 0.75):
            rows.append(critical_pressure_run(study="pc-phase", delta=delta, h=delta / n, phase=phase))
    return rows


def path_studies(*, quick: bool = False) -> list[PathResult]:
    """All crack-path runs; the first run of each series is its reference."""
    rows: list[PathResult] = []
    d = 0.05
    for n in (2, 4) if quick else (4, 2, 8):
        rows.append(grow(study="path-h", delta=d, h=d / n, stress=UNIAXIAL, growth=GROWTH))
    if not quick:
        for n in (4, 2, 8):
            rows.append(grow(study="path-h-10cm", delta=0.1, h=0.1 / n, stress=UNIAXIAL, growth=GROWTH))
        rows.append(replace(rows[0], study="path-delta"))  # δ = 5 cm, h = δ/4: the same run
        for delta in (0.025, 0.1):
            rows.append(grow(study="path-delta", delta=delta, h=delta / 4, stress=UNIAXIAL, growth=GROWTH))
        for n in (4, 2, 8):
            rows.append(grow(study="straight-h", delta=d, h=d / n, stress=ISOTROPIC, growth=0.8))
        for angle, n in ((0.0, 4), (-30.0, 4), (0.0, 8)):
            rows.append(grow(study="straight-angle", delta=d, h=d / n, stress=ISOTROPIC, growth=0.8, angle_deg=angle))
    return rows


def path_rows(results: list[PathResult]) -> list[dict]:
    """One CSV row per wing, with the deviation from the reference run (first) of its series."""
    ref: dict[str, PathResult] = {}
    out = []
    for r in results:
        ref.setdefault(r.study, r)
        for side in (1, -1):
            out.append({
                "study": r.study, "wing": side, "delta_m": r.delta, "h_m": r.h, "delta_over_h": r.delta / r.h,
                "sxx_Pa": r.stress[0], "syy_Pa": r.stress[1], "p_c_Pa": r.p_c, "cells": r.cells,
                "nucleations": r.nucleations, "angle_far_deg": r.angle_far_deg[side],
                "cells_far": r.cells_far[side], "fault_angle_deg": r.angle_deg,
                "lateral_offset_m": lateral_offset(r.path[side], side, angle_deg=r.angle_deg),
                "path_dev_m": path_deviation(r.path[side], ref[r.study].path[side]),
                "wall_s": r.wall_s, "cpu_s": r.cpu_s})
    return out


def sharp_rows(c: float, xs: tuple[float, ...] = (1e-4, *DELTA_OVER_A)) -> list[dict]:
    """The sharp-crack reference (:func:`sharp_crack_ratio`) at the sweep's δ/a, and near 0."""
    return [{"study": "sharp-crack", "a_m": 1.0, "delta_over_a": x, "ratio": sharp_crack_ratio(x, c=c),
             "ratio_one_tip": sharp_crack_ratio(x, c=c, tips=1)} for x in xs]


def pc_rows(results: list[PcResult]) -> list[dict]:
    return [{"study": r.study, "a_m": r.a, "delta_m": r.delta, "h_m": r.h, "delta_over_h": r.delta / r.h,
             "delta_over_a": r.delta / r.a, "phase": r.phase, "domain_factor": r.domain_factor, "cells": r.cells,
             "p_c_Pa": r.p_c, "p_lefm_Pa": r.p_lefm, "ratio": r.ratio,
             "ratio_one_tip": r.p_c_one_tip / r.p_lefm, "wall_s": r.wall_s, "cpu_s": r.cpu_s}
            for r in results]


FIELDS = ["study", "wing", "a_m", "delta_m", "h_m", "delta_over_h", "delta_over_a", "phase", "domain_factor",
          "sxx_Pa", "syy_Pa", "cells", "nucleations", "p_c_Pa", "p_lefm_Pa", "ratio", "ratio_one_tip",
          "fault_angle_deg", "angle_far_deg", "cells_far", "lateral_offset_m", "path_dev_m", "wall_s", "cpu_s"]


def machine() -> str:
    """``lscpu`` model name and the core count."""
    model = "unknown CPU"
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
        model = next((ln.split(":", 1)[1].strip() for ln in out.splitlines() if ln.startswith("Model name:")), model)
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} cores"


def write_csv(path: Path, rows: list[dict], *, header: list[str]) -> None:
    tmp = path.with_suffix(".tmp")
    with open(tmp, "w", newline="") as f:
        for line in header:
            f.write(f"# {line}\n")
        w = csv.DictWriter(f, fieldnames=FIELDS, extrasaction="raise")
        w.writeheader()
        for r in rows:
            w.writerow({k: _fmt(r.get(k, "")) for k in FIELDS})
    tmp.replace(path)


def _fmt(v):
    return f"{v:.6g}" if isinstance(v, float) else v


def plot(path: Path, pcs: list[PcResult], paths: list[PathResult], fits: dict[str, float], sharp: list[dict],
         title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 2, figsize=(11, 9))
    _plot_pc_h(ax[0, 0], pcs)
    _plot_pc_delta(ax[0, 1], pcs, fits, sharp)
    _plot_paths(ax[1, 0], [r for r in paths if r.study == "path-h"], "δ = 5 cm, tip size h",
                lambda r: f"h = δ/{r.delta / r.h:.0f}")
    _plot_paths(ax[1, 1], [r for r in paths if r.study in ("path-delta",)], "δ/h = 4",
                lambda r: f"δ = {100 * r.delta:g} cm")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=120)
    tmp.replace(path)


def _plot_pc_h(ax, pcs: list[PcResult]) -> None:
    spans = sorted({round(r.delta / r.a, 4) for r in pcs if r.study == "pc-h"})
    for i, da in enumerate(spans):
        sel = sorted((r for r in pcs if r.study == "pc-h" and round(r.delta / r.a, 4) == da), key=lambda r: r.h)
        ax.plot([r.h / r.delta for r in sel], [r.ratio for r in sel], "o-", color=f"C{i}", label=f"δ/a = {da:g}")
        ph = [r for r in pcs if r.study == "pc-phase" and abs(r.delta / A - da) < 1e-9]
        if ph:
            ax.plot([r.h / r.delta for r in ph], [r.ratio for r in ph], "x", color=f"C{i}",
                    label=f"δ/a = {da:g}, tip moved by ¼, ½, ¾ of a cell")
    ax.set_xscale("log")
    ax.set_xticks([1 / 8, 1 / 4, 1 / 2], ["δ/8", "δ/4", "δ/2"])
    ax.minorticks_off()
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xlabel("h (tip refinement target)")
    ax.set_ylabel(r"$p_c/p_{LEFM}$")
    ax.set_title("p_c against the tip element size at fixed δ", fontsize=9)
    ax.legend(fontsize=7)


def _plot_pc_delta(ax, pcs: list[PcResult], fits: dict[str, float], sharp: list[dict]) -> None:
    sh = [r for r in sharp if r["delta_over_a"] >= 0.01]
    ax.semilogx([r["delta_over_a"] for r in sh], [r["ratio"] for r in sh], "-", color="0.5",
                label="same criterion on the exact sharp-crack field")
    ax.semilogx([r["delta_over_a"] for r in sh], [r["ratio_one_tip"] for r in sh], ":", color="0.5",
                label="sharp crack, area at one tip")
    for study, mk, lab in (("pc-delta", "o", "δ/h = 4"), ("pc-delta-8", "s", "δ/h = 8")):
        sel = sorted((r for r in pcs if r.study == study), key=lambda r: r.delta)
        ax.semilogx([r.delta / r.a for r in sel], [r.ratio for r in sel], mk, mfc="none", ms=8, label=lab)
    one = sorted((r for r in pcs if r.study == "pc-onetip"), key=lambda r: r.delta)
    ax.semilogx([r.delta / r.a for r in one], [r.p_c_one_tip / r.p_lefm for r in one], "^", color="C3",
                mfc="none", label="area A_n at one tip (not what the controller does)")
    x = np.geomspace(0.02, 0.25, 50)
    ax.semilogx(x, fits["sqrt_intercept"] + fits["sqrt_slope"] * np.sqrt(x), "k--", lw=0.8,
                label=f"fit {fits['sqrt_intercept']:.3f} + {fits['sqrt_slope']:.3f}√(δ/a)")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xticks([0.03, 0.05, 0.1, 0.2], ["0.03", "0.05", "0.1", "0.2"])
    ax.minorticks_off()
    ax.set_xlabel("δ/a")
    ax.set_ylabel(r"$p_c/p_{LEFM}$")
    ax.set_title(f"p_c against δ at a = {A} m (c calibrated at δ/a = 1/16)", fontsize=9)
    ax.legend(fontsize=7)


def _plot_paths(ax, runs: list[PathResult], title: str, label) -> None:
    th = math.radians(ANGLE)
    ax.plot([-A_PATH * math.cos(th), A_PATH * math.cos(th)], [-A_PATH * math.sin(th), A_PATH * math.sin(th)],
            "k-", lw=3, alpha=0.4, label="initial fault")
    for i, r in enumerate(runs):
        for side in (1, -1):
            p = r.path[side]
            ax.plot(p[:, 0], p[:, 1], ".-", color=f"C{i}", ms=3, lw=0.8, label=label(r) if side == 1 else None)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"inclusion-centroid paths, uniaxial σ_yy = {UNIAXIAL[1] / 1e6:g} MPa, {title}", fontsize=9)
    ax.legend(fontsize=7)


def main(argv: list[str] | None = None) -> int:
    from topology import CALIBRATION_C

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--docs", default=str(ROOT / "docs"))
    ap.add_argument("--quick", action="store_true", help="reduced set (smoke run, not for the docs)")
    args = ap.parse_args(argv)
    docs = Path(args.docs)
    docs.mkdir(parents=True, exist_ok=True)
    mach = machine()
    t0 = time.perf_counter()
    pcs = pc_studies(quick=args.quick)
    for r in pcs:
        print(r.study, f"δ/a={r.delta / r.a:.4f} δ/h={r.delta / r.h:.0f} φ={r.phase} ratio={r.ratio:.4f} "
              f"one-tip={r.p_c_one_tip / r.p_lefm:.4f} cells={r.cells} wall={r.wall_s:.2f}s", flush=True)
    sweep = [r for r in pcs if r.study == "pc-delta"]
    fits = fit_trend(np.array([r.delta / r.a for r in sweep]), np.array([r.ratio for r in sweep]))
    print("fit", fits, flush=True)
    sharp = sharp_rows(CALIBRATION_C)
    fits.update({f"sharp_{k}": v for k, v in fit_trend(
        np.array([r["delta_over_a"] for r in sharp[1:]]), np.array([r["ratio"] for r in sharp[1:]])).items()})
    print("fit with the sharp crack", fits, flush=True)
    paths = path_studies(quick=args.quick)
    prow = path_rows(paths)
    for r in prow:
        print({k: _fmt(v) for k, v in r.items()}, flush=True)
    total = time.perf_counter() - t0
    header = [f"benchmarks/topology_sensitivity.py: quasi-static drained path, c = {CALIBRATION_C}",
              f"machine: {mach}; total wall time {total:.0f} s" + (" (--quick)" if args.quick else ""),
              "fits of ratio over pc-delta (and sharp-crack): " + ", ".join(f"{k} = {v:.4g}" for k, v in fits.items()),
              "ratio = p_c/p_LEFM; ratio_one_tip: onset with the area A_n at one tip; angles in degrees; "
              "path_dev_m: largest distance to the first run of the same study"]
    write_csv(docs / "topology-sensitivity.csv", pc_rows(pcs) + sharp + prow, header=header)
    plot(docs / "topology-sensitivity.png", pcs, paths, fits, sharp,
         f"benchmarks/topology_sensitivity.py, c = {CALIBRATION_C}; {mach}")
    print(f"total {total:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


"""Griffith/Sneddon pressurised crack: calibration of κ_δ = c·G_c/δ and the critical pressure.

Quasi-static drained path (topology.quasistatic): the fault band (a stadium of width δ,
half-length a) holds the well pressure p̄, the matrix none, no in-situ stress, clamped far
boundary at 40a from the centre. The coupled Biot path gives the same crack loading
(total stress −α_f p̄ in the band) but costs a transient flow solve per step; the drained
limit is the LEFM setting of p_c = √(E′G_c/(πa)) (physics.md §3.4) and is what the
calibration needs. Tolerances (from the issue): 10 % on p_c for three crack lengths,
fitted exponent −0.5 ± 0.1, < 5 % change when the tip element size halves.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from components.exact import plane_strain_modulus
from topology import CALIBRATION_C
from topology.derivative import topological_derivative_energy
from topology.griffith import CrackCase, critical_pressure, pressurized_crack

DELTA = 0.025
LENGTHS = (0.2, 0.4, 0.8)  # a/δ = 8, 16, 32


@pytest.fixture(scope="module")
def runs():
    """Critical pressures for the three crack lengths at h_tip = δ/4 (one solve each, plus steps)."""
    return {a: critical_pressure(CrackCase(a=a, delta=DELTA)) for a in LENGTHS}


def williams_mode_i_strain(theta, *, E, nu, K=1.0, r=1.0):
    """Plane-strain near-tip strain (e_xx, e_yy, e_xy) of a mode-I crack."""
    f = K / math.sqrt(2 * math.pi * r)
    c, s = np.cos(theta / 2), np.sin(theta / 2)
    sxx = f * c * (1 - s * np.sin(3 * theta / 2))
    syy = f * c * (1 + s * np.sin(3 * theta / 2))
    sxy = f * c * s * np.cos(3 * theta / 2)
    mu = E / (2 * (1 + nu))
    exx = ((1 - nu**2) * sxx - nu * (1 + nu) * syy) / E
    eyy = ((1 - nu**2) * syy - nu * (1 + nu) * sxx) / E
    return np.stack([exx, eyy, sxy / (2 * mu)], axis=-1)


def test_sharp_crack_asymptotics_give_the_scale_of_c():
    """−D_T J = G f(θ)/(πr) with f(0) = 1, f(60°) = 9/8 (physics.md §1.5(b)); the area
    criterion |{−D_T J ≥ κ}| = πδ²/4 at G = G_c then needs c = √(2∫f²dθ/π)/π ≈ 0.540."""
    E, nu = 10e9, 1 / 3
    lam, mu = E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))
    theta = np.linspace(-math.pi, math.pi, 4001)
    d = topological_derivative_energy(williams_mode_i_strain(theta, E=E, nu=nu), 0.0, lam=lam, mu=mu,
                                      alpha=1.0, gamma=0.0, gamma_alpha=1.0)
    G = 1.0 / plane_strain_modulus(E, nu)
    f = -d * math.pi / G
    assert f[len(theta) // 2] == pytest.approx(1.0, rel=1e-6)
    assert f.max() == pytest.approx(9 / 8, rel=1e-4)
    assert abs(abs(theta[np.argmax(f)]) - math.pi / 3) < 1e-3
    c_sharp = math.sqrt(2 * np.trapezoid(f**2, theta) / math.pi) / math.pi
    assert c_sharp == pytest.approx(0.5397, abs=5e-4)
    # the calibrated constant lies between the area criterion at a sharp tip and the single
    # point r = δ/2 criterion (2/π): the band's tip is blunt (radius δ/2)
    assert c_sharp < CALIBRATION_C < 2 / math.pi


def test_calibration_constant(runs):
    """c is calibrated once on the reference case a = 16δ (δ = 2.5 cm, h_tip = δ/4)."""
    ctl = runs[0.4]
    case = CrackCase(a=0.4, delta=DELTA)
    # p_c ∝ √κ ∝ √c, so the c that makes p_c exact follows from one run
    c_exact = CALIBRATION_C * (case.lefm / ctl.critical_pressure) ** 2
    assert c_exact == pytest.approx(CALIBRATION_C, abs=0.005)


@pytest.mark.parametrize("a", LENGTHS, ids=[f"a={a}" for a in LENGTHS])
def test_critical_pressure_within_10_percent_of_griffith(runs, a):
    ctl = runs[a]
    lefm = CrackCase(a=a, delta=DELTA).lefm
    assert ctl.critical_pressure == pytest.approx(lefm, rel=0.10)
    # the first event: at most πδ²/4 per tip (one inclusion per front)
    assert ctl.events
    ev = ctl.events[0]
    areas = ctl.simulation.domain.areas[ev.cells]
    for side in (-1, 1):
        assert areas[np.sign(ev.centroids[:, 0]) == side].sum() <= math.pi * DELTA**2 / 4


def test_fitted_exponent(runs):
    a = np.array(LENGTHS)
    p = np.array([runs[x].critical_pressure for x in LENGTHS])
    rate = np.polyfit(np.log(a), np.log(p), 1)[0]
    assert rate == pytest.approx(-0.5, abs=0.1)


@pytest.mark.slow
def test_tip_element_size_halved(runs):
    fine = critical_pressure(CrackCase(a=0.4, delta=DELTA, h_tip=DELTA / 8))
    assert fine.critical_pressure == pytest.approx(runs[0.4].critical_pressure, rel=0.05)


def test_critical_pressure_is_located_inside_the_step(runs):
    """Coarse steps (p̄ in quarters of 2 p_LEFM) give the exact onset: it equals the
    independent value from one unit-pressure solve, where D_T J = p̄² D_1 exactly."""
    ctl = runs[0.4]
    assert ctl.critical_pressure_step - ctl.critical_pressure > 0.1 * ctl.critical_pressure
    ref = pressurized_crack(CrackCase(a=0.4, delta=DELTA), rate=1.0)
    sim = ref.simulation
    sim.step(1.0)  # p̄ = 1 Pa in the fault
    d1 = ref.topological_derivative() - ref.kappa  # D_T J at unit pressure, +inf in ω
    areas = sim.domain.areas
    order = np.argsort(d1)
    cum = np.cumsum(areas[order])
    k = int(np.searchsorted(cum, ref.settings.nucleation_area * (1 - 1e-12)))
    p_exact = math.sqrt(ref.kappa / -d1[order[k]])
    assert ctl.critical_pressure == pytest.approx(p_exact, rel=1e-6)
    assert ctl.nucleation_time == pytest.approx(ctl.critical_pressure / ctl.simulation.schedule.rate, rel=1e-9)

"""Crack orientation under in-situ stress (seed §6.1): turning toward the maximum compression.

A fault of half-length a = 0.4 m, width δ = 5 cm at 30° to x is pressurised (quasi-static
drained path, p̄ held at the located critical pressure after the first nucleation, at most
four nucleations per step) in an 8 m × 8 m clamped block carrying an in-situ prestress that
damaged cells shed (ζ = ρ, physics.md §1.3b). The direction of growth is the principal axis
of the newly damaged cells farther than 2δ from the initial fault, per wing.

* uniaxial vertical compression 0.8 MPa (σ_min horizontal): the wings turn toward the
  vertical, within 15° after 0.65 m of growth per wing;
* isotropic compression 0.4 MPa: no preferred direction, the wings grow straight (30° ± 8°).

The magnitudes stay below the compression at which the seed's TD (no unilateral condition)
would nucleate at p̄ = 0 from the closed fault alone (see docs/topology.md).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from coupler.schedule import WellSchedule
from topology import RefinementSettings, principal_direction
from topology.griffith import CrackCase, crack_domain, pressurized_crack, segment_distance

A, DELTA, ANGLE = 0.4, 0.05, 30.0


def grow(sxx: float, syy: float, *, growth: float, unilateral: bool = False):
    case = CrackCase(a=A, delta=DELTA, domain_factor=20, angle_deg=ANGLE, insitu_stress=(sxx, syy, 0.0, 0.0),
                     unilateral=unilateral)
    d = crack_domain(A, DELTA, h_tip=DELTA / 2, h_band=DELTA / 2, domain_factor=20, angle_deg=ANGLE)
    ctl = pressurized_crack(case, domain=d, rate=1e6, max_inner_iterations=4,
                            refinement=RefinementSettings(enabled=True))
    sim = ctl.simulation
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="topology: .* nucleations in one step")
        t = 0.0
        while ctl.critical_pressure is None and t < 4.0:
            t += 0.1
            sim.step(t - sim.time)
            ctl.after_step(sim)
            sim = ctl.simulation
        assert ctl.critical_pressure is not None
        sim.schedule = WellSchedule(rate=1e6, cap=ctl.critical_pressure)
        for _ in range(40):
            if ctl.damaged_length >= 2 * A + growth:
                break
            t += 0.1
            sim.step(t - sim.time)
            ctl.after_step(sim)
            sim = ctl.simulation
    c = sim.domain.centroids
    new = (ctl.damage > 0) & ~ctl.initial_damage
    far = new & (segment_distance(c.T, half_length=A, angle_deg=ANGLE) > 2 * DELTA)
    wings = {}
    for side in (1, -1):
        m = far & (np.sign(c[:, 0] - 0.0) == side)
        wings[side] = (principal_direction(c[m], sim.domain.areas[m]), int(m.sum()))
    return ctl, wings


def angle_to_vertical(ang: float) -> float:
    return 90.0 - abs(ang)


@pytest.mark.slow
def test_uniaxial_compression_turns_the_crack_vertical():
    ctl, wings = grow(0.0, -0.8e6, growth=1.3)
    for side, (ang, n) in wings.items():
        assert n > 100, f"wing {side}: too little growth ({n} cells)"
        assert angle_to_vertical(ang) < 15.0, f"wing {side}: {ang:.1f}° (want within 15° of 90°)"
    # the fault is loaded by the in-situ normal stress: p_c is above the unstressed value
    assert ctl.critical_pressure > CrackCase(a=A, delta=DELTA).lefm


@pytest.mark.slow
def test_isotropic_compression_grows_straight():
    _, wings = grow(-0.4e6, -0.4e6, growth=0.8)
    for side, (ang, n) in wings.items():
        assert n > 100, f"wing {side}: too little growth ({n} cells)"
        assert ang == pytest.approx(ANGLE, abs=8.0), f"wing {side}: {ang:.1f}°"

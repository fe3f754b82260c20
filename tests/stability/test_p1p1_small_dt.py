r"""Equal-order P1-P1 at small Δt: Terzaghi's first step from rest (physics.md §5.3).

Set-up (:func:`conftest.first_step_profile`): unit column, h = 1/20 (cell height = leg of the
right triangles), one cell wide on rollers, incompressible constituents (1/M = 0), α = 1,
sudden load σ0 = p0 at t = 0⁺, *one* backward-Euler step of r = c_vΔt/h², monolithic solve
(the same discretisation as the splits, without their coupling error).

"Monotone" means: no node above p0 and p non-increasing toward the drained top along every
vertical line of nodes, each to within ``TOL`` = 1e-3·p0. In 1D the oscillation vanishes
exactly at the thresholds (overshoot 0 for r ≥ 1/4 with P1-P1, r ≥ 1/6 with P2-P1); on
triangles the overshoot instead fades smoothly with r — at r = 0.5 P1-P1 still leaves
6.6e-5·p0 — so a threshold needs a tolerance. 1e-3·p0 is far below the error of the step
itself near the drained face (several % of p0), and large enough to be a property of the
discretisation rather than of round-off.

Measured on this mesh (the chart script prints them for 1e-2, 1e-3, 1e-6):

==========================  ====================  ===================
element                     threshold r at 1e-3    1D (physics.md)
==========================  ====================  ===================
P1-P1                       0.42                   0.25
P2-P1                       0.33                   1/6
P1-P1, β factor 1           none (≤ 7e-5 p0)       none
==========================  ====================  ===================

The diagonals make the two nodes of a row unequal: the node at (0, 1 − h), joined by its
cell's diagonal to the far drained corner as well as to the one above it, overshoots most
and sets the threshold.
``pressure_stabilisation`` uses h = longest cell edge = √2·h here, so factor 1 is twice the
1D Aguilar β = h²/(4(λ+2μ)); factor 0.5 is the 1D value.
"""

from __future__ import annotations

import numpy as np
import pytest

TOL = 1e-3
R_ALL = (1e-4, 1e-3, 1e-2, 0.1, 0.25, 1.0)


def _measure(cases, r, element="P1", stab=0.0):
    sim, p = cases.first_step_profile(r, element=element, pressure_stabilisation=stab)
    return cases.overshoot(p), cases.rise_toward_drained_face(sim, p)


def _monotone(cases, r, element="P1", stab=0.0, tol=TOL):
    over, rise = _measure(cases, r, element, stab)
    return over <= tol and rise <= tol


def threshold(cases, element="P1", stab=0.0, tol=TOL, lo=1e-3, hi=8.0, steps=18):
    """Smallest r with a monotone first step (bisection in log r; the overshoot decreases
    with r on [lo, hi], checked by the tests below)."""
    if _monotone(cases, lo, element, stab, tol):
        return 0.0
    for _ in range(steps):
        mid = float(np.sqrt(lo * hi))
        lo, hi = (lo, mid) if _monotone(cases, mid, element, stab, tol) else (mid, hi)
    return hi


@pytest.fixture(scope="module")
def thresholds(cases):
    return {e: threshold(cases, e) for e in ("P1", "P2")}


def test_p1p1_overshoots_p0_at_small_dt(cases):
    over, _ = _measure(cases, 1e-3)
    # recipe bound: > 0.5 p0; measured 1.66 (1D: ≈ 0.8) — the triangles make it worse
    assert over > 0.5


def test_p1p1_overshoot_grows_as_dt_shrinks(cases):
    overs = [_measure(cases, r)[0] for r in R_ALL]
    assert overs == sorted(overs, reverse=True), overs


@pytest.mark.parametrize("r", [0.5, 1.0, 10.0])
def test_p1p1_monotone_above_the_triangle_threshold(cases, r):
    assert _monotone(cases, r), _measure(cases, r)


def test_p1p1_threshold_on_triangles(cases, thresholds):
    # measured 0.42: the 1D bound 1/4 is not enough on triangles (overshoot 4.3 % at 0.25);
    # the window ±10 % is the bisection resolution (18 halvings: < 1 %) plus mesh-orientation
    # margin, and excludes the 1D value
    assert 0.38 <= thresholds["P1"] <= 0.46
    assert _measure(cases, 0.25)[0] > 1e-2


def test_p2p1_small_dt_plateau_and_threshold(cases, thresholds):
    # Taylor-Hood is inf-sup stable but not monotone at small Δt (Rodrigo et al. 2016): the
    # overshoot plateaus as r → 0 instead of growing (1D: 27 %; measured here 51 %)
    plateau = [_measure(cases, r, "P2")[0] for r in (1e-4, 1e-3)]
    assert 0.3 < plateau[0] < 0.7
    assert abs(plateau[0] - plateau[1]) < 0.02
    # measured threshold 0.33 (1D: 1/6, where the triangles still overshoot by 6.3 %)
    assert 0.29 <= thresholds["P2"] <= 0.36
    assert _measure(cases, 1 / 6, "P2")[0] > 1e-2
    assert thresholds["P2"] < thresholds["P1"]


@pytest.mark.parametrize("r", [1 / 3, 1.0, 10.0])
def test_p2p1_monotone_above_the_triangle_threshold(cases, r):
    assert _monotone(cases, r, "P2"), _measure(cases, r, "P2")


@pytest.mark.parametrize("r", R_ALL)
def test_stabilised_p1p1_monotone_for_every_dt(cases, r):
    over, rise = _measure(cases, r, stab=1.0)
    # measured ≤ 7e-5 p0 (overshoot) for every r: 1e-4 is ten times tighter than TOL
    assert over <= 1e-4
    assert rise <= 1e-4


def test_half_factor_is_the_1d_aguilar_beta(cases):
    """β = 0.5·(√2h)²/(4(λ+2μ)) = h²/(4(λ+2μ)) adds the diffusion κΔt of r = 1/4: as Δt → 0
    the stabilised scheme's overshoot equals that of plain P1-P1 at r = 1/4 (4.3 % both)."""
    stab_small_dt = _measure(cases, 1e-4, stab=0.5)[0]
    p1_quarter = _measure(cases, 0.25)[0]
    assert stab_small_dt == pytest.approx(p1_quarter, abs=2e-3)

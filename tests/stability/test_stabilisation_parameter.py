r"""The fixed-stress stabilisation L: its scale on intact rock, and a damaged band.

Two set-ups from :mod:`conftest` (one step from rest, P1-P1, plain iteration unless noted):

* **intact footing** (physics.md §4.3): L = s·α²/K_2D with K_2D = λ+μ (``bulk_modulus="2d"``,
  the modulus of the theory's lower bound s ≥ 1/2), S·μ = 0.01, κμΔt/H² = 1e-3;
* **damaged band** (``tests/coupler/test_damaged_band.py``): stiffness ρ0·C, α_f = 1 inside,
  α_r = 0.8 outside, S·μ = 0.01, κ_rμΔt = 1e-4, L from the default K_3D. *Global* L is one
  value from the intact rock, α_r²/K_3D, everywhere; *cell-wise* L is α(x)²/(ρ(x)K_3D).

Why: an L below the local α²/(2K_dr) lets the flow overshoot the strain the mechanics will
return (ρ ≈ |L − α²/K_eff|/L > 1). In the band K_dr is ρ0K, so the intact-rock L is ρ0⁻¹
times too small there and the split diverges; the cell-wise L respects the bound in every
cell and converges, slowly because the soft band is confined by stiff rock. Anderson
acceleration AA(5) removes the few slow or unstable modes — when they are few: with k_f ≫ k_r
the band pressure is nearly uniform (one mode), with k_f = k_r it is not.
"""

from __future__ import annotations

import pytest

MAX_IT = 1000


def _footing(cases, scale, acceleration="none"):
    sim, dt = cases.footing(scale=scale, storage_mu=0.01, kappa_dt=1e-3,
                            coupling=cases.plain(acceleration=acceleration, rel_tol=1e-8, max_iterations=400))
    return cases.run_one_step(sim, dt)


def _band(cases, rho0, stabilisation, acceleration="none", k_contrast=1e3):
    coupling = cases.plain(acceleration=acceleration, rel_tol=1e-8, max_iterations=MAX_IT)
    sim = cases.damaged_band(rho0=rho0, stabilisation=stabilisation, k_contrast=k_contrast, coupling=coupling)
    return cases.run_one_step(sim, cases.BAND["dt"])


@pytest.fixture(scope="module")
def footing_scan(cases):
    return {s: _footing(cases, s) for s in (0.1, 0.25, 0.5, 0.6, 0.75, 1.0, 1.5)}


# -- intact rock ---------------------------------------------------------------------------
@pytest.mark.parametrize("scale", [0.5, 0.6, 0.75, 1.0, 1.5])
def test_intact_L_at_or_above_half_converges(footing_scan, scale):
    o = footing_scan[scale]
    assert o.converged, f"s={scale}: {o.iterations} it., ρ = {o.contraction:.3f}"
    # measured ρ = 0.68 / 0.45 / 0.28 / 0.46 / 0.63 (physics.md P2-P1: 0.686 / 0.454 /
    # 0.276 / 0.451 / –); the bound s = 1/2 is the slowest of these, still well below 1
    assert o.contraction < 0.75


@pytest.mark.parametrize("scale", [0.1, 0.25])
def test_intact_L_below_lower_bound_diverges(footing_scan, scale):
    o = footing_scan[scale]
    assert not o.converged
    assert o.diverged
    # measured ρ = 4.5 and 1.9; s = 0.4 is marginal here (ρ = 1.005, no convergence in 400)
    assert o.contraction > 1.5


def test_intact_optimum_lies_between_bound_and_classical_L(footing_scan):
    """physics.md §4.3: the optimum is ≈ 0.6–0.75·α²/K_2D for ν = 0.25, below the classical 1."""
    rho = {s: o.contraction for s, o in footing_scan.items() if o.converged}
    best = min(rho, key=rho.get)
    assert 0.6 <= best <= 0.75, rho
    assert rho[0.75] < 0.7 * rho[1.0]  # measured 0.28 against 0.46


@pytest.mark.parametrize("scale", [0.1, 0.25, 0.4])
def test_anderson_restores_convergence_below_the_bound(cases, scale):
    o = _footing(cases, scale, acceleration="anderson")
    # AA(5): measured 37 / 17 / 13 iterations where the plain split diverges (0.1, 0.25)
    # or stalls (0.4); the cap of 400 would take a contraction of 0.955 per iteration
    assert o.converged, f"s={scale}: {o.iterations} it."
    assert o.iterations < 100


# -- damaged band --------------------------------------------------------------------------
@pytest.mark.parametrize("rho0", [1e-2, 1e-3])
def test_global_L_from_intact_rock_diverges_in_the_band(cases, rho0):
    o = _band(cases, rho0, "global")
    assert not o.converged
    assert o.diverged
    # amplification per iteration, measured 5.3 (ρ0 = 1e-2) and 6.0 (1e-3) with k_f = 1e3 k_r
    # (physics.md, k_f = k_r, h = 1/32: 27 and 264)
    assert o.contraction > 3.0


def test_global_L_amplification_grows_as_the_band_softens(cases):
    # with k_f = k_r nothing drains the band within the step: measured 17 → 178
    a2, a3 = (_band(cases, r, "global", k_contrast=1.0).contraction for r in (1e-2, 1e-3))
    assert a3 > 5 * a2 > 50


@pytest.mark.parametrize(("rho0", "max_rho"), [(1e-1, 0.8), (1e-2, 0.97)])
def test_cellwise_L_converges_in_the_band(cases, rho0, max_rho):
    o = _band(cases, rho0, "cellwise")
    assert o.converged, f"ρ0={rho0}: {o.iterations} it., ρ = {o.contraction:.4f}"
    # a contraction, but a slow one: measured ρ = 0.73 (53 it.) and 0.950 (284 it.);
    # ρ0 = 1e-3 needs ~3700 plain iterations (ρ = 0.9945), so it is left to Anderson
    assert o.contraction < max_rho


@pytest.mark.parametrize("rho0", [1e-2, 1e-3])
@pytest.mark.parametrize("k_contrast", [1e3, 1e4])
def test_anderson_rescues_global_L_when_the_band_is_permeable(cases, rho0, k_contrast):
    o = _band(cases, rho0, "global", acceleration="anderson", k_contrast=k_contrast)
    # measured 15–29 iterations with AA(5): the band's one (nearly uniform) unstable mode
    # is what AA removes
    assert o.converged, f"{o.iterations} it."
    assert o.iterations < 60


def test_anderson_cannot_rescue_global_L_when_k_f_equals_k_r(cases):
    """The limit of the rescue (physics.md §4.3): without fast band drainage the unstable
    modes are many (one per band cell, roughly) and AA(5) cannot remove them all."""
    o = _band(cases, 1e-2, "global", acceleration="anderson", k_contrast=1.0)
    assert not o.converged


@pytest.mark.parametrize("rho0", [1e-2, 1e-3])
def test_anderson_speeds_up_cellwise_L(cases, rho0):
    o = _band(cases, rho0, "cellwise", acceleration="anderson")
    assert o.converged
    # measured 21 and 27 iterations (plain: 284 and ~3700)
    assert o.iterations < 60

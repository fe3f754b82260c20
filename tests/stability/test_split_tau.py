r"""Sequential splits against the coupling strength τ = α²M/K_dr (Kim, Tchelepi & Juanes 2011).

Set-up: the Terzaghi column of :func:`conftest.column` (20 cells high, one wide, rollers:
uniaxial strain), one step from rest with κMΔt/H² = 1e-3, *plain* iteration (no
acceleration, no relaxation), α = 1 and M = τ·K_dr. Both element pairs are run: P1-P1 and
P2-P1 (in-process the P2 mechanics hands the flow the cell-mean strain).

**K_dr = λ + 2μ (oedometric).** In uniaxial strain a pressure change δp gives the volumetric
strain α δp/(λ+2μ), so the constrained modulus is the drained stiffness of Kim et al.'s 1D
analysis. With the plane-strain K_2D = λ+μ instead (``BiotConstants.tau``), every τ below
is 1.5× larger (ν = 0.25) and the drained threshold would sit at τ_2D = 1.5: a statement
about which modulus applies, not about the schemes.

Von Neumann analysis of the column (error modes e^{ikz}, s_k = κMΔt k²):

* drained, fixed-strain: ρ = τ/(1 + s_k), largest for the smoothest mode, so ρ → τ as
  κMΔt/H² → 0: converge iff τ < 1;
* undrained: ρ = τ s_k/((1+τ)(1+s_k)) < τ/(1+τ) (the Mikelić–Wheeler bound): always < 1;
* fixed-stress with L = α²/K (the component's default K = K_3D = λ + 2μ/3):
  ρ = τ(K_v/K − 1)/(1 + τK_v/K + s_k) < 1 − K/K_v = 4/9: always < 1; 0 with the
  oedometric L = α²/K_v.

The contraction factor is read from the residual history (:func:`conftest.contraction_factor`).
"""

from __future__ import annotations

import pytest

from components.flow import FlowParams

TAUS = (0.1, 0.5, 0.9, 1.5, 5.0, 50.0)
SCHEMES = ("drained", "fixed_strain", "undrained", "fixed_stress")
ELEMENTS = ("P1", "P2")
#: κMΔt/H²: small, so that the smoothest mode has s_1 = (π/2)²·1e-3 ≈ 2.5e-3
SPLIT_DT = 1e-3
#: rel. tolerance that counts as "converged"; the cap is far above the slowest converging
#: case (undrained, τ = 50: ρ ≈ 0.975 → ~530 iterations)
REL_TOL, MAX_IT = 1e-8, 2000


def _step(cases, element: str, scheme: str, tau: float, bulk_modulus: str = "3d"):
    m = tau * cases.K_V  # α = 1
    sim = cases.column(biot_modulus=m, element=element,
                       coupling=cases.plain(scheme, rel_tol=REL_TOL, max_iterations=MAX_IT),
                       flow=FlowParams(drained=("top",), bulk_modulus=bulk_modulus))
    return cases.run_one_step(sim, SPLIT_DT / (cases.KAPPA * m))


@pytest.fixture(scope="module")
def outcomes(cases):
    return {(e, s, t): _step(cases, e, s, t) for e in ELEMENTS for s in SCHEMES for t in TAUS}


def _cases(schemes, keep):
    out = [(e, s, t) for e in ELEMENTS for s in schemes for t in TAUS if keep(t)]
    return pytest.mark.parametrize(("element", "scheme", "tau"), out,
                                   ids=[f"{e}-{s}-tau{t:g}" for e, s, t in out])


@_cases(("drained", "fixed_strain"), lambda t: t < 1)
def test_drained_and_fixed_strain_converge_below_one(outcomes, element, scheme, tau):
    o = outcomes[element, scheme, tau]
    assert o.converged, f"τ={tau}: {o.iterations} iterations, ρ = {o.contraction:.4f}"
    # ρ = τ/(1 + s_1) with s_1 ≈ 2.5e-3; measured 0.0993, 0.498, 0.897 for both pairs.
    # 2 % leaves room for the slow approach to the asymptote within the 10-ratio window.
    assert o.contraction == pytest.approx(tau, rel=0.02)


@_cases(("drained", "fixed_strain"), lambda t: t > 1)
def test_drained_and_fixed_strain_diverge_above_one(outcomes, element, scheme, tau):
    o = outcomes[element, scheme, tau]
    assert not o.converged, f"τ={tau}: converged in {o.iterations} iterations"
    assert o.diverged
    # the residual grows by ρ ≈ τ per iteration (the same formula as below one): measured
    # 1.495, 4.97, 49.6 — divergence, not stagnation, so these splits are unusable for τ > 1
    assert o.contraction > 1.0
    assert o.contraction == pytest.approx(tau, rel=0.02)


@_cases(("undrained",), lambda t: True)
def test_undrained_converges_for_every_tau(outcomes, element, scheme, tau):
    o = outcomes[element, scheme, tau]
    assert o.converged, f"τ={tau}: {o.iterations} iterations, ρ = {o.contraction:.4f}"
    # below the bound τ/(1+τ), approached from below by the short modes (s_k ≫ 1);
    # measured 0.066…0.979; 0.01 absorbs the window estimate of a still-rising ratio
    assert o.contraction < min(tau / (1 + tau) + 0.01, 1.0)


@_cases(("fixed_stress",), lambda t: True)
def test_fixed_stress_converges_for_every_tau(cases, outcomes, element, scheme, tau):
    o = outcomes[element, scheme, tau]
    assert o.converged, f"τ={tau}: {o.iterations} iterations, ρ = {o.contraction:.4f}"
    assert o.contraction < 1.0
    k_ratio = cases.K_V / cases.K_3D  # 9/5 for ν = 0.25
    smooth = tau * (k_ratio - 1) / (1 + tau * k_ratio)
    if element == "P1" and tau > 5:
        # P1-P1 at strong coupling: the asymptotic rate is set by the pressure modes the P1
        # displacement cannot see (the inf-sup defect), ρ ≈ L/(L + 1/M + κΔt k²) for short
        # k — measured 0.83 at τ = 50 against 0.44 for the smooth mode. Still a contraction.
        assert o.contraction > smooth
        return
    # von Neumann value of the smooth mode (s_1 lowers it by < 1 %); measured within 0.5 %
    # for every τ (P2-P1) and τ ≤ 5 (P1-P1): 3 % still catches a wrong K_dr (≥ 20 % off)
    assert o.contraction == pytest.approx(smooth, rel=0.03)
    assert o.contraction < 1 - 1 / k_ratio


@pytest.mark.parametrize("element", ELEMENTS)
def test_undrained_rate_degrades_with_tau(outcomes, element):
    """Kim et al.: the undrained split is unconditionally stable but slows down as τ grows."""
    rhos = [outcomes[element, "undrained", t].contraction for t in TAUS]
    its = [outcomes[element, "undrained", t].iterations for t in TAUS]
    assert rhos == sorted(rhos), rhos
    assert its == sorted(its), its


@pytest.mark.parametrize("tau", TAUS)
def test_oedometric_L_is_nearly_exact_in_uniaxial_strain(cases, tau):
    """L = α²/(λ+2μ) is the drained stiffness of the column, so the fixed-stress split of the
    inf-sup-stable pair converges almost at once (measured ρ ≤ 0.019, ≤ 7 iterations) for
    every τ; the default L = α²/K_3D needs 9–24 iterations on the same column."""
    o = _step(cases, "P2", "fixed_stress", tau, bulk_modulus="oedometric")
    assert o.converged
    assert o.contraction < 0.05
    assert o.iterations <= 8, o.iterations

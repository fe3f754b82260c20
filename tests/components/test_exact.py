"""Tests of the analytical reference solutions in ``components.exact``.

Reference numbers come from ``shared/reference/physics.md`` (§2, §3). Where a tolerance is
"half a unit in the last printed digit", it is the rounding error of the printed value and
nothing more: the code reproduces every printed digit.
"""

import doctest
import math

import numpy as np
import pytest
from scipy.integrate import quad

from components import exact
from components.exact import (
    BiotConstants,
    griffith_critical_pressure,
    inclined_crack_critical_pressure,
    inclined_crack_tractions,
    kgd_toughness_length,
    kgd_toughness_opening,
    kgd_toughness_pressure,
    mandel_degree_of_consolidation,
    mandel_displacement_x,
    mandel_displacement_z,
    mandel_initial_pressure,
    mandel_plate_displacement,
    mandel_pressure,
    mandel_roots,
    mandel_sigma_zz,
    max_hoop_stress_kink_angle,
    plane_strain_modulus,
    sneddon_critical_volume,
    sneddon_opening,
    sneddon_stress_intensity,
    sneddon_volume,
    sneddon_volume_controlled,
    terzaghi_degree_of_consolidation,
    terzaghi_displacement,
    terzaghi_initial_pressure,
    terzaghi_pressure,
    terzaghi_settlement,
)

# Relative tolerance for algebraic identities evaluated in double precision: a few tens of
# roundings of O(1) quantities.
ROUNDOFF = 1e-12


@pytest.fixture(scope="module")
def mww() -> BiotConstants:
    """Mandel set of Mikelić, Wang & Wheeler (2014), as in PorePy (physics.md §3.3)."""
    return BiotConstants(lam=1.65e9, mu=2.475e9, alpha=1.0, biot_modulus=1.0 / 6.0606e-11,
                         permeability=9.869e-14, viscosity=1e-3)


@pytest.fixture(scope="module")
def unit() -> BiotConstants:
    """Incompressible unit material: c_v = 3, p0 = σ0."""
    return BiotConstants(lam=1.0, mu=1.0, alpha=1.0, biot_modulus=math.inf,
                         permeability=1.0, viscosity=1.0)


@pytest.fixture(scope="module")
def compressible() -> BiotConstants:
    """α < 1 and finite M, where B, ν_u and γ_l formulas that assume α = 1 would differ."""
    return BiotConstants(lam=2e9, mu=3e9, alpha=0.7, biot_modulus=5e9,
                         permeability=1e-15, viscosity=1e-3)


MANDEL = {"a": 100.0, "force": 6e8}


# ------------------------------------------------------------------------------------------
# Module conventions
# ------------------------------------------------------------------------------------------


def test_doctests_run_and_pass():
    result = doctest.testmod(exact, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0
    assert result.attempted > 0


@pytest.mark.parametrize("name", exact.__all__)
def test_every_public_callable_has_a_doctest(name):
    docstring = getattr(exact, name).__doc__ or ""
    assert "Examples" in docstring
    assert ">>>" in docstring


# ------------------------------------------------------------------------------------------
# Biot constants
# ------------------------------------------------------------------------------------------


def test_mandel_constants_match_physics_md(mww):
    # Each tolerance is half a unit in the last digit physics.md §3.3 prints.
    # (noqa: ruff reads the upper-case attributes K, B, E as constants.)
    assert mww.K == pytest.approx(3.30e9, abs=5e6)  # noqa: SIM300
    assert mww.K_u == pytest.approx(1.98e10, abs=5e7)
    assert mww.nu == pytest.approx(0.200000, abs=5e-7)
    assert mww.nu_u == pytest.approx(0.440000, abs=5e-7)
    assert mww.B == pytest.approx(0.833333, abs=5e-7)  # noqa: SIM300
    assert mww.c == pytest.approx(0.465253, abs=5e-7)
    assert mandel_initial_pressure(consts=mww, **MANDEL) == pytest.approx(2.400e6, abs=500.0)


def test_alternative_formulas_agree_for_alpha_below_one(compressible):
    c = compressible
    nu, nu_u, b, alpha = c.nu, c.nu_u, c.B, c.alpha
    # Cheng-Detournay forms in (B, ν, ν_u); exact identities, so round-off only.
    c_from_b = 2 * c.kappa * b**2 * c.mu * (1 - nu) * (1 + nu_u) ** 2 / (
        9 * (1 - nu_u) * (nu_u - nu)
    )
    assert c.c == pytest.approx(c_from_b, rel=ROUNDOFF)
    assert c.gamma_l == pytest.approx(b * (1 + nu_u) / (3 * (1 - nu_u)), rel=ROUNDOFF)
    x = alpha * b * (1 - 2 * nu)
    assert nu_u == pytest.approx((3 * nu + x) / (3 - x), rel=ROUNDOFF)
    assert c.K_u == pytest.approx(c.K / (1 - alpha * b), rel=ROUNDOFF)


def test_incompressible_limits_are_the_limits_of_large_m():
    kwargs = {"lam": 2e9, "mu": 3e9, "alpha": 0.8, "permeability": 1e-15, "viscosity": 1e-3}
    inf = BiotConstants(biot_modulus=math.inf, **kwargs)
    big = BiotConstants(biot_modulus=1e30, **kwargs)
    # α/α² against 1/α: one rounding apart.
    assert inf.B == pytest.approx(1.0 / 0.8, rel=ROUNDOFF)  # noqa: SIM300
    assert inf.gamma_l == pytest.approx(1.0 / 0.8, rel=ROUNDOFF)
    assert inf.nu_u == 0.5
    assert math.isinf(inf.K_u)
    assert math.isinf(inf.tau)
    assert inf.c_v == pytest.approx(inf.kappa * inf.K_v / 0.8**2, rel=ROUNDOFF)
    # M = 1e30 Pa departs from the limit by O(K/M) = 1e-20: only round-off remains.
    for name in ("B", "gamma_l", "nu_u", "c_v"):
        assert getattr(big, name) == pytest.approx(getattr(inf, name), rel=ROUNDOFF), name


def test_from_e_nu_round_trips():
    c = BiotConstants.from_E_nu(13e9, 0.2, alpha=0.9, biot_modulus=1e10,
                                permeability=1e-15, viscosity=1e-3)
    # E and ν are recomputed from (λ, μ): round-off only.
    assert c.E == pytest.approx(13e9, rel=ROUNDOFF)  # noqa: SIM300
    assert c.nu == pytest.approx(0.2, rel=ROUNDOFF)
    assert c.K_2d == pytest.approx(c.lam + c.mu, rel=ROUNDOFF)
    assert c.tau == pytest.approx(0.81 * 1e10 / c.K_2d, rel=ROUNDOFF)


@pytest.mark.parametrize(
    "overrides",
    [{"mu": 0.0}, {"alpha": 1.5}, {"alpha": -0.1}, {"biot_modulus": 0.0},
     {"alpha": 0.0, "biot_modulus": math.inf}, {"permeability": 0.0}, {"viscosity": -1.0},
     {"lam": -1.0}],
    ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()),
)
def test_invalid_constants_are_rejected(overrides):
    kwargs = {"lam": 1.0, "mu": 1.0, "alpha": 1.0, "biot_modulus": 1.0,
              "permeability": 1.0, "viscosity": 1.0} | overrides
    with pytest.raises(ValueError, match=r"must|need|undefined"):
        BiotConstants(**kwargs)


# ------------------------------------------------------------------------------------------
# Terzaghi
# ------------------------------------------------------------------------------------------

# physics.md §3.2: T_v -> (p/p0 at ζ/H = 0.1, 0.25, 0.5, 1.0; U), ζ = distance from the top.
TERZAGHI_TABLE = {
    0.01: (0.52050, 0.92290, 0.99959, 1.00000, 0.11284),
    0.05: (0.24817, 0.57080, 0.88615, 0.99687, 0.25231),
    0.1: (0.17692, 0.42376, 0.73565, 0.94931, 0.35682),
    0.2: (0.12387, 0.30208, 0.55318, 0.77231, 0.50409),
    0.5: (0.05801, 0.14190, 0.26219, 0.37078, 0.76395),
    1.0: (0.01689, 0.04132, 0.07635, 0.10798, 0.93126),
}


@pytest.mark.parametrize("tv", list(TERZAGHI_TABLE), ids=lambda tv: f"Tv={tv}")
def test_terzaghi_table(tv, unit):
    *p_ref, u_ref = TERZAGHI_TABLE[tv]
    zeta = np.array([0.1, 0.25, 0.5, 1.0])
    p = terzaghi_pressure(1.0 - zeta, tv / unit.c_v, height=1.0, load=1.0, consts=unit)
    # The table is printed to 5 decimals (rounding <= 5e-6); 1e-5 is two half-units, far
    # below the 1e-3 that a wrong term, sign or argument produces.
    np.testing.assert_allclose(p, p_ref, rtol=0, atol=1e-5)
    assert terzaghi_degree_of_consolidation(tv) == pytest.approx(u_ref, abs=1e-5)


@pytest.mark.parametrize("tv", [1e-10, 1e-6, 1e-3, 0.01, 0.05])
def test_terzaghi_early_time_degree_of_consolidation(tv):
    # U - 2√(T_v/π) = 4√T_v Σ_{n>=1} (-1)^n ierfc(n/√T_v), whose size is below 1e-10 for
    # T_v <= 0.05 (ierfc(4.47) = 4e-11): the relation is exact to 1e-9 relative here.
    assert terzaghi_degree_of_consolidation(tv) == pytest.approx(
        2.0 * math.sqrt(tv / math.pi), rel=1e-9
    )
    # At T_v = 0.2 the table of physics.md shows the correction: 0.50409 against 0.50463.


def test_terzaghi_initial_and_final_states(compressible):
    h, load = 2.0, 3e6
    kw = {"height": h, "load": load, "consts": compressible}
    z = np.linspace(0.0, h, 9)
    p = terzaghi_pressure(z, 0.0, **kw)
    p0 = terzaghi_initial_pressure(load=load, consts=compressible)
    assert p0 == compressible.gamma_l * load
    np.testing.assert_array_equal(p[:-1], p0)
    assert p[-1] == 0.0
    late = 1e3 * h**2 / compressible.c_v  # exp(-π² 1000/4): fully drained
    # Below the drained limit by exp(-2467): zero up to round-off of the O(p0) series terms.
    np.testing.assert_allclose(terzaghi_pressure(z, late, **kw), 0.0, atol=1e-12 * p0)
    kv, kvu = compressible.K_v, compressible.K_vu
    # Closed forms of §3.2 evaluated differently: round-off only.
    assert terzaghi_settlement(0.0, **kw) == pytest.approx(load * h / kvu, rel=ROUNDOFF)
    assert terzaghi_settlement(late, **kw) == pytest.approx(load * h / kv, rel=ROUNDOFF)
    np.testing.assert_allclose(terzaghi_displacement(z, 0.0, **kw), -load * z / kvu,
                               rtol=ROUNDOFF)


def test_terzaghi_porepy_consolidation_coefficient():
    c = BiotConstants(lam=1.65e9, mu=1.475e9, alpha=1.0, biot_modulus=math.inf,
                      permeability=9.86e-14, viscosity=1e-3)
    # physics.md prints c_v = 0.4536 m²/s: half a unit in the last digit.
    assert c.c_v == pytest.approx(0.4536, abs=5e-5)


@pytest.mark.parametrize("tv", [1e-3, 0.01, 0.05, 0.1, 0.3])
def test_terzaghi_image_series_equals_fourier_series(tv, unit):
    """n_terms = 1 forces the short-time erfc series; 2000 Fourier terms are converged."""
    kw = {"height": 1.0, "load": 1.0, "consts": unit}
    z = np.linspace(0.0, 1.0, 21)
    t = tv / unit.c_v
    # Two exact representations of the same function: they differ by round-off of sums of
    # O(1) terms only.
    np.testing.assert_allclose(terzaghi_pressure(z, t, n_terms=1, **kw),
                               terzaghi_pressure(z, t, n_terms=2000, **kw), rtol=0, atol=1e-13)
    np.testing.assert_allclose(terzaghi_displacement(z, t, n_terms=1, **kw),
                               terzaghi_displacement(z, t, n_terms=2000, **kw),
                               rtol=0, atol=1e-13)
    assert terzaghi_degree_of_consolidation(tv, n_terms=1) == pytest.approx(
        terzaghi_degree_of_consolidation(tv, n_terms=2000), abs=1e-13
    )


@pytest.mark.parametrize("tv", [0.01, 0.1, 1.0, 3.0])
def test_terzaghi_series_converged_in_n_terms(tv, unit):
    kw = {"height": 1.0, "load": 1.0, "consts": unit}
    z = np.linspace(0.0, 0.95, 20)  # below the drained top, where p = 0 and rel is void
    t = tv / unit.c_v
    # Requirement of the brief: doubling n_terms from the default changes < 1e-10 relative.
    np.testing.assert_allclose(terzaghi_pressure(z, t, n_terms=400, **kw),
                               terzaghi_pressure(z, t, **kw), rtol=1e-10)
    assert terzaghi_degree_of_consolidation(tv, 400) == pytest.approx(
        terzaghi_degree_of_consolidation(tv), rel=1e-10
    )


@pytest.mark.parametrize("tv", [1e-4, 0.05, 0.5])
def test_terzaghi_displacement_satisfies_equilibrium(tv, compressible):
    """K_v ∂u_z/∂z - α p = -σ0 (uniform total stress), checked by central differences."""
    h, load = 2.0, 3e6
    kw = {"height": h, "load": load, "consts": compressible}
    t = tv * h**2 / compressible.c_v
    z = np.linspace(0.1, 1.9, 10)
    dz = 1e-5 * h
    strain = (terzaghi_displacement(z + dz, t, **kw) - terzaghi_displacement(z - dz, t, **kw))
    strain /= 2 * dz
    sigma = compressible.K_v * strain - compressible.alpha * terzaghi_pressure(z, t, **kw)
    # Central difference error (dz²/6)|u'''| plus round-off ~ eps·|u|/dz: both < 1e-6 σ0
    # for these T_v (the steepest profile, T_v = 1e-4, has a layer width √T_v H = 0.02 m).
    np.testing.assert_allclose(sigma, -load, rtol=1e-6)
    top = terzaghi_displacement(h, t, **kw)
    # Settlement formula of §3.2 against the integral of the pressure: round-off only.
    assert -top == pytest.approx(terzaghi_settlement(t, **kw), rel=ROUNDOFF)


def test_terzaghi_rejects_bad_input(unit):
    kw = {"height": 1.0, "load": 1.0, "consts": unit}
    with pytest.raises(ValueError, match="z must lie"):
        terzaghi_pressure(1.5, 1.0, **kw)
    with pytest.raises(ValueError, match="time"):
        terzaghi_pressure(0.5, -1.0, **kw)
    with pytest.raises(ValueError, match="n_terms"):
        terzaghi_pressure(0.5, 1.0, n_terms=0, **kw)


# ------------------------------------------------------------------------------------------
# Mandel
# ------------------------------------------------------------------------------------------


def test_mandel_roots(mww):
    roots = mandel_roots(mww.nu, mww.nu_u, 5)
    # physics.md §3.3 prints 6 decimals: half a unit in the last digit.
    np.testing.assert_allclose(roots, [1.352522, 4.647934, 7.815616, 10.968229, 14.115918],
                               rtol=0, atol=5e-7)
    many = mandel_roots(mww.nu, mww.nu_u, 500)
    slope = (1 - mww.nu) / (mww.nu_u - mww.nu)
    # A root found to round-off is off by δα ~ α eps, and |f'| ~ k α, so the residual of
    # f = sin α - k α cos α is ~ k α² eps (measured up to 0.6 k α² eps): allow 10x that.
    residual = np.sin(many) - slope * many * np.cos(many)
    assert np.all(np.abs(residual) < 10 * np.finfo(float).eps * slope * (1 + many**2))
    j = np.arange(500)
    assert np.all((many > j * np.pi) & (many < j * np.pi + np.pi / 2))


# physics.md §3.3: t -> p/p0 at x = (0, a/2, 0.9a).
MANDEL_TABLE = {
    25.0: (1.01165, 1.01165, 0.97331),
    50.0: (1.01654, 1.01654, 0.87260),
    500.0: (1.05379, 1.03289, 0.38282),
    5000.0: (0.87289, 0.63165, 0.14623),
}


@pytest.mark.parametrize("t", list(MANDEL_TABLE), ids=lambda t: f"t={t:g}s")
def test_mandel_pressure_table(t, mww):
    p0 = mandel_initial_pressure(consts=mww, **MANDEL)
    p = mandel_pressure(np.array([0.0, 50.0, 90.0]), t, consts=mww, **MANDEL)
    # The table is printed to 5 decimals of p/p0 (rounding <= 5e-6); 1e-5 is two
    # half-units, and far below the brief's 5e-4 bound.
    np.testing.assert_allclose(p / p0, MANDEL_TABLE[t], rtol=0, atol=1e-5)


@pytest.mark.parametrize(
    ("t", "expected"), [(0.0, -6.7879e-3), (25.0, -6.8670e-3), (math.inf, -9.6970e-3)],
    ids=["0+", "25s", "inf"],
)
def test_mandel_plate_displacement(t, expected, mww):
    uz = mandel_plate_displacement(t, b=10.0, consts=mww, **MANDEL)
    # Printed to 5 significant digits (rounding <= 5e-8 m); 1e-7 m is two half-units.
    assert uz == pytest.approx(expected, abs=1e-7)


@pytest.mark.parametrize("t", [1e-6, 1e-4, 1e-2])
def test_mandel_series_tend_to_the_undrained_state(t, mww):
    """The series at small t approach the closed-form t = 0+ values of §3.3."""
    x = np.array([10.0, 40.0, 70.0, 95.0])
    kw = {"consts": mww, **MANDEL}
    a, force, mu = MANDEL["a"], MANDEL["force"], mww.mu
    p0 = mandel_initial_pressure(**kw)
    # Outside the boundary layer at x = a the departure from the 0+ state grows like
    # √(c t/a²) (Mandel-Cryer rise; the measured factor is 0.34): bound it by √(c t/a²).
    bound = math.sqrt(mww.c * t / a**2)
    np.testing.assert_allclose(mandel_pressure(x, t, **kw), p0, rtol=bound)
    np.testing.assert_allclose(mandel_displacement_x(x, t, **kw),
                               force * mww.nu_u * x / (2 * mu * a), rtol=bound)
    np.testing.assert_allclose(mandel_sigma_zz(x, t, **kw), -force / a, rtol=bound)
    assert mandel_displacement_z(10.0, t, **kw) == pytest.approx(
        -force * (1 - mww.nu_u) * 10.0 / (2 * mu * a), rel=bound
    )


def test_mandel_drained_limit(mww):
    kw = {"consts": mww, **MANDEL}
    a, force, mu = MANDEL["a"], MANDEL["force"], mww.mu
    t = 1e3 * a**2 / mww.c  # slowest mode decays as exp(-1.35² 1000)
    x = np.linspace(0.0, a, 11)
    p0 = mandel_initial_pressure(**kw)
    # Modes decayed below exp(-1800): only round-off of the closed-form terms remains.
    np.testing.assert_allclose(mandel_pressure(x, t, **kw), 0.0, atol=ROUNDOFF * p0)
    np.testing.assert_allclose(mandel_displacement_x(x, t, **kw),
                               force * mww.nu * x / (2 * mu * a), rtol=ROUNDOFF)
    np.testing.assert_allclose(mandel_sigma_zz(x, t, **kw), -force / a, rtol=ROUNDOFF)
    assert mandel_degree_of_consolidation(t, a=a, consts=mww) == pytest.approx(1.0, rel=ROUNDOFF)
    assert mandel_degree_of_consolidation(0.0, a=a, consts=mww) == 0.0


@pytest.mark.parametrize("t", [1.0, 50.0, 500.0, 5000.0])
def test_mandel_plate_carries_the_force(t, mww):
    kw = {"consts": mww, **MANDEL}
    total, _ = quad(lambda x: mandel_sigma_zz(x, t, **kw), 0.0, MANDEL["a"], limit=200)
    # Equilibrium of the rigid plate is exact; quad on this smooth integrand is accurate to
    # ~1e-14 relative, so 1e-10 only leaves margin.
    assert total == pytest.approx(-MANDEL["force"], rel=1e-10)


def test_mandel_pressure_is_zero_at_the_drained_edge(mww):
    kw = {"consts": mww, **MANDEL}
    p0 = mandel_initial_pressure(**kw)
    edge = mandel_pressure(np.array([100.0, -100.0]), np.array([0.0, 50.0]), **kw)
    # cos(α_n) - cos(α_n) cancels exactly term by term; round-off only.
    np.testing.assert_allclose(edge, 0.0, atol=ROUNDOFF * p0)


@pytest.mark.parametrize("t", [25.0, 500.0, 5000.0])
def test_mandel_series_converged_in_n_terms(t, mww):
    kw = {"consts": mww, **MANDEL}
    x = np.linspace(0.0, 95.0, 20)
    # Requirement of the brief: doubling n_terms from the default changes < 1e-10 relative
    # (here c t/a² >= 1.2e-3; the omitted terms are below exp(-40)).
    for f in (mandel_pressure, mandel_displacement_x, mandel_sigma_zz):
        np.testing.assert_allclose(f(x, t, n_terms=400, **kw), f(x, t, **kw), rtol=1e-10)
    assert mandel_plate_displacement(t, b=10.0, n_terms=400, **kw) == pytest.approx(
        mandel_plate_displacement(t, b=10.0, **kw), rel=1e-10
    )


def test_mandel_raises_too_few_terms_itself(mww):
    """n_terms = 1 would truncate at t = 25 s; the series adds the terms it needs."""
    kw = {"consts": mww, **MANDEL}
    x = np.linspace(0.0, 100.0, 11)
    # Same converged sum up to summation-order round-off.
    np.testing.assert_allclose(mandel_pressure(x, 25.0, n_terms=1, **kw),
                               mandel_pressure(x, 25.0, **kw), rtol=ROUNDOFF, atol=1e-6)


def test_mandel_rejects_bad_input(mww):
    kw = {"consts": mww, **MANDEL}
    with pytest.raises(ValueError, match="x must lie"):
        mandel_pressure(101.0, 1.0, **kw)
    with pytest.raises(ValueError, match="time"):
        mandel_pressure(1.0, -1.0, **kw)
    with pytest.raises(ValueError, match="nu_u"):
        mandel_roots(0.3, 0.3, 3)
    with pytest.raises(ValueError, match="Mandel terms"):
        mandel_pressure(1.0, 1e-12, **kw)


# ------------------------------------------------------------------------------------------
# Sneddon / Griffith
# ------------------------------------------------------------------------------------------

SNEDDON = {"half_length": 0.4, "E": 13e9, "nu": 0.2}


def test_sneddon_volume_is_the_integral_of_the_opening():
    a, p = SNEDDON["half_length"], 1e6
    # x = a sin θ removes the square-root end points, so quad is exact to round-off.
    integral, _ = quad(
        lambda th: sneddon_opening(a * math.sin(th), pressure=p, **SNEDDON) * a * math.cos(th),
        -math.pi / 2, math.pi / 2,
    )
    assert integral == pytest.approx(sneddon_volume(pressure=p, **SNEDDON), rel=1e-12)
    assert sneddon_opening(0.41, pressure=p, **SNEDDON) == 0.0


def test_energy_release_rate_matches_stress_intensity():
    """G = -dΠ/d(2a) at fixed p, Π = -pV/2, equals K_I²/E'."""
    a, p = SNEDDON["half_length"], 1e6
    kw = {"pressure": p, "E": SNEDDON["E"], "nu": SNEDDON["nu"]}
    da = 1e-4 * a
    dv = sneddon_volume(half_length=a + da, **kw) - sneddon_volume(half_length=a - da, **kw)
    g = 0.5 * p * dv / (2 * da) / 2.0
    k1 = sneddon_stress_intensity(half_length=a, pressure=p)
    ep = plane_strain_modulus(SNEDDON["E"], SNEDDON["nu"])
    # V is quadratic in a, so the central difference is exact; round-off ~ eps·a/da = 2e-12.
    assert g == pytest.approx(k1**2 / ep, rel=1e-9)


# physics.md §2: (E, ν, G_c) -> (E' [GPa], K_Ic [MPa √m], p_c [MPa]) for a = 0.4 m.
GRIFFITH_TABLE = [
    (10e9, 0.2, 100.0, 10.417, 1.021, 0.910),
    (13e9, 0.2, 100.0, 13.542, 1.164, 1.038),
    (20e9, 0.25, 100.0, 21.333, 1.461, 1.303),
    (10e9, 0.25, 50.0, 10.667, 0.730, 0.651),
]


@pytest.mark.parametrize("row", GRIFFITH_TABLE, ids=lambda r: f"E={r[0]:.0e},nu={r[1]},Gc={r[2]}")
def test_griffith_table(row):
    e, nu, gc, ep_ref, k_ref, pc_ref = row
    pc = griffith_critical_pressure(half_length=0.4, E=e, nu=nu, fracture_energy=gc)
    ep = plane_strain_modulus(e, nu)
    # All printed to 3 decimals: half a unit in the last digit.
    assert ep / 1e9 == pytest.approx(ep_ref, abs=5e-4)
    assert math.sqrt(ep * gc) / 1e6 == pytest.approx(k_ref, abs=5e-4)
    assert pc / 1e6 == pytest.approx(pc_ref, abs=5e-4)
    # K_I(p_c) = K_Ic by construction: round-off only.
    k1 = sneddon_stress_intensity(half_length=0.4, pressure=pc)
    assert k1 == pytest.approx(math.sqrt(ep * gc), rel=ROUNDOFF)


def test_volume_controlled_growth():
    kw = {"initial_half_length": 0.1, "E": 1.0, "nu": 0.15, "fracture_energy": 1.0}
    gkw = {"E": 1.0, "nu": 0.15, "fracture_energy": 1.0}
    vc = sneddon_critical_volume(half_length=0.1, **gkw)
    pc = griffith_critical_pressure(half_length=0.1, **gkw)
    # Both branches meet at V_c and the growing branch stays at K_I = K_Ic while holding V:
    # algebraic identities, round-off only.
    p_lo, a_lo = sneddon_volume_controlled(vc * (1 - 1e-15), **kw)
    assert a_lo == 0.1  # below V_c the crack keeps its initial length
    p_hi, a_hi = sneddon_volume_controlled(vc, **kw)
    assert p_lo == pytest.approx(pc, rel=ROUNDOFF)
    assert p_hi == pytest.approx(pc, rel=ROUNDOFF)
    assert a_hi == pytest.approx(0.1, rel=ROUNDOFF)
    v = np.array([2.0, 5.0, 20.0]) * vc
    p, a = sneddon_volume_controlled(v, **kw)
    for vi, pi, ai in zip(v, p, a, strict=True):
        assert sneddon_volume(half_length=ai, pressure=pi, E=1.0, nu=0.15) == pytest.approx(
            vi, rel=ROUNDOFF
        )
        assert sneddon_stress_intensity(half_length=ai, pressure=pi) == pytest.approx(
            math.sqrt(plane_strain_modulus(1.0, 0.15)), rel=ROUNDOFF
        )


def test_inclined_crack_tractions_at_30_degrees():
    sn, tau = inclined_crack_tractions(sx=3e6, sy=7e6, angle_deg=30.0)
    # physics.md §2: σ_n = 0.25 S_x + 0.75 S_y exactly; τ = 0.433 (S_y - S_x), printed to
    # 3 decimals (half a unit: 5e-4 (S_y - S_x)).
    assert sn == pytest.approx(0.25 * 3e6 + 0.75 * 7e6, rel=ROUNDOFF)
    assert tau == pytest.approx(0.433 * 4e6, abs=5e-4 * 4e6)


@pytest.mark.parametrize(("sx", "sy"), [(2e6, 2e6), (0.0, 1e6), (1e6, 0.0), (3e6, 2.5e6)])
def test_inclined_crack_critical_pressure_meets_griffith(sx, sy):
    kw = {"half_length": 0.4, "E": 13e9, "nu": 0.2, "fracture_energy": 100.0}
    pc = inclined_crack_critical_pressure(sx=sx, sy=sy, angle_deg=30.0, **kw)
    sn, tau = inclined_crack_tractions(sx=sx, sy=sy, angle_deg=30.0)
    k1 = sneddon_stress_intensity(half_length=0.4, pressure=pc, normal_stress=sn)
    k2 = tau * math.sqrt(math.pi * 0.4)
    ep = plane_strain_modulus(13e9, 0.2)
    # (K_I² + K_II²)/E' = G_c is the defining relation: round-off only (a few 1e-16, times
    # the cancellation p_c - σ_n of at most a factor 10 here).
    assert (k1**2 + k2**2) / ep == pytest.approx(100.0, rel=1e-11)
    if sx == sy:
        assert pc == pytest.approx(sx + griffith_critical_pressure(**kw), rel=ROUNDOFF)


def test_inclined_crack_rejects_shear_dominated_case():
    with pytest.raises(ValueError, match="tau"):
        inclined_crack_critical_pressure(half_length=0.4, E=13e9, nu=0.2, fracture_energy=100.0,
                                         sx=0.0, sy=1e7, angle_deg=30.0)


def test_max_hoop_stress_kink_angle():
    k1 = np.array([1.0, 1.0, 1.0, 0.0, 0.3])
    k2 = np.array([0.0, 0.5, -2.0, 1.0, 1.0])
    theta = max_hoop_stress_kink_angle(k1, k2)
    # Root of K_I sin θ + K_II (3 cos θ - 1) = 0 (dσ_rθ = 0): round-off only.
    np.testing.assert_allclose(k1 * np.sin(theta) + k2 * (3 * np.cos(theta) - 1), 0.0,
                               atol=ROUNDOFF)
    # The root is the tensile maximum: hoop stress ∝ cos(θ/2)[K_I cos²(θ/2) - 1.5 K_II sin θ]
    # is larger there than anywhere on a fine grid (grid spacing 1e-4 rad, so 1e-7 margin).
    grid = np.linspace(-np.pi + 1e-6, np.pi - 1e-6, 60001)[:, None]
    hoop = np.cos(grid / 2) * (k1 * np.cos(grid / 2) ** 2 - 1.5 * k2 * np.sin(grid))
    at_root = np.cos(theta / 2) * (k1 * np.cos(theta / 2) ** 2 - 1.5 * k2 * np.sin(theta))
    assert np.all(at_root >= hoop.max(axis=0) - 1e-7)
    # Pure mode II: -arccos(1/3) = -70.53°, exact identity.
    assert theta[3] == pytest.approx(-math.acos(1.0 / 3.0), rel=ROUNDOFF)


# ------------------------------------------------------------------------------------------
# KGD, toughness-dominated
# ------------------------------------------------------------------------------------------

GEOS_KGD = {"E": 30e9, "nu": 0.25, "toughness": 1e6, "injection_rate": 1e-4}


@pytest.mark.parametrize("t", [1.0, 10.0, 100.0])
def test_kgd_toughness_matches_geos_formulas(t):
    ep = plane_strain_modulus(GEOS_KGD["E"], GEOS_KGD["nu"])
    k, q0, mu = GEOS_KGD["toughness"], GEOS_KGD["injection_rate"], 1e-6
    x = 256.0 / (3 * math.pi**2) * k**4 / (mu * q0 * ep**3)
    ell_geos = 0.9324 * x ** (-1 / 6) * (ep * q0**3 / (12 * mu)) ** (1 / 6) * t ** (2 / 3)
    ell = kgd_toughness_length(t, **GEOS_KGD)
    w0 = kgd_toughness_opening(t, **GEOS_KGD)
    p = kgd_toughness_pressure(t, **GEOS_KGD)
    # GEOS's 0.9324 is (8/π²)^(1/3) = 0.932424 rounded to 4 digits: half a unit is 5.4e-5
    # relative.
    assert ell == pytest.approx(ell_geos, rel=5.4e-5)
    # The two other GEOS relations carry exact constants (0.5, 0.125) and the viscosity
    # cancels: round-off only.
    assert w0**2 == pytest.approx(0.5 * x**0.5 * (12 * mu * q0 / ep) ** 0.5 * ell, rel=ROUNDOFF)
    assert w0 * p == pytest.approx(0.125 * x**0.5 * (12 * mu * q0 * ep) ** 0.5, rel=ROUNDOFF)
    # Mass balance: the Sneddon volume of the fracture is the injected Q0 t.
    volume = sneddon_volume(half_length=ell, pressure=p, E=GEOS_KGD["E"], nu=GEOS_KGD["nu"])
    assert volume == pytest.approx(q0 * t, rel=ROUNDOFF)


def test_kgd_pressure_rejects_t_zero():
    with pytest.raises(ValueError, match="t must be > 0"):
        kgd_toughness_pressure(0.0, **GEOS_KGD)

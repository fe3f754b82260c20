"""Tests of topology.controller: β bisection, irreversibility, inner loop, state, coupled path."""

from __future__ import annotations

import doctest
import itertools
import math
import warnings

import numpy as np
import pytest

import topology.controller as tc
from components.mechanics import MechanicsSolver
from coupler.schedule import WellSchedule
from topology import (
    TopologySettings,
    build_controller,
    select_beta,
    topological_derivative_cells,
)
from topology.derivative import topological_derivative_energy, topological_derivative_prestress
from topology.griffith import CrackCase, pressurized_crack

# a small, coarse pressurised crack: fast, and it propagates
SMALL = CrackCase(a=0.2, delta=0.05, domain_factor=10)


def test_doctests():
    assert doctest.testmod(tc, raise_on_error=False).failed == 0


# --- β bisection ---------------------------------------------------------------------------------
def best_threshold_area(td, areas, target):
    """Brute force: the largest area of a threshold set {td ≤ τ} ∩ {td < 0} that is ≤ target."""
    neg = np.flatnonzero(td < 0)
    best = 0.0
    for tau in np.unique(td[neg]):
        a = areas[neg][td[neg] <= tau].sum()
        if a <= target:
            best = max(best, a)
    return best


@pytest.mark.parametrize("seed", range(20))
def test_beta_bisection_is_as_close_as_possible_to_the_bound(seed):
    rng = np.random.default_rng(seed)
    n = 200
    td = rng.normal(0.0, 1.0, n)
    td[rng.random(n) < 0.1] = np.inf  # damaged cells
    areas = rng.uniform(0.5, 1.5, n)
    target = rng.uniform(1.0, 30.0)
    beta, mask = select_beta(td, areas, target)
    assert 0.0 <= beta <= 1.0
    area = areas[mask].sum()
    if area > target:  # only allowed when the minimum cell alone exceeds the bound
        assert beta == 0.0
        assert mask.sum() == 1
        assert areas[mask][0] > target
    else:
        assert area == pytest.approx(best_threshold_area(td, areas, target), rel=1e-12)
    # ω^β is a threshold set of ω* = {td < 0}: every selected cell is more negative than any other
    assert np.all(td[mask] < 0)
    if mask.any() and (~mask & (td < 0)).any():
        assert td[mask].max() < td[~mask & (td < 0)].min()
    dmin = td[td < 0].min()
    assert np.all(td[mask] <= (1 - beta) * dmin + 1e-12)


def test_beta_is_one_when_everything_fits():
    beta, mask = select_beta(np.array([-1.0, -2.0, 3.0]), np.ones(3), 5.0)
    assert beta == 1.0
    assert mask.tolist() == [True, True, False]


def test_beta_without_negative_cells():
    beta, mask = select_beta(np.array([1.0, np.inf]), np.ones(2), 5.0)
    assert beta == 0.0
    assert not mask.any()


# --- the TD per cell -----------------------------------------------------------------------------
def test_cell_derivative_matches_the_checked_formulas():
    rng = np.random.default_rng(3)
    e = rng.normal(0, 1e-3, (30, 3))
    p = rng.normal(0, 1e6, 30)
    lam, mu, alpha, alpha_f, rho0 = 4e9, 3e9, 0.6, 1.0, 1e-4
    got = topological_derivative_cells(e, p, lam=lam, mu=mu, alpha=alpha, alpha_f=alpha_f, rho0=rho0)
    ref = topological_derivative_energy(e, p, lam=lam, mu=mu, alpha=alpha, gamma=rho0, gamma_alpha=alpha_f / alpha)
    np.testing.assert_allclose(got, ref, rtol=1e-12)
    # in-situ stress shed by the inclusion (ζ = ρ0), without pore pressure: §1.3b with s0, ζ = ρ0
    s0 = np.array([-2e6, -5e6, 1e6, -3e6])
    got = topological_derivative_cells(e, 0 * p, lam=lam, mu=mu, alpha=alpha, alpha_f=alpha_f, rho0=rho0,
                                       insitu_stress=s0, prestress_follows_damage=True)
    ref = topological_derivative_prestress(e, lam=lam, mu=mu, gamma=rho0, s0=s0[:3], zeta=rho0)
    np.testing.assert_allclose(got, ref, rtol=1e-12)
    # ζ = 1: the in-situ stress enters through the strain only
    got = topological_derivative_cells(e, 0 * p, lam=lam, mu=mu, alpha=alpha, alpha_f=alpha_f, rho0=rho0,
                                       insitu_stress=s0, prestress_follows_damage=False)
    ref = topological_derivative_energy(e, 0.0, lam=lam, mu=mu, alpha=alpha, gamma=rho0, gamma_alpha=1.0)
    np.testing.assert_allclose(got, ref, rtol=1e-12)


def test_settings_validation():
    with pytest.raises(ValueError, match=r"topology\.delta"):
        TopologySettings(fracture_energy=1.0, delta=0.0)
    with pytest.raises(ValueError, match=r"topology\.rho0"):
        TopologySettings(fracture_energy=1.0, delta=0.1, rho0=1.0)
    s = TopologySettings(fracture_energy=100.0, delta=0.05, inclusion_diameter=0.03, nucleation_fraction=0.5)
    assert s.nucleation_area == pytest.approx(0.5 * math.pi * 0.03**2 / 4)
    assert s.kappa == pytest.approx(tc.CALIBRATION_C * 100.0 / 0.05)


# --- propagation on the small quasi-static crack ---------------------------------------------------
@pytest.fixture(scope="module")
def grown():
    """Ramp past p_c, hold, unload: (controller, damage history, event counts)."""
    ctl = pressurized_crack(SMALL)
    sim = ctl.simulation
    history, counts = [ctl.damage.copy()], []
    lefm = SMALL.lefm
    for p in (0.6, 1.0, 1.19, 1.21, 1.23, 0.5, 0.0):  # p_c ≈ 1.17 p_LEFM at a = 4δ
        sim.schedule = WellSchedule(rate=100 * lefm, cap=p * lefm)
        sim.step(1.0)
        counts.append(len(ctl.after_step(sim)))
        history.append(ctl.damage.copy())
    return ctl, history, counts


def test_damage_is_irreversible(grown):
    _ctl, history, counts = grown
    for before, after in itertools.pairwise(history):
        assert np.all(after >= before)
    assert history[-1].sum() > history[0].sum()  # it did grow
    assert counts[-1] == counts[-2] == 0  # unloading nucleates nothing and heals nothing
    assert np.array_equal(history[-1], history[-3])


def test_inner_loop_ends_below_the_nucleation_area(grown):
    ctl, _, _ = grown
    td = ctl.topological_derivative()
    assert ctl.simulation.domain.areas[td < 0].sum() < ctl.settings.nucleation_area


def test_events_report_time_pressure_cells_area(grown):
    ctl, _, _ = grown
    assert ctl.events
    for ev in ctl.events:
        for side in (-1, 1):  # one inclusion per front (tip) per iteration
            part = np.sign(ev.centroids[:, 0]) == side
            area = ctl.simulation.domain.areas[ev.cells[part]].sum() if ev.n_cells == ctl.simulation.domain.n_cells \
                else ev.area
            assert area <= ctl.settings.nucleation_area * (1 + 1e-12) or part.sum() <= 1
        assert ev.pressure > 0
        assert ev.time > 0
        assert ev.min_td < 0
        d = ev.as_dict()
        assert set(d) >= {"time_s", "pressure_Pa", "area_m2", "n_cells_nucleated"}
    first = ctl.events[0]
    assert ctl.critical_pressure <= first.pressure
    assert ctl.nucleated_area == pytest.approx(sum(e.area for e in ctl.events), rel=1e-9)


def _two_fronts(ctl, strong: float, weak: float):
    """A synthetic D_T F with two separate parts of ω*, each alone larger than A_n: one around
    the +x tip at ``strong`` and one around the −x tip at ``weak`` (graded, so β is resolvable)."""
    c = ctl.simulation.domain.centroids
    areas = ctl.simulation.domain.areas
    td = np.ones(c.shape[0])
    for x0, level in ((SMALL.a + 0.1, strong), (-SMALL.a - 0.1, weak)):
        d = np.hypot(c[:, 0] - x0, c[:, 1])
        near = np.flatnonzero(d < 3 * SMALL.delta)
        assert areas[near].sum() > 4 * ctl.settings.nucleation_area  # each part alone reaches A_n
        td[near] = level * (2.0 - d[near] / (3 * SMALL.delta))  # most negative at the centre
    return td


@pytest.mark.parametrize("per_front", [True, False])
def test_selection_per_front_or_over_all_of_omega_star(grown, per_front):
    """per_front: one inclusion of ≤ A_n in each part of ω* that alone reaches A_n; otherwise seed
    eq. (44) over all of ω*: a part whose D_T F is 20× weaker than the global minimum gets nothing."""
    import dataclasses

    ctl, _, _ = grown
    saved = ctl.settings
    ctl.settings = dataclasses.replace(saved, per_front=per_front)
    try:
        td = _two_fronts(ctl, strong=-20.0, weak=-1.0)
        _beta, omega = ctl._select(td, td < 0)
    finally:
        ctl.settings = saved
    areas = ctl.simulation.domain.areas
    x = ctl.simulation.domain.centroids[:, 0]
    a_strong, a_weak = areas[omega & (x > 0)].sum(), areas[omega & (x < 0)].sum()
    an = ctl.settings.nucleation_area
    assert 0.5 * an < a_strong <= an * (1 + 1e-12)  # the bisection fills A_n to within a cell ring
    if per_front:
        assert 0.5 * an < a_weak <= an * (1 + 1e-12)
    else:
        assert a_weak == 0.0
        assert np.all(td[omega] < -1.0 * 2.0)  # a threshold set of the global minimum only


def test_frozen_pressure_resolve_matches_a_fresh_solve(grown):
    """After the inner loop the mechanics state equals a fresh solve with the final inputs."""
    ctl, _, _ = grown
    sim = ctl.simulation
    fresh = MechanicsSolver(sim.domain, sim.material, sim.mechanics_params)
    for k in ("stiffness_factor", "biot_alpha", "pressure"):
        fresh.set(k, sim.mechanics.get(k))
    fresh.setup(0.0)
    fresh.do_step(0.0, 1.0)
    np.testing.assert_allclose(sim.mechanics.get("strain"), fresh.get("strain"), rtol=1e-9, atol=1e-15)
    np.testing.assert_array_equal(sim.mechanics.get("stiffness_factor"), ctl.cell_inputs()["stiffness_factor"])


def test_state_round_trip_and_no_aliasing():
    ctl = pressurized_crack(SMALL)
    sim = ctl.simulation
    sim.schedule = WellSchedule(rate=100 * SMALL.lefm, cap=1.2 * SMALL.lefm)
    sim.step(1.0)
    ctl.after_step(sim)
    assert ctl.events
    assert ctl.capped_times == []
    st = ctl.get_state()
    dmg0, n_events = st.damage.copy(), len(st.events)
    # mutating the live controller does not change the snapshot
    ctl._damage[:] = True
    ctl.events.clear()
    assert np.array_equal(st.damage, dmg0)
    assert len(st.events) == n_events
    # mutating the snapshot after set_state does not change the controller
    ctl.set_state(st)
    st.damage[:] = False
    assert np.array_equal(ctl.damage > 0, dmg0)
    assert len(ctl.events) == n_events
    assert ctl.critical_pressure == pytest.approx(st.critical_pressure)
    # a restored controller continues exactly like the original
    twin = pressurized_crack(SMALL)
    twin.simulation.mechanics.set_state(sim.mechanics.get_state())
    twin.simulation.time = sim.time
    twin.set_state(ctl.get_state())
    for c in (ctl, twin):
        c.simulation.schedule = WellSchedule(rate=100 * SMALL.lefm, cap=1.23 * SMALL.lefm)
        c.simulation.step(1.0)
        c.after_step(c.simulation)
    assert np.array_equal(ctl.damage, twin.damage)
    small = pressurized_crack(CrackCase(a=0.2, delta=0.05, domain_factor=6))
    state = ctl.get_state()
    with pytest.raises(ValueError, match="cells"):
        small.set_state(state)


def test_max_inner_iterations_warns_and_records_the_unsettled_step():
    """A step whose inner loop stops at the cap with |ω*| ≥ A_n left did not settle (Algorithm 1's
    while loop did not end): besides the warning, its time goes into the controller's state and
    summary, so that a run reports it; a restored earlier state forgets it."""
    ctl = pressurized_crack(SMALL, max_inner_iterations=1)
    sim = ctl.simulation
    before = ctl.get_state()
    sim.schedule = WellSchedule(rate=100 * SMALL.lefm, cap=2.0 * SMALL.lefm)
    sim.step(1.0)
    with pytest.warns(RuntimeWarning, match="nucleations in one step"):
        ctl.after_step(sim)
    assert len(ctl.events) == 1
    assert ctl.capped_times == [sim.time]
    assert ctl.summary()["capped_steps"] == 1
    assert ctl.summary()["capped_times_s"] == [sim.time]
    after = ctl.get_state()
    ctl.set_state(before)
    assert ctl.capped_times == []
    assert ctl.summary()["capped_steps"] == 0
    ctl.set_state(after)
    assert ctl.capped_times == [sim.time]


# --- the coupled path -------------------------------------------------------------------------------
def test_coupled_path_updates_flow_consistently(coupled_crack):
    ctl, lefm = coupled_crack()
    sim0 = ctl.simulation
    sim = sim0
    # the fault was applied before the start: ρ, α, k written to both components
    np.testing.assert_array_equal(sim.flow.get("stiffness_factor"), ctl.cell_inputs()["stiffness_factor"])
    np.testing.assert_array_equal(sim.flow.get("permeability"), ctl.cell_inputs()["permeability"])
    events = []
    for _ in range(14):
        sim.step(1.0)
        p_before = sim.flow.get("pressure")
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            events += ctl.after_step(sim)
        sim = ctl.simulation
        # frozen pressure: the damage update does not touch the pressure
        np.testing.assert_array_equal(sim.flow.get("pressure"), p_before)
        # the flow's σ̄^n is the re-solved mechanics' σ̄ (flow/solver.py docstring)
        np.testing.assert_allclose(sim.flow.get("reference_mean_total_stress"),
                                   sim.mechanics.get("mean_total_stress"), rtol=1e-12, atol=1e-6)
        if events:
            break
    assert events, "no nucleation in the coupled run"
    assert ctl.critical_pressure is not None
    assert 0.5 * lefm < ctl.critical_pressure < 1.5 * lefm
    assert ctl.nucleation_time <= sim.time
    # the coupled run goes on after the damage update
    r = sim.step(1.0)
    assert r.converged


def test_build_controller_from_a_mapping_scene(coupled_crack):
    ctl0, _ = coupled_crack()
    sim = ctl0.simulation
    scene = {"topology": {"enabled": True, "fracture_energy": 50.0, "rho0": 1e-4, "alpha_f": 1.0,
                          "permeability_contrast": 1e4, "refinement": {"enabled": False}},
             "fault": {"center": (0.0, 0.0), "length": 0.4, "width": 0.05, "angle": 0.0}}
    ctl = build_controller(scene, sim)
    assert ctl is not None
    assert ctl.settings.delta == 0.05
    assert np.array_equal(ctl.damage > 0, ctl0.damage > 0)
    assert ctl.simulation is sim  # the fault was already applied: no rebuild
    assert build_controller({"topology": {"enabled": False}}, sim) is None

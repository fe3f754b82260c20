"""Contact-like damaged cells (topology/contact.py): a closed fault carries σ0, an open one sheds it.

Physics asserted on a pressurised straight fault (half-length a = 0.4 m, δ = 5 cm, h_tip = δ/4,
clamped 8 m block, E = 10 GPa, ν = 1/3, G_c = 100 J/m², quasi-static: the initial fault's
cells hold p̄, the matrix none) under an isotropic in-situ compression σ0:

* while p̄ < |σ0| the fault stays closed and nothing nucleates (LEFM: K_I = (p − |σ0|)√(πa) < 0);
* once p̄ > |σ0| it opens, and p_c − |σ0| equals the unstressed p_c of the same mesh;
* the same fault that keeps σ0 without the contact rule (ζ = 1, soft band) opens at the
  unstressed p_c < |σ0|, which is what the rule corrects (seed §6.2).

And in a saturated matrix (uniform pore pressure p, α_m = 0.75, the §6.2 setting where the fluid
has diffused around the fault): Terzaghi/LEFM superposition says σ0 acts only through the net
pressure (1 − α_m)p − |σ0| on the fault, so the fault opens at |σ0|/(1 − α_m) and
p_c(σ0) − |σ0|/(1 − α_m) = p_c(σ0 = 0). D_T for an inclusion that sheds σ0 like the open cells
(the rule's default) obeys it; seed eq. (39), whose inclusion keeps σ0, nucleates early.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import pytest

from components.materials import PoroMaterial
from components.mechanics import Fixed, MechanicsParams
from coupler.schedule import WellSchedule
from tests.topology.conftest import wet_clamped_fault
from topology import QuasiStaticSimulation, TopologyController, TopologySettings, fault_mask
from topology.contact import ContactRule, band_normals, effective_stress, max_principal, normal_component
from topology.griffith import crack_domain

A, DELTA, E, NU, GC = 0.4, 0.05, 10e9, 1.0 / 3.0, 100.0
ALPHA_M, ALPHA_F = 0.9, 1.0
SIGMA0 = 2e6  # |σ0| [Pa], about twice the unstressed p_c (≈ 1.0 MPa here)


@dataclass
class FaultPressure(QuasiStaticSimulation):
    """Quasi-static driver that pressurises the initial fault's cells (only).

    The stock driver pressurises cells with ρ < 1, but a closed contact cell has ρ = 1.
    New damage stays dry: only the first nucleation is asserted here.
    """

    fault_cells: np.ndarray | None = None

    def pressure_shape(self) -> np.ndarray:
        w = np.zeros(self.domain.n_nodes)
        if self.fault_cells is not None:
            w[np.unique(self.domain.mesh.t[:, self.fault_cells])] = 1.0
        return w


@pytest.fixture(scope="module")
def domain():
    return crack_domain(A, DELTA, h_tip=DELTA / 4, domain_factor=20.0)


def _controller(domain, sigma0: float, mode: bool | str, *, sheds: bool = True) -> TopologyController:
    mat = PoroMaterial.uniform(domain.n_cells, E=E, nu=NU, alpha=ALPHA_M, biot_modulus=math.inf,
                               permeability=1e-18, viscosity=1e-3)
    s0 = (-sigma0, -sigma0, 0.0, -sigma0)
    mech = MechanicsParams(boundary_conditions=tuple(Fixed(boundary=b) for b in ("left", "right", "bottom", "top")),
                           insitu_stress=s0, prestress_follows_damage=mode)
    fault = fault_mask(domain.centroids, center=(0.0, 0.0), length=2 * A, width=DELTA)
    contact = ContactRule(inclusion_sheds_insitu=sheds) if mode == "open" else None
    # the fault's inputs before the start (closed with the rule: the rock's own), so that the
    # controller need not rebuild the driver
    inputs = ({} if contact else {"stiffness_factor": np.where(fault, 1e-5, 1.0),
                                  "biot_alpha": np.where(fault, ALPHA_F, ALPHA_M)})
    sim = FaultPressure.build(domain, mat, mech, WellSchedule(rate=1.0), cell_inputs=inputs)
    sim.fault_cells = fault
    settings = TopologySettings(fracture_energy=GC, delta=DELTA, rho0=1e-5, alpha_f=ALPHA_F, max_inner_iterations=1)
    ctl = TopologyController(sim, settings, initial_damage=fault, insitu_stress=s0 if sigma0 else None,
                             contact=contact)
    assert ctl.simulation is sim  # not rebuilt (a rebuilt driver would be a plain QuasiStaticSimulation)
    return ctl


def _ramp(ctl: TopologyController, pressures) -> list[tuple[float, int, int]]:
    """Step p̄ (= t, rate 1 Pa/s) through ``pressures`` until the first nucleation."""
    history = []
    sim = ctl.simulation
    for p in pressures:
        sim.step(p - sim.time)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="topology: .* nucleations in one step")
            ctl.after_step(sim)
        sim = ctl.simulation
        n_open = int(np.count_nonzero((ctl.contact or ContactRule()).open_set(ctl.initial_damage, sim)))
        history.append((float(p), n_open, len(ctl.events)))
        if ctl.critical_pressure is not None:
            break
    return history


@pytest.fixture(scope="module")
def unstressed(domain):
    ctl = _controller(domain, 0.0, False)
    _ramp(ctl, np.arange(1, 9) * 0.25e6)
    return ctl.critical_pressure


# one step boundary at p̄ = |σ0|: below it the state is closed, above it affine in p̄, so the
# critical pressure located inside a step is exact
DRY_GRID = np.concatenate([np.arange(1, 5) * 0.5e6, SIGMA0 + np.arange(1, 9) * 0.25e6])


@pytest.fixture(scope="module")
def contact_run(domain):
    ctl = _controller(domain, SIGMA0, "open", sheds=False)  # seed eq. (39) in D_T: ζ = 1
    return ctl, _ramp(ctl, DRY_GRID)


def test_closed_fault_neither_opens_nor_nucleates_below_the_compression(contact_run, domain):
    ctl, history = contact_run
    n_fault = int(ctl.initial_damage.sum())
    below = [h for h in history if h[0] <= SIGMA0]
    assert len(below) == 4
    assert all(n_open == 0 and events == 0 for _, n_open, events in below), below
    # just above |σ0| (by an eighth of the unstressed p_c) the whole fault has opened
    p_first, n_open, _ = next(h for h in history if h[0] > SIGMA0)
    assert p_first == pytest.approx(SIGMA0 + 0.25e6)
    assert n_open >= 0.99 * n_fault


def test_open_fault_critical_pressure_is_shifted_by_the_compression(contact_run, unstressed):
    ctl, _ = contact_run
    assert unstressed is not None
    assert ctl.critical_pressure is not None
    # LEFM: the open fault is loaded by p − |σ0|, so p_c − |σ0| = p_c(σ0 = 0). The remaining
    # difference (−3 % measured) is the pressure of the band's boundary nodes, which P1 spreads
    # into the adjacent intact cells; those push with α_m·p, not α_m·(p − |σ0|), so the shift
    # grows with |σ0|/p_c. 6 % is twice the measured value.
    assert (ctl.critical_pressure - SIGMA0) / unstressed == pytest.approx(1.0, abs=0.06)


def test_dry_inclusion_that_sheds_the_compression_nucleates_later(domain, unstressed):
    # the rule's default D_T (ζ = ρ0: the new crack sheds σ0 like an open cell) in the dry matrix:
    # under frozen pressure the new inclusion ahead of the tip holds no fluid, so shedding the
    # compression it carried is a stabilising jump ΔS = −σ0 (its linear term (1+a)ΔS_m tr e > 0
    # where the tip stretches the rock): p_c − |σ0| lies above the LEFM value (measured 1.32×).
    # Bounds: > 1.05, clearly above LEFM (the ζ = 1 value is 0.97); < 1.6, so a change that
    # doubles the shift fails. The §6.2 scenes have a saturated matrix: next test.
    ctl = _controller(domain, SIGMA0, "open")
    _ramp(ctl, DRY_GRID)
    assert ctl.critical_pressure is not None
    assert 1.05 < (ctl.critical_pressure - SIGMA0) / unstressed < 1.6


ALPHA_WET = 0.75  # α_m of §6.2 (Table 2)
SIGMA_WET = 1e6   # |σ0| [Pa]: opening at |σ0|/(1 − α_m) = 4 MPa


def _wet_ramp(domain, sigma0: float, sheds: bool) -> tuple[float | None, list[tuple[float, int, int]]]:
    """Uniform pore pressure p̄ in matrix and fault (drained, clamped block) under isotropic σ0;
    steps of 0.25 MPa net pressure from the opening pressure |σ0|/(1 − α_m) on, one step just
    below it (the fault still closed)."""
    sim, fault, s0 = wet_clamped_fault(domain, alpha_m=ALPHA_WET, sigma0=sigma0, half_length=A, delta=DELTA)
    settings = TopologySettings(fracture_energy=GC, delta=DELTA, rho0=1e-5, alpha_f=ALPHA_F, max_inner_iterations=1)
    ctl = TopologyController(sim, settings, initial_damage=fault, insitu_stress=s0 if sigma0 else None,
                             contact=ContactRule(inclusion_sheds_insitu=sheds))
    p_open = sigma0 / (1.0 - ALPHA_WET)
    grid = ([0.99 * p_open] if sigma0 else []) + list(p_open + np.arange(1, 13) * 0.25e6 / (1.0 - ALPHA_WET))
    history = _ramp(ctl, grid)
    return ctl.critical_pressure, history


@pytest.fixture(scope="module")
def wet_unstressed(domain):
    pc, _ = _wet_ramp(domain, 0.0, True)  # σ0 = 0: both forms of D_T coincide
    return pc


def test_saturated_matrix_open_crack_inclusion_follows_the_net_pressure(domain, wet_unstressed):
    pc, history = _wet_ramp(domain, SIGMA_WET, True)
    p_open = SIGMA_WET / (1.0 - ALPHA_WET)
    n_fault = int(fault_mask(domain.centroids, center=(0.0, 0.0), length=2 * A, width=DELTA).sum())
    # closed and quiet just below |σ0|/(1 − α_m), all open one step above it
    assert history[0][1:] == (0, 0)
    assert history[1][1] == n_fault
    assert wet_unstressed is not None
    assert pc is not None
    # the same sequence of net pressures in both runs, so superposition holds to the ρ0 = 1e-5
    # terms the open cells keep (ρ0σ0) and the bisection of the located p_c: 1e-3 is 100× both
    assert (pc - p_open) / wet_unstressed == pytest.approx(1.0, abs=1e-3)


def test_saturated_matrix_seed_inclusion_nucleates_before_the_net_pressure_is_reached(domain, wet_unstressed):
    pc, _ = _wet_ramp(domain, SIGMA_WET, False)
    p_open = SIGMA_WET / (1.0 - ALPHA_WET)
    assert wet_unstressed is not None
    assert pc is not None
    # eq. (39) keeps σ0 in the inclusion: its jump −(1 − α_m)p I sees the fluid but not the
    # compression that holds the matrix shut, so it nucleates at 0.70 of the net pressure needed
    # (measured); 0.85 lies halfway between that and the superposition value 1
    assert p_open < pc
    assert (pc - p_open) / wet_unstressed < 0.85


def test_without_the_rule_the_fault_opens_at_the_unstressed_pressure(domain, unstressed):
    ctl = _controller(domain, SIGMA0, False)  # soft band keeps σ0 (ζ = 1): today's §6.2 scenes
    _ramp(ctl, np.arange(1, 9) * 0.25e6)
    # the same p_c as without any in-situ stress (linear superposition: σ0 is balanced), so
    # below |σ0|: the case the contact rule exists for
    assert ctl.critical_pressure == pytest.approx(unstressed, rel=1e-6)
    assert ctl.critical_pressure < 0.6 * SIGMA0


def test_update_is_idempotent_and_the_open_set_rolls_back(domain):
    ctl = _controller(domain, SIGMA0, "open")
    sim = ctl.simulation
    st = sim.mechanics.get_state()
    sim.step(SIGMA0 + 0.25e6 - sim.time)
    ctl.after_step(sim)
    sim = ctl.simulation
    assert (ctl.contact or ContactRule()).open_set(ctl.initial_damage, sim).any()
    ctl._frozen_pressure = sim.mechanics.get("pressure")
    assert ctl.contact.update(ctl) == 0  # a settled set stays put
    sim.mechanics.set_state(st)  # the open set lives in the mechanics inputs
    assert not (ctl.contact or ContactRule()).open_set(ctl.initial_damage, sim).any()


def test_stress_helpers_match_hand_values():
    sig = effective_stress([[1e-4, -1e-4, 5e-5]], lam=2e9, mu=1e9, insitu_stress=[[-1e5, -2e5, 0.0, 0.0]])
    # tr e = 0: σ = 2μe + σ0
    np.testing.assert_allclose(sig, [[1e5, -4e5, 1e5]])
    n = np.array([[math.cos(0.3), math.sin(0.3)]])
    rot = n[0, 0] ** 2 * sig[0, 0] + n[0, 1] ** 2 * sig[0, 1] + 2 * n[0, 0] * n[0, 1] * sig[0, 2]
    assert normal_component(sig, n)[0] == pytest.approx(rot)
    tensor = np.array([[sig[0, 0], sig[0, 2]], [sig[0, 2], sig[0, 1]]])
    assert max_principal(sig)[0] == pytest.approx(np.linalg.eigvalsh(tensor)[-1], rel=1e-12)


def _band_normal_of_neighbourhood(q: np.ndarray, qw: np.ndarray) -> np.ndarray:
    """Smallest-eigenvalue eigenvector of the weighted covariance, straight from its definition."""
    m = (qw[:, None] * q).sum(axis=0) / qw.sum()
    cov = sum(w * np.outer(x - m, x - m) for x, w in zip(q, qw, strict=True))
    return np.linalg.eigh(cov)[1][:, 0]


def test_band_normals_equal_the_covariance_of_each_neighbourhood():
    # a noisy band along (2, 1) far from the origin (the offsets keep the vectorised form
    # free of cancellation there) plus scattered cells, radius a few spacings
    rng = np.random.default_rng(7)
    x = rng.uniform(0.0, 2.0, 400)
    band = np.stack([1e3 + x, 2e3 + 0.5 * x + rng.normal(0.0, 0.01, x.size)], axis=1)
    cloud = np.vstack([band, rng.uniform([1e3, 2e3], [1e3 + 2.0, 2e3 + 1.0], (200, 2))])
    areas = rng.uniform(0.5, 1.5, len(cloud))
    damage = rng.random(len(cloud)) < 0.8
    r = 0.08
    n = band_normals(cloud, areas, damage, r)
    assert np.all(n[~damage] == 0.0)
    idx = np.flatnonzero(damage)
    checked = 0
    for i in idx:
        near = idx[np.linalg.norm(cloud[idx] - cloud[i], axis=1) <= r]
        if near.size < 3:  # one or two cells: the normal is not defined by a covariance
            continue
        ref = _band_normal_of_neighbourhood(cloud[near], areas[near])
        # unit vectors up to sign; 1e-9: rounding of 2×2 covariances of offsets ~1e-2 m
        assert abs(abs(float(n[i] @ ref)) - 1.0) < 1e-9
        checked += 1
    assert checked > 300  # the band cells, not only the scattered ones
    # inside the band the normal is ⊥ (2, 1) to within the band's noise
    t = np.array([2.0, 1.0]) / np.sqrt(5.0)
    assert np.median(np.abs(n[idx[idx < 400]] @ t)) < 0.2


def test_band_normals_after_a_change_or_of_some_cells_equal_a_full_pass_bit_for_bit():
    # grow a damaged band cell by cell groups (as nucleations do), then shrink it once (a rollback):
    # the incremental pass must give exactly the full pass, as the contact iteration's open/closed
    # decisions compare normal stresses with 0 and must not depend on how the normals were cached
    rng = np.random.default_rng(11)
    cloud = rng.uniform([0.0, 0.0], [2.0, 1.0], (3000, 2))
    areas = rng.uniform(0.5, 1.5, len(cloud))
    r = 0.06
    damage = np.abs(cloud[:, 1] - 0.5 - 0.2 * cloud[:, 0]) < 0.03
    prev = (damage.copy(), band_normals(cloud, areas, damage, r))
    masks = []
    for _ in range(5):
        seed = cloud[rng.integers(len(cloud))]
        damage = damage | (np.linalg.norm(cloud - seed, axis=1) < 0.05)
        masks.append(damage.copy())
    masks.append(masks[1])  # fewer damaged cells than the last mask
    masks.append(masks[-1])  # no change at all
    for mask in masks:
        full = band_normals(cloud, areas, mask, r)
        inc = band_normals(cloud, areas, mask, r, previous=prev)
        assert np.array_equal(inc, full)
        some = mask & (rng.random(len(cloud)) < 0.3)  # the gap law's new cells only
        part = band_normals(cloud, areas, mask, r, only=some)
        assert np.array_equal(part[some], full[some])
        assert not np.any(part[~some])
        assert np.all(full[~mask] == 0.0)
        # unit vectors from LAPACK's 2×2 eigensolver, to rounding
        assert np.all(np.abs(np.linalg.norm(full[mask], axis=1) - 1.0) < 1e-12)
        prev = (mask.copy(), inc)


@pytest.mark.parametrize(("kw", "match"), [({"radius": 0.0}, "radius = 0.0"),
                                           ({"max_iterations": 0}, "max_iterations = 0"),
                                           ({"relative_violation": 1.0}, r"violation = 1.0: must be in \[0, 1\)"),
                                           ({"relative_violation": -0.1}, "relative_violation = -0.1")])
def test_contact_rule_rejects_bad_settings(kw, match):
    with pytest.raises(ValueError, match=match):
        ContactRule(**kw)


def test_next_open_set_switches_all_violated_cells_or_only_the_most_violated():
    # cells: 0 open, wants to close by 4 Pa; 1 closed, opens by 10 Pa; 2 closed, opens by 1 Pa;
    # 3 open, fine; 4 closed, stays shut (s_c < 0); 5 open but held (switched twice)
    now = np.array([True, False, False, True, False, True])
    opening = np.array([-np.inf, 10.0, 1.0, -np.inf, -3.0, -np.inf])
    closing = np.array([4.0, -np.inf, -np.inf, -2.0, -np.inf, -1.0])
    free = np.array([True, True, True, True, True, False])

    class Fixed(ContactRule):
        def violations(self, controller):
            return now, opening, closing

    _, all_at_once = Fixed()._next_open_set(None, free)
    assert all_at_once.tolist() == [False, True, True, True, False, False]
    _, worst = Fixed(relative_violation=0.5)._next_open_set(None, free)  # drives ≥ 5 Pa switch
    assert worst.tolist() == [True, True, False, True, False, False]


def test_scene_key_open_builds_a_controller_with_the_rule():
    from pathlib import Path

    import topology
    from coupler.build import build_simulation
    from coupler.scene import SceneError, load_scene

    path = Path(__file__).resolve().parents[2] / "scenes" / "stratified_case1.toml"
    scene = load_scene(path)
    assert scene.insitu_stress.follows_damage == "open"
    ctl = topology.build_controller(scene, build_simulation(scene))
    assert isinstance(ctl.contact, ContactRule)
    assert ctl.settings.prestress_follows_damage is False  # D_T: the inclusion keeps σ0 (eq. 39)
    # the fault starts closed: the rock's stiffness and prestress, the damaged permeability
    mech, flow = ctl.simulation.mechanics, ctl.simulation.flow
    fault = ctl.initial_damage
    assert np.all(mech.get("stiffness_factor")[fault] == 1.0)
    assert np.all(mech.get("prestress_factor") == 1.0)
    assert np.all(flow.get("permeability")[fault] > flow.get("permeability")[~fault].max())
    with pytest.raises(SceneError, match=r"insitu_stress.follows_damage: allowed: true, false, 'open'"):
        load_scene(path, ["insitu_stress.follows_damage='opne'"])


def test_located_critical_load_factor_applies_a_callable_gate():
    from topology.controller import critical_load_factor

    # two unit cells with D_T J(s) = −4s², κ = 1: both negative for s > 1/2; a gate that admits
    # the first cell only for s > 3/4 (a contact gate opening inside the step) moves the entry
    # into |ω*| ≥ 2 to s = 3/4 (exact to the bisection tolerance)
    coeffs = (np.zeros(2), np.zeros(2), np.array([-4.0, -4.0]))
    assert critical_load_factor(coeffs, 1.0, np.ones(2), 2.0) == pytest.approx(0.5, abs=1e-9)
    gated = critical_load_factor(coeffs, 1.0, np.ones(2), 2.0, gate=lambda s: np.array([s > 0.75, True]))
    assert gated == pytest.approx(0.75, abs=1e-9)

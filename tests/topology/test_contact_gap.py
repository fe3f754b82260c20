"""The gap contact law (topology/contact.py, ``law = "gap"``): a damaged cell is a smeared crack
whose normal opens, w = r·[s]₊/(λ + 2μ) with s = n·(Ce + σ0)·n, one quantity deciding open and
closed (components/mechanics/release.py).

Physics on a pressurised straight band (half-length a = 0.4 m, δ = 5 cm, h_tip = δ/4, clamped
8 m block, E = 10 GPa, ν = 1/3), with a matrix that does not feel the pore pressure (α_m = 0) and
a uniform pressure p, so that only the band's faces are loaded (α^f = 1):

* unstressed, the crack volume ∫w dA lies between Sneddon's volumes of a crack as long as the
  segment (2a) and as long as the band (2a + δ);
* under an isotropic compression |σ0| the band stays shut below p = |σ0| and opens above it with
  the volume of the net pressure p − |σ0|, less the effect of the tangential compression that the
  band's cells keep;
* the settled open set satisfies both criteria: no cell is held.
"""

from __future__ import annotations

import numpy as np
import pytest

from components.exact import sneddon_volume
from tests.topology.conftest import wet_clamped_fault
from topology import TopologyController, TopologySettings
from topology.contact import ContactDidNotSettle, ContactRule
from topology.griffith import crack_domain

A, DELTA, E, NU = 0.4, 0.05, 10e9, 1.0 / 3.0
SIGMA0 = 2e6  # |σ0| [Pa]
P_NET = 1e6   # net pressure of the open runs [Pa]


@pytest.fixture(scope="module")
def domain():
    return crack_domain(A, DELTA, h_tip=DELTA / 4, domain_factor=20.0)


def _controller(domain, sigma0: float, *, rule: ContactRule | None = None, alpha_f: float = 1.0,
                fracture_energy: float = 1e9):
    sim, fault, s0 = wet_clamped_fault(domain, alpha_m=0.0, sigma0=sigma0, half_length=A, delta=DELTA)
    # by default no nucleation: G_c so large that D_T F > 0 everywhere
    settings = TopologySettings(fracture_energy=fracture_energy, delta=DELTA, rho0=1e-5, alpha_f=alpha_f,
                                max_inner_iterations=1)
    return TopologyController(sim, settings, initial_damage=fault, insitu_stress=s0 if sigma0 else None,
                              contact=rule or ContactRule(law="gap"))


def _pressurise(domain, sigma0: float, p: float) -> TopologyController:
    ctl = _controller(domain, sigma0)
    sim = ctl.simulation
    sim.step(p - sim.time)
    ctl.after_step(sim)
    return ctl


def _volume(ctl: TopologyController) -> float:
    m = ctl.simulation.mechanics
    return float((m.get("crack_opening") * ctl.simulation.domain.areas).sum())


@pytest.fixture(scope="module")
def unstressed(domain):
    return _pressurise(domain, 0.0, P_NET)


def test_open_band_volume_lies_between_the_sneddon_volumes_of_segment_and_band(unstressed):
    v = _volume(unstressed)
    v_segment = sneddon_volume(half_length=A, pressure=P_NET, E=E, nu=NU)
    v_band = sneddon_volume(half_length=A + DELTA / 2, pressure=P_NET, E=E, nu=NU)
    # the band's effective length lies between its segment and its ends (1.076 × the segment's
    # volume here); a wrong E' or a missing release misses the range
    assert v_segment < v < v_band


def test_compression_keeps_the_band_shut_below_the_compression(domain):
    ctl = _pressurise(domain, SIGMA0, 0.95 * SIGMA0)
    m = ctl.simulation.mechanics
    assert not np.any(m.get("crack_release") > 0)
    assert _volume(ctl) == 0.0


def test_compression_opens_the_band_with_the_net_pressure(domain, unstressed):
    ctl = _pressurise(domain, SIGMA0, SIGMA0 + P_NET)
    ratio = _volume(ctl) / _volume(unstressed)
    # superposition of the sharp crack gives 1. The band's cells keep their tangential stiffness
    # and the tangential part of σ0 (only the normal is released), a compression along the band
    # that can only shut it a little: 0.932 here (δ/a = 1/8)
    assert 0.9 < ratio <= 1.0


def test_settled_open_set_satisfies_both_criteria_without_holds(domain):
    # just above the compression the band opens in part (744 of its 2148 cells at 0.05 MPa
    # net, measured), so both states and the front between them occur
    ctl = _pressurise(domain, SIGMA0, SIGMA0 + 0.05e6)
    rule, m = ctl.contact, ctl.simulation.mechanics
    dmg = ctl._damage
    s = rule.gap_drive(ctl)
    now = rule.open_set(dmg, ctl.simulation)
    assert now.any()
    assert (dmg & ~now).any()
    assert np.array_equal(now, dmg & (s > 0))
    w = m.get("crack_opening")
    assert np.all(w[now] > 0)
    assert not np.any(w[~now])
    assert rule.update(ctl) == 0  # idempotent


def test_open_set_rolls_back_with_the_mechanics_state(domain):
    ctl = _controller(domain, SIGMA0)
    sim = ctl.simulation
    st = sim.mechanics.get_state()
    sim.step(SIGMA0 + P_NET - sim.time)
    ctl.after_step(sim)
    assert ctl.contact.open_set(ctl._damage, ctl.simulation).any()
    ctl.simulation.mechanics.set_state(st)
    assert not ctl.contact.open_set(ctl._damage, ctl.simulation).any()


def test_an_open_set_that_cycles_raises_with_its_history(domain):
    class Flip(ContactRule):
        def gap_drive(self, controller):  # a drive that flips sign every re-solve
            n = controller.simulation.mechanics.n_factorizations
            return np.full(controller.simulation.domain.n_cells, 1.0 if n % 2 else -1.0)

    ctl = _controller(domain, SIGMA0, rule=Flip(law="gap"))
    sim = ctl.simulation
    sim.step(SIGMA0 + P_NET - sim.time)
    with pytest.raises(ContactDidNotSettle, match=r"returned to an earlier open set .*per re-solve: \[\d+, \d+"):
        ctl.after_step(sim)


def test_gap_law_needs_a_fully_coupled_band(domain):
    with pytest.raises(ValueError, match=r"topology.alpha_f = 0.8: must be 1 with contact_law = 'gap'"):
        _controller(domain, SIGMA0, alpha_f=0.8)
    with pytest.raises(ValueError, match=r"topology.contact_law = 'smeared'"):
        ContactRule(law="smeared")


@pytest.mark.filterwarnings("ignore:topology. .* nucleations in one step")
def test_crack_normals_are_fixed_when_a_cell_is_first_damaged(domain):
    """A fixed smeared crack: a nucleation gives its cells a normal and leaves the others' alone,
    the normals are part of the controller's state, and a rebuild carries them to the children."""
    from types import SimpleNamespace

    ctl = _controller(domain, 0.0, fracture_energy=100.0)  # unstressed p_c ≈ 1 MPa here
    sim = ctl.simulation
    sim.step(0.5e6 - sim.time)
    ctl.after_step(sim)
    fault = ctl._damage.copy()
    before = ctl.crack_normals.copy()
    assert np.all(np.isfinite(before[fault]))
    assert np.all(np.isnan(before[~fault]))
    np.testing.assert_allclose(np.hypot(*before[fault].T), 1.0, rtol=1e-12)
    saved = ctl.get_state()
    sim = ctl.simulation
    sim.step(1.5e6 - sim.time)
    ctl.after_step(sim)
    new = ctl._damage & ~fault
    assert new.any()
    assert np.array_equal(ctl.crack_normals[fault], before[fault])
    assert np.all(np.isfinite(ctl.crack_normals[new]))
    # the state holds a copy: the nucleation did not reach it, and restoring it restores them
    assert np.all(np.isnan(saved.crack_normals[new]))
    ctl.set_state(saved)
    assert np.array_equal(ctl.crack_normals, before, equal_nan=True)
    # a rebuilt mesh's cells take their parent's normal
    parent = np.repeat(np.arange(domain.n_cells), 2)
    view = SimpleNamespace(domain=SimpleNamespace(n_cells=parent.size), parent=parent)
    got = ctl.contact.crack_normals(ctl, sim=view, damage=fault[parent])
    assert np.array_equal(got, before[parent], equal_nan=True)

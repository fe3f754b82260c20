"""Crack-tip refinement: nested transfer, growth of the cell count with crack length, p_c."""

from __future__ import annotations

import doctest
import warnings

import numpy as np
import pytest
from skfem import MeshTri

import topology.refine as tr
from components.mesh import rectangle
from coupler.schedule import WellSchedule
from topology import RefinementSettings
from topology.griffith import CrackCase, crack_domain, critical_pressure, pressurized_crack
from topology.refine import interpolate_p1, locate_points, refine_mesh_near, transfer_domain


def test_doctests():
    assert doctest.testmod(tr, raise_on_error=False).failed == 0


def boundary_length(d, name):
    f = d.boundaries[name]
    e = d.mesh.p[:, d.mesh.facets[1, f]] - d.mesh.p[:, d.mesh.facets[0, f]]
    return float(np.linalg.norm(e, axis=0).sum())


def test_transfer_is_nested_and_keeps_names():
    d = rectangle(2.0, 1.0, 0.25, origin=(-1.0, 0.0))
    d = d.with_regions({"left_half": lambda x: x[0] < 0})
    mesh = refine_mesh_near(d.mesh, np.array([[0.0, 0.0], [0.9, 0.9]]), radius=0.3, size=0.03)
    new, parent = transfer_domain(d, mesh)
    assert new.n_cells > 4 * d.n_cells / 4
    # every child lies in its parent and the children tile it
    np.testing.assert_allclose(np.bincount(parent, weights=new.areas, minlength=d.n_cells), d.areas, rtol=1e-12)
    cell, _ = locate_points(d.mesh, new.centroids.T)
    np.testing.assert_array_equal(cell, parent)
    for name in d.boundaries:
        assert boundary_length(new, name) == pytest.approx(boundary_length(d, name), rel=1e-12)
    assert new.areas[new.regions["left_half"]].sum() == pytest.approx(d.areas[d.regions["left_half"]].sum())
    # refined only near the two points
    far = np.hypot(new.centroids[:, 0] - 0.5, new.centroids[:, 1] - 0.2) < 0.1
    assert new.h_cells()[far].min() > 0.1


def test_p1_interpolation_is_exact_for_linear_fields():
    m = MeshTri.init_tensor(np.linspace(0, 1, 6), np.linspace(0, 1, 6))
    r = refine_mesh_near(m, np.array([[0.3, 0.6]]), radius=0.25, size=0.02)
    f = 2.0 + 3.0 * m.p[0] - 1.5 * m.p[1]
    np.testing.assert_allclose(interpolate_p1(m, f, r.p), 2.0 + 3.0 * r.p[0] - 1.5 * r.p[1], atol=1e-12)


def test_refined_critical_pressure_matches_the_pre_refined_mesh(refined_griffith_crack):
    """Coarse band (δ/2) refined on demand to δ/4 gives the p_c of a mesh pre-refined to δ/4."""
    case = CrackCase(a=0.2, delta=0.05, domain_factor=20)
    pre = critical_pressure(case)
    sizes: list[float] = []

    def record(ctl):  # the largest edge of ω on the mesh it is nucleated on
        nucleate = ctl._nucleate

        def recording(omega, *args, **kw):
            sizes.append(float(ctl.simulation.domain.h_cells()[omega].max()))
            return nucleate(omega, *args, **kw)

        ctl._nucleate = recording

    ctl, coarse = refined_griffith_crack(RefinementSettings(enabled=True), prepare=record)
    sim = ctl.simulation
    assert ctl.refinements >= 1
    assert sim.domain.n_cells > coarse.n_cells
    # every nucleation, the first included, takes cells refined to δ/4 (event cell indices refer
    # to the mesh of their moment, which later refinements replace); 1e-9: rounding of the edges
    assert len(sizes) == len(ctl.events)
    assert max(sizes) <= case.delta / 4 * (1 + 1e-9)
    assert ctl.critical_pressure == pytest.approx(pre.critical_pressure, rel=0.02)


def grow_counting_cells(domain_factor: float, steps: int = 10):
    case = CrackCase(a=0.2, delta=0.05, domain_factor=domain_factor)
    coarse = crack_domain(case.a, case.delta, h_tip=case.delta / 2, h_band=case.delta / 2,
                          domain_factor=domain_factor)
    ctl = pressurized_crack(case, domain=coarse, refinement=RefinementSettings(enabled=True),
                            max_inner_iterations=4, rate=case.lefm)
    sim = ctl.simulation
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="topology: .* nucleations in one step")
        t = 0.0
        while ctl.critical_pressure is None:
            t += 0.25
            sim.step(t - sim.time)
            ctl.after_step(sim)
            sim = ctl.simulation
        sim.schedule = WellSchedule(rate=case.lefm, cap=ctl.critical_pressure)
        for _ in range(steps):
            t += 0.25
            sim.step(t - sim.time)
            ctl.after_step(sim)
            sim = ctl.simulation
    return coarse.n_cells, np.array(ctl.mesh_history)


@pytest.mark.slow
def test_cell_count_grows_with_crack_length_not_domain_area():
    n_small, h_small = grow_counting_cells(10)
    n_large, h_large = grow_counting_cells(20)
    for h in (h_small, h_large):
        grown = h[:, 2] - h[0, 2]
        assert grown[-1] > 0.3  # m of new band
        # cells added per metre of new band do not grow as the crack gets longer (no spreading):
        # the refinement runs a track ahead of each tip (hysteresis), so the count is a staircase
        # and the late half's rate is bounded above by the overall one (50 %: one stair of the
        # staircase more or less in the late half), not equal to it; it is > 0: the mesh
        # keeps being refined as the crack grows
        late = h[-1, 1] - h[len(h) // 2, 1], grown[-1] - grown[len(h) // 2]
        rate = (h[-1, 1] - h[0, 1]) / grown[-1]
        assert 0 < late[0] / late[1] <= 1.5 * rate
    # the domain is 4× larger in area; per metre of new band the refinement adds a similar number
    # of cells (paths and rebuild times differ a little), nowhere near the 4× of an area-driven mesh
    added_small = h_small[-1, 1] - n_small
    added_large = h_large[-1, 1] - n_large
    per_m_small = added_small / (h_small[-1, 2] - h_small[0, 2])
    per_m_large = added_large / (h_large[-1, 2] - h_large[0, 2])
    assert 0.6 < per_m_large / per_m_small < 1.5
    assert n_large < 1.5 * n_small  # graded base mesh: its cell count is not ∝ area either


def test_coupled_refinement_transfers_pressure_and_continues(coupled_crack):
    ctl, _ = coupled_crack(refine=True)
    sim = ctl.simulation
    n0 = sim.domain.n_cells
    for _ in range(14):
        sim.step(1.0)
        old_mesh, p_old = sim.domain.mesh, sim.flow.get("pressure")
        events = ctl.after_step(sim)
        if ctl.mesh_changed:
            new = ctl.simulation
            assert new is not sim
            # nested P1 transfer: the old nodes keep their pressure, the new ones interpolate
            np.testing.assert_allclose(new.flow.get("pressure"), interpolate_p1(old_mesh, p_old, new.domain.mesh.p),
                                       rtol=1e-12, atol=1e-9)
            assert sorted(new.domain.boundaries) == sorted(sim.domain.boundaries)
            assert new.domain.regions["fault"].size >= sim.domain.regions["fault"].size
            np.testing.assert_allclose(new.flow.get("reference_mean_total_stress"),
                                       new.mechanics.get("mean_total_stress"), rtol=1e-12, atol=1e-6)
        sim = ctl.simulation
        if events:
            break
    assert ctl.refinements >= 1
    assert sim.domain.n_cells > n0
    assert ctl.damage.size == sim.domain.n_cells
    assert sim.step(1.0).converged

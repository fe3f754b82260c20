"""Refinement that anticipates the growth direction from the candidate cells ω* = {D_T F < 0}.

[TEST_1] ``direction = "candidates"``: at a bent crack (damage behind the tip along x, the
candidate cells ahead of it along a branch at 60°) the refined region covers the branch up to
``ahead`` from the tip, where the track from the damage behind (the default) misses it;
[TEST_2] ``candidates = R``: every candidate cell within R of the cells about to be nucleated lies
in the refined region, and nothing beyond R plus the radius is refined;
[TEST_3] the defaults refine around the same points as before (ω and the track from the damage);
[TEST_4] in the controller, refining the candidate cells keeps the critical pressure of a pressurised
crack;
[TEST_5] bad values are refused with the key, the value and the allowed range, in the settings and
in the scene.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from components.mesh import rectangle
from topology import RefinementSettings, TopologySettings
from topology.refine import ahead_points, refine_mesh_near, refinement_lengths, refinement_points

SCENES = Path(__file__).resolve().parents[2] / "scenes"

D = 0.04  #: inclusion diameter d = δ [m]; size δ/4, radius 2.5d, trigger 1.5d, ahead 10d
BRANCH = np.array([np.cos(np.radians(60.0)), np.sin(np.radians(60.0))])  #: the branch direction


def distance_to_segment(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    s = np.clip(((x - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.hypot(*(x - a - s[:, None] * ab).T)


def bent_crack(refinement: RefinementSettings) -> tuple[SimpleNamespace, np.ndarray, np.ndarray]:
    """A controller stand-in at a bent crack: damage along y = 0 up to the tip at the origin, the
    candidate cells along a branch at 60° from the tip (D_T F = −1 there, +1 elsewhere, +inf in
    the damage); ω: the candidate cells within d of the tip."""
    dom = rectangle(2.0, 2.0, 0.05, origin=(-1.0, -1.0))
    c = dom.centroids
    damage = distance_to_segment(c, np.array([-0.6, 0.0]), np.array([0.0, 0.0])) <= 0.03
    branch = distance_to_segment(c, np.zeros(2), 0.5 * BRANCH) <= 0.03
    td = np.where(branch, -1.0, 1.0)
    td[damage] = np.inf
    omega = (td < 0) & (np.hypot(*c.T) <= D)
    assert omega.any()
    settings = TopologySettings(fracture_energy=1.0, delta=D, refinement=refinement)
    ctl = SimpleNamespace(settings=settings, simulation=SimpleNamespace(domain=dom), _damage=damage,
                          topological_derivative=lambda: td)
    return ctl, omega, td


def refined_at(ctl: SimpleNamespace, omega: np.ndarray, td: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Longest edge ≤ size (the relative 1e-9 of refine_mesh_near) in the refined cell holding each point."""
    from topology.refine import _h, locate_points

    L = refinement_lengths(ctl.settings)
    mesh = refine_mesh_near(ctl.simulation.domain.mesh, refinement_points(ctl, omega, td),
                            radius=max(L.radius, L.trigger), size=L.size)
    cell, _ = locate_points(mesh, x.T)
    assert np.all(cell >= 0)
    return _h(mesh)[cell] <= L.size * (1 + 1e-9)


def test_track_toward_the_candidates_covers_a_branch_the_damage_track_misses():
    s = np.linspace(0.0, 10.0 * D, 21)
    on_branch = s[:, None] * BRANCH
    ctl, omega, td = bent_crack(RefinementSettings(direction="candidates"))
    assert refined_at(ctl, omega, td, on_branch).all()
    # the default track runs along the damage (x) and misses the branch: only the disc of radius 2.5d
    # around ω (its cells lie up to 0.93d along the branch) and the red-green closure of one coarse
    # cell beyond it (h = 0.05 m = 1.25d) are refined, i.e. up to 4.7d along the branch
    ctl, omega, td = bent_crack(RefinementSettings())
    hit = refined_at(ctl, omega, td, on_branch)
    assert hit[s <= 2.5 * D].all()
    assert not hit[s > 5.0 * D].any()


def test_candidate_direction_is_the_branch_direction():
    ctl, omega, td = bent_crack(RefinementSettings(direction="candidates"))
    pts = refinement_points(ctl, omega, td)
    centre = ctl.simulation.domain.centroids[omega].mean(axis=0)
    track = pts[omega.sum():] - centre
    assert track.shape[0] == 20  # ahead 10d sampled every d/2
    u = track[-1] / np.hypot(*track[-1])
    # the mean of coarse candidate cells within 4d of the tip: 60° to within the angle of one coarse
    # cell (h = 0.05 m) seen from 4d away, atan(0.05 / 0.16) = 17°
    assert np.degrees(np.arccos(u @ BRANCH)) < 17.0


def test_candidate_cells_near_the_tip_are_refined_and_nothing_far_beyond():
    reach = 6.0 * D
    ctl, omega, td = bent_crack(RefinementSettings(candidates=reach))
    c = ctl.simulation.domain.centroids
    d_omega = np.min(np.hypot(*(c[:, None, :] - c[omega][None, :, :]).T), axis=0)
    near = (td < 0) & ~omega & (d_omega <= reach)
    assert near.sum() >= 3
    assert refined_at(ctl, omega, td, c[near]).all()
    # without the candidates the branch beyond the x-axis track is not refined (the test can fail)
    far_on_branch = near & (np.hypot(*c.T) > 5.0 * D)  # 5d: as in the test above
    assert far_on_branch.any()
    ctl0, _, _ = bent_crack(RefinementSettings())
    assert not refined_at(ctl0, omega, td, c[far_on_branch]).any()
    # a candidate cell beyond the reach plus the radius and a coarse cell (0.05 m) stays coarse
    L = refinement_lengths(ctl.settings)
    beyond = (td < 0) & (d_omega > reach + L.radius + 0.05)
    assert beyond.any()
    assert not refined_at(ctl, omega, td, c[beyond]).any()


def test_default_points_are_omega_and_the_track_from_the_damage_behind():
    ctl, omega, td = bent_crack(RefinementSettings())
    c = ctl.simulation.domain.centroids
    L = refinement_lengths(ctl.settings)
    want = np.vstack([c[omega], ahead_points(c[omega], c[ctl._damage & ~omega], gap=2 * D, reach=4 * D,
                                             length=L.ahead, spacing=D / 2)])
    np.testing.assert_array_equal(refinement_points(ctl, omega, None), want)
    np.testing.assert_array_equal(refinement_points(ctl, omega, -np.ones_like(td)), want)  # D_T is not read
    # it points along +x (from the damage behind to the tip), exactly: the damage is symmetric in y
    assert np.all(want[omega.sum():, 0] > 0)


@pytest.mark.parametrize(("key", "value", "match"), [
    ("direction", "sideways", r"topology\.refinement\.direction = 'sideways': must be one of 'damage', 'candidates'"),
    ("candidates", 0.0, r"topology\.refinement\.candidates = 0\.0: must be finite and > 0"),
    ("candidates", float("nan"), r"topology\.refinement\.candidates = nan: must be finite and > 0"),
    ("candidates", "5 cm", r"topology\.refinement\.candidates = '5 cm': must be finite and > 0"),
])
def test_bad_settings_are_refused_with_key_value_and_range(key, value, match):
    with pytest.raises(ValueError, match=match):
        RefinementSettings(**{key: value})


def test_scene_keys_reach_the_controller_and_bad_values_are_refused():
    import topology
    from coupler.scene import SceneError, load_scene

    scene = load_scene(SCENES / "insitu_uniaxial.toml", ['topology.refinement.direction="candidates"',
                                                          'topology.refinement.candidates="5 cm"'])
    r = topology.settings_from_scene(scene).refinement
    assert (r.direction, r.candidates) == ("candidates", pytest.approx(0.05, rel=1e-12))  # unit conversion
    with pytest.raises(SceneError, match=r"topology\.refinement\.direction: allowed: 'damage', 'candidates'"):
        load_scene(SCENES / "insitu_uniaxial.toml", ['topology.refinement.direction="ahead"'])
    with pytest.raises(SceneError, match=r"topology\.refinement\.candidates.*> 0"):
        load_scene(SCENES / "insitu_uniaxial.toml", ["topology.refinement.candidates=-1"])


def test_candidate_refinement_in_the_controller_keeps_the_critical_pressure(refined_griffith_crack):
    base, _ = refined_griffith_crack(RefinementSettings(enabled=True))
    cand, _ = refined_griffith_crack(RefinementSettings(enabled=True, candidates=0.5))
    assert cand.refinements >= 1
    assert cand.simulation.domain.n_cells > base.simulation.domain.n_cells  # the candidate cells are refined too
    # p_c comes from D_T at the tip, which both meshes resolve at δ/4 before the first nucleation; the
    # candidate cells only add refinement away from it (measured: equal to all digits here, 2e-6 in
    # scenes/pressurized_crack.toml); 1e-4 leaves room for rounding of a different mesh, far below the
    # 2 % at which refinement on demand matches a pre-refined mesh (tests/topology/test_refine.py)
    assert cand.critical_pressure == pytest.approx(base.critical_pressure, rel=1e-4)

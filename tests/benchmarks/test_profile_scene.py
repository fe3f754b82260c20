"""``benchmarks/profile_scene.py`` saves a run and continues it (the late-step cost proxy).

[TEST_1] ``save_state`` / ``load_state`` give back the controller's state (time, damage, events,
refinements, mesh) exactly, with the mechanics factorisation rebuilt from its matrix: it solves
that matrix to rounding (a fresh factor of the same matrix, relative residual below 1e-10,
against ~1e-16 for a CHOLMOD or SuperLU factor of this well-conditioned SPD system, so far from
any real error), and the continued run takes the same steps as the run that did not stop.

Scene: ``pressurized_crack`` (a Griffith crack that nucleates and refines within its 20 steps,
a few seconds of CPU).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import topology
from coupler.build import build_simulation
from coupler.scene import load_scene

ROOT = Path(__file__).resolve().parents[2]


def _steps(scene, ctl, n):
    for _ in range(n):
        sim = ctl.simulation
        ctl.after_step(sim, sim.step(scene.time.dt))
    return [(len(ctl.events), ctl.refinements, ctl.simulation.domain.n_cells)]


def test_saved_run_continues(tmp_path, script):
    """[TEST_1]"""
    ps = script("profile_scene")
    scene = load_scene(ROOT / "scenes" / "pressurized_crack.toml", [])
    ctl = topology.build_controller(scene, build_simulation(scene))
    _steps(scene, ctl, scene.time.steps - 1)  # its first nucleation is in the last step
    before = tmp_path / "before.pkl"
    ps.save_state(before, scene, ctl)
    straight = _steps(scene, ctl, 1)
    assert straight[0][0] > 0, "the last step should nucleate"
    assert straight[0][1] > 0, "the last step should refine"
    scene2, ctl2 = ps.load_state(before)
    assert _steps(scene2, ctl2, 1) == straight  # the continued run takes the same step
    after = tmp_path / "after.pkl"
    ps.save_state(after, scene, ctl)
    _, ctl3 = ps.load_state(after)
    assert ctl3.simulation.time == ctl.simulation.time
    np.testing.assert_array_equal(ctl3.damage, ctl.damage)
    np.testing.assert_array_equal(ctl3.simulation.domain.mesh.t, ctl.simulation.domain.mesh.t)
    assert (len(ctl3.events), ctl3.refinements) == (len(ctl.events), ctl.refinements)
    m, m3 = ctl.simulation.mechanics, ctl3.simulation.mechanics
    assert m._factor is not None  # the nucleation re-solves factorised
    assert m3._factor is not m._factor
    A = m._factor._A
    b = np.random.default_rng(0).standard_normal(A.shape[0])
    x = m3._factor.solve(b)
    assert np.linalg.norm(A @ x - b) <= 1e-10 * np.linalg.norm(b)


def test_profiled_settings_replace_topology_fields_and_refuse_unknown_ones(script):
    ps = script("profile_scene")
    scene = load_scene(ROOT / "scenes" / "pressurized_crack.toml", [])
    settings = topology.settings_from_scene(scene)
    got = ps._profiled_settings(settings, 7, ["ahead=0.5"], ["per_front=false"])
    assert (got.max_inner_iterations, got.refinement.ahead, got.per_front) == (7, 0.5, False)
    assert settings.per_front is True  # the scene's settings are not touched
    with pytest.raises(TypeError, match="per_fronts"):
        ps._profiled_settings(settings, None, [], ["per_fronts=false"])


def test_no_profile_times_the_steps_without_the_profiler(capsys, script):
    """``--no-profile`` (costs to quote: the profiler's clock reads inflate a step) prints the
    per-step lines and no profile; without it the phases follow."""
    ps = script("profile_scene")
    args = ["--scene", "pressurized_crack", "--steps", "2", "--from-step", "1"]
    for extra, profiled in (([], True), (["--no-profile"], False)):
        assert ps.main(args + extra) == 0
        out = capsys.readouterr().out
        assert "step 2: wall" in out
        assert ("profiled CPU time" in out) is profiled


@pytest.mark.parametrize("flag", ["--update-rows", "--block-update-rows"])
def test_negative_update_limits_fail_before_any_run(capsys, script, flag):
    ps = script("profile_scene")
    with pytest.raises(SystemExit):
        ps.main(["--scene", "pressurized_crack", "--steps", "1", "--from-step", "0", flag, "-1"])
    assert f"{flag} -1: need >= 0" in capsys.readouterr().err


def test_the_block_update_limit_reaches_the_monolithic_coupler(capsys, script, monkeypatch):
    import coupler.monolithic

    monkeypatch.setattr(coupler.monolithic, "BLOCK_UPDATE_ROWS", coupler.monolithic.BLOCK_UPDATE_ROWS)
    ps = script("profile_scene")
    assert ps.main(["--scene", "pressurized_crack", "--steps", "1", "--from-step", "0", "--no-profile",
                    "--block-update-rows", "7"]) == 0
    assert coupler.monolithic.BLOCK_UPDATE_ROWS == 7

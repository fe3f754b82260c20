"""The scripts that read a state saved by ``benchmarks/profile_scene.py``: bad arguments fail before
the state is loaded, and on a real state (the Griffith scene after its nucleation) they run through
and print their report lines (``open_crack_gate.py`` per region, ``block_solver_cost.py`` per
solver). They are measurement tools; what they measure is checked in the docs they feed.
"""

from __future__ import annotations

from pathlib import Path

import pytest

import topology
from coupler.build import build_simulation
from coupler.scene import load_scene

ROOT = Path(__file__).resolve().parents[2]


def test_bad_arguments_fail_before_the_state_is_read(tmp_path, capsys, script):
    missing = str(tmp_path / "none.pkl")  # never opened: the error comes first
    with pytest.raises(SystemExit):
        script("open_crack_gate").main(["--load-state", missing, "--region", "1", "0", "0", "1"])
    assert "need X0 < X1 and Y0 < Y1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        script("block_solver_cost").main(["--load-state", missing, "--repeat", "0"])
    assert "--repeat 0: must be >= 1" in capsys.readouterr().err


@pytest.fixture(scope="module")
def griffith_state(tmp_path_factory, script):
    ps = script("profile_scene")
    scene = load_scene(ROOT / "scenes" / "pressurized_crack.toml", [])
    ctl = topology.build_controller(scene, build_simulation(scene))
    for _ in range(scene.time.steps):
        report = ctl.simulation.step(scene.time.dt)
        ctl.after_step(ctl.simulation, report)
    assert ctl.events  # the crack nucleated
    path = tmp_path_factory.mktemp("state") / "griffith.pkl"
    ps.save_state(path, scene, ctl)
    return path


def test_gate_report_on_a_saved_state(griffith_state, capsys, script):
    assert script("open_crack_gate").main(["--load-state", str(griffith_state), "--region", "-1", "1", "-1", "1"]) == 0
    out = capsys.readouterr().out
    assert "intact cells; pore pressure median" in out
    assert "gate max" in out
    assert "D_T F min" in out


def test_block_solver_cost_on_a_saved_state(griffith_state, capsys, script):
    assert script("block_solver_cost").main(["--load-state", str(griffith_state), "--repeat", "1"]) == 0
    out = capsys.readouterr().out
    assert "superlu:" in out
    assert "assembly + factorisation" in out

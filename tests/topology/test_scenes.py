"""The Griffith scene through the scene runner: summary.json reports p_c, overrides work."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from coupler.run import run
from coupler.scene import load_scene

SCENE = Path(__file__).resolve().parents[2] / "scenes" / "pressurized_crack.toml"
QUIET = ["output.vtu=false", "output.figures=false", "output.checkpoint_every=0"]


def lefm(a: float, E: float, nu: float, G_c: float) -> float:
    return math.sqrt(E / (1 - nu**2) * G_c / (math.pi * a))


@pytest.mark.slow
@pytest.mark.parametrize(("overrides", "a", "E", "nu", "G_c"), [
    ([], 0.4, 10e9, 1 / 3, 100.0),
    (["fault.length='0.6 m'", "material.E='20 GPa'", "material.nu=0.25", "topology.fracture_energy='40 J/m^2'"],
     0.3, 20e9, 0.25, 40.0),
], ids=["default", "overridden"])
def test_pressurized_crack_scene_reports_griffith_pressure(tmp_path, overrides, a, E, nu, G_c):
    scene = load_scene(SCENE, [*QUIET, *overrides])
    run(scene, tmp_path)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "completed"
    assert summary["critical_pressure_Pa"] == pytest.approx(lefm(a, E, nu, G_c), rel=0.10)
    assert summary["nucleation_time_s"] <= summary["time_s"]


@pytest.mark.parametrize("name", ["pressurized_crack", "insitu_uniaxial", "insitu_biaxial",
                                  "stratified_case1", "stratified_case2"])
def test_topology_scenes_validate(name):
    scene = load_scene(SCENE.parent / f"{name}.toml")
    assert scene.topology.enabled


def test_refinement_keys_reach_the_controller_and_bad_values_are_refused():
    import topology
    from coupler.scene import SceneError

    scene = load_scene(SCENE.parent / "insitu_uniaxial.toml", ["topology.refinement.ahead=0.5 m",
                                                                "topology.refinement.radius=0.1 m"])
    r = topology.settings_from_scene(scene).refinement
    assert (r.ahead, r.radius) == (0.5, 0.1)
    with pytest.raises(SceneError, match=r"topology\.refinement\.ahead.*> 0"):
        load_scene(SCENE.parent / "insitu_uniaxial.toml", ["topology.refinement.ahead=-1"])

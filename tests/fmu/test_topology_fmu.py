"""The topology controller over exported FMUs, on a fixed mesh pre-refined along a band.

Over FMUs the mesh is fixed at export, so crack-tip refinement is off and the scene
(``topology_band.toml``: a pressurised 0.4 m fault, 1783 nodes, the mesh refined to δ/2
along a band that extends the fault) gives the crack a fine band to grow in. The controller
sees only the component interface, so the same controller code runs on the in-process
solvers and on two ``FmuComponent``s. FMI 3 only: the exchange is version-independent
(``test_fmu_integration.py`` runs both versions) and FMI 2 export costs ~10 s at this size.

Tolerances: the FMUs run the same solver code on the same doubles, so fields agree to
≤ 1e-10 relative (issue 5, asserted in ``test_fmu_integration.py``). The critical pressure
is a root of the quadratic fit of D_T F between two steps followed by bisection: a field
perturbation of 1e-10 moves it by about 1e-10 times the conditioning of that root, and 1e-8
leaves two orders of magnitude for it. Damage cells and iteration counts are discrete and
must be identical.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from coupler.build import build_simulation
from coupler.cli import main
from coupler.fmu_adapter import scene_fmu_simulation
from coupler.run import load_scene

pytestmark = pytest.mark.fmu
pytest.importorskip("fmpy")
topology = pytest.importorskip("topology")

SCENE = Path(__file__).with_name("topology_band.toml")


def _run_controller(sim, scene):
    """Step the scene with the topology controller after every step (what ``tdfrac run`` does)."""
    ctrl = topology.build_controller(scene, sim)
    sim = ctrl.simulation
    iterations = []
    for _ in range(scene.time.steps):
        report = sim.step(scene.time.dt)
        iterations.append(report.iterations)
        ctrl.after_step(sim, report)
        assert ctrl.simulation is sim, "the controller replaced the simulation on a fixed mesh"
    return ctrl, iterations, sim.field("pressure")


@pytest.fixture(scope="module")
def scene():
    return load_scene(SCENE, [])


@pytest.fixture(scope="module")
def fmu_dir(scene, tmp_path_factory):
    pytest.importorskip("pythonfmu3")
    out = tmp_path_factory.mktemp("topology_fmi3")
    assert main(["export-fmu", str(SCENE), "--all", "--fmi", "3", "--out", str(out)]) == 0
    return out


def test_controller_over_fmus_matches_in_process_on_the_pre_refined_band(scene, fmu_dir):
    """Same damage cells, critical pressure (≤ 1e-8 rel.) and iteration counts as in-process."""
    ref, ref_it, ref_p = _run_controller(build_simulation(scene), scene)
    sim = scene_fmu_simulation(scene, fmu_dir)
    try:
        ctrl, it, p = _run_controller(sim, scene)
    finally:
        sim.mechanics.close()
        sim.flow.close()
    # the scene must nucleate (and grow) within its steps, otherwise nothing is compared
    assert ref.critical_pressure is not None
    assert len(ref.events) >= 2
    assert ref.refinements == 0 == ctrl.refinements
    assert it == ref_it, f"coupling iterations {it} over FMUs, {ref_it} in-process"
    assert np.array_equal(ctrl.damage, ref.damage), "damage cells differ"
    assert [e.cells.tolist() for e in ctrl.events] == [e.cells.tolist() for e in ref.events]
    rel = abs(ctrl.critical_pressure - ref.critical_pressure) / ref.critical_pressure
    assert rel <= 1e-8, f"critical pressure {ctrl.critical_pressure!r} vs {ref.critical_pressure!r}"
    assert float(np.max(np.abs(p - ref_p)) / np.max(np.abs(ref_p))) <= 1e-10


@pytest.mark.parametrize(("override", "key"), [("topology.refinement.enabled=true", "topology.refinement.enabled"),
                                               ("coupling.scheme='monolithic'", "coupling.scheme")])
def test_run_over_fmus_refuses_tip_refinement_and_monolithic_before_compute(fmu_dir, tmp_path, capsys, override,
                                                                           key):
    """Exit 2 (bad input) naming the key, before any FMU is loaded or step taken."""
    out = tmp_path / "run"
    code = main(["run", str(SCENE), "--set", override, "--fmu", str(fmu_dir), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert key in err
    assert "allowed over --fmu" in err
    assert not (out / "summary.json").exists(), "the run started before refusing the scene"

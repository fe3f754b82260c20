"""Adaptive time stepping: more accuracy per solve, and a coupling tolerance tied to it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from components import exact
from components.flow import FlowParams
from components.materials import PoroMaterial
from components.mechanics import MechanicsParams, Roller
from components.mesh import rectangle
from coupler import CouplingSettings, Simulation, WellSchedule
from coupler.adaptive import AdaptiveSettings, AdaptiveStepper
from coupler.run import load_scene, run

H = 3600.0


def _ramp_sim():
    """Ramped well pressure (seed eq. 35) into a tight block: a 24 h transient with a cap at 12 h."""
    d = rectangle(5.0, 5.0, 0.5)
    mat = PoroMaterial.uniform(d.n_cells, E=17e9, nu=0.3, alpha=0.75, biot_modulus=1e10,
                               permeability=4e-14, viscosity=0.6)
    mech = MechanicsParams(boundary_conditions=tuple(Roller(boundary=b) for b in ("bottom", "left", "right", "top")))
    return Simulation.build(d, mat, mech, FlowParams(well="left", drained=("right",)),
                            CouplingSettings(rel_tol=1e-10), schedule=WellSchedule(rate=8e6 / (12 * H), cap=8e6))


def test_adaptive_ramp_is_more_accurate_per_solve_and_couples_less():
    report = np.arange(1, 25) * H
    ref = _ramp_sim()
    p_ref = []
    for t in report:  # reference: 50 uniform steps per hour (error ≈ 1/25 of the uniform run's)
        ref.run(times=np.linspace(ref.time, t, 51)[1:])
        p_ref.append(ref.field("pressure"))

    errs = []

    def probe(sim, _r):
        k = len(errs)
        if k < len(report) and abs(sim.time - report[k]) < 1e-6:
            errs.append(np.max(np.abs(sim.field("pressure") - p_ref[k])) / 8e6)

    ada = _ramp_sim()
    log = ada.run_adaptive(24 * H, AdaptiveSettings(accuracy=1e-3, p_ref=8e6), dt0=60.0,
                           report_times=report, on_step=probe)
    assert len(errs) == len(report)  # every report time was hit exactly
    per_hour = -(-log.solves // 24)  # uniform steps with at least as many solves
    uni = _ramp_sim()
    errs_u = []
    for k, t in enumerate(report):
        uni.run(times=np.linspace(uni.time, t, per_hour + 1)[1:])
        errs_u.append(np.max(np.abs(uni.field("pressure") - p_ref[k])) / 8e6)
    # measured: adaptive 1.5e-3, uniform 2.9e-3 with 68 vs 72 solves; require ≥ 1.3× better
    assert max(errs) * 1.3 < max(errs_u)
    # the coupling tolerance tied to the time error saves iterations (measured 217 vs 424)
    assert sum(ada.iterations) < 0.8 * sum(uni.iterations)


def test_coupling_tolerance_follows_accuracy(make_terzaghi):
    sim_loose, consts, p0 = make_terzaghi(n=20, coupling=CouplingSettings(rel_tol=1e-12))
    sim_tight, *_ = make_terzaghi(n=20, coupling=CouplingSettings(rel_tol=1e-12))
    t_end = 0.2 / consts.c_v
    sim_loose.run_adaptive(t_end, AdaptiveSettings(accuracy=1e-2, p_ref=p0), dt0=1e-3 * t_end)
    sim_tight.run_adaptive(t_end, AdaptiveSettings(accuracy=1e-4, p_ref=p0), dt0=1e-3 * t_end)
    # a looser accuracy stops the coupling earlier: fewer iterations per step
    assert np.mean(sim_loose.iterations) < np.mean(sim_tight.iterations)


def test_rejected_steps_are_rolled_back(make_terzaghi):
    sim, consts, p0 = make_terzaghi(n=20)
    t_end = 0.1 / consts.c_v
    # a huge first step after a small one forces rejections
    log = sim.run_adaptive(t_end, AdaptiveSettings(accuracy=1e-4, p_ref=p0, grow=50.0), dt0=1e-4 * t_end)
    assert log.rejected
    assert sim.time == pytest.approx(t_end)
    assert len(sim.reports) == len(log.accepted)


def test_bad_settings_named():
    with pytest.raises(ValueError, match=r"time\.adaptive\.accuracy = 2"):
        AdaptiveSettings(accuracy=2)


def test_coupling_tolerance_is_a_fraction_of_the_predicted_local_error_with_a_floor(make_terzaghi):
    sim, _, p0 = make_terzaghi(n=10)
    s = AdaptiveSettings(accuracy=1e-3, p_ref=p0, coupling_fraction=0.1, coupling_floor=1e-7)
    stepper = AdaptiveStepper(sim, s, dt0=1.0)
    assert stepper.coupling_tolerance(1.0) == pytest.approx(1e-4)  # no estimate yet: 0.1 × accuracy
    stepper.state.last = (2e-4, 1.0)  # last accepted step: error 2e-4 at Δt = 1 s; e ∝ Δt²
    assert stepper.coupling_tolerance(2.0) == pytest.approx(0.1 * 8e-4)
    assert stepper.coupling_tolerance(10.0) == pytest.approx(1e-4)  # never looser than 0.1 × accuracy
    assert stepper.coupling_tolerance(0.01) == pytest.approx(1e-7)  # the floor


# -- through the scene runner ------------------------------------------------------------------
SCENES_DIR = Path(__file__).parents[2] / "scenes"
TV = (0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0)


def _terzaghi_scene(extra: list[str]):
    """terzaghi.toml on 40 elements from the exact undrained state, to T_v = 1; report times TV."""
    base = load_scene(SCENES_DIR / "terzaghi.toml")
    m = base.material
    c = exact.BiotConstants.from_E_nu(m.E, m.nu, alpha=m.alpha, biot_modulus=m.biot_modulus,
                                      permeability=m.permeability, viscosity=base.fluid.viscosity)
    t_end = base.domain.height**2 / c.c_v
    p0 = exact.terzaghi_initial_pressure(load=base.load.traction, consts=c)
    over = ["mesh.size=0.25 m", f"initial.pressure={p0!r}", "mechanics.equilibrate_at_start=true",
            f"time.end={t_end!r}", "coupling.rel_tol=1e-10", "output.fields=['pressure']", "output.figures=false",
            "output.checkpoint_every=0", *extra]
    return load_scene(SCENES_DIR / "terzaghi.toml", over), c, p0, [tv * t_end for tv in TV]


def _errors_at(out: Path, scene, consts, p0: float, times: list[float]) -> dict[float, float]:
    """max |p_h − p_exact| / p0 of the VTU outputs at the report times."""
    import xml.etree.ElementTree as ET

    import meshio

    errs = {}
    for d in ET.parse(out / "fields.pvd").getroot().iter("DataSet"):
        t = float(d.get("timestep"))
        hit = [x for x in times if abs(t - x) <= 1e-9 * x]
        if hit:
            mm = meshio.read(out / d.get("file"))
            p_ex = exact.terzaghi_pressure(mm.points[:, 1], t, height=scene.domain.height,
                                           load=scene.load.traction, consts=consts)
            errs[hit[0]] = float(np.max(np.abs(mm.point_data["pressure"] - p_ex)) / p0)
    return errs


def test_scene_adaptive_terzaghi_meets_its_target_with_fewer_steps(tmp_path: Path) -> None:
    _, consts, p0, times = _terzaghi_scene([])
    ada_scene, *_ = _terzaghi_scene(["time.adaptive=true", "time.accuracy=1e-3", "time.steps=10000",
                                     f"output.figure_times={[float(t) for t in times]}", "output.every=1000000"])
    res = run(ada_scene, tmp_path / "ada")
    errs = _errors_at(tmp_path / "ada", ada_scene, consts, p0, times)
    assert sorted(errs) == times  # the adaptive steps landed on every report time
    a = res.summary["adaptive"]
    assert max(a["step_errors"]) <= 1e-3  # every accepted local error estimate meets the target
    # against the exact solution: within the sum of the local errors (backward Euler on a diffusion
    # problem does not amplify them) plus the mesh error (≤ 0.2 %: the benchmark's 1600-step fixed run)
    assert max(errs.values()) <= sum(a["step_errors"]) + 2e-3
    assert max(errs.values()) < 0.01  # the core acceptance bound of Terzaghi (README); measured 0.91 %
    # equal accuracy needs more than 4× the steps when they are uniform (measured ≈ 9×: 1600 uniform
    # steps give 0.82 %), so the fixed run with 4× the adaptive solves is still less accurate
    n_fixed = -(-4 * res.summary["solves"] // 100) * 100  # a multiple of 100 puts every T_v on the grid
    fix_scene, *_ = _terzaghi_scene([f"time.steps={n_fixed}", f"output.every={n_fixed // 100}"])
    fixed = run(fix_scene, tmp_path / "fix")
    errs_f = _errors_at(tmp_path / "fix", fix_scene, consts, p0, times)
    assert sorted(errs_f) == times
    assert max(errs_f.values()) > max(errs.values())
    # the coupling tolerance tied to the time error: the adaptive run iterates less per solve
    per_solve = res.summary["coupling_iterations_all"] / res.summary["solves"]
    assert per_solve < 0.8 * fixed.summary["coupling_iterations_all"] / fixed.summary["solves"]
    assert res.summary["time_s"] == pytest.approx(times[-1])


@pytest.mark.slow
def test_adaptive_topology_finds_the_critical_pressure_with_steps_refined_around_it(tmp_path: Path) -> None:
    """The Griffith scene (p_c ≈ 19.15 s into the 0.05 MPa/s ramp), adaptive against its fixed 1 s steps."""
    base = ["output.figures=false", "output.vtu=false", "time.end=19.25 s", "time.steps=20"]
    path = SCENES_DIR / "pressurized_crack.toml"
    fixed = run(load_scene(path, base), tmp_path / "fixed").summary
    ada = run(load_scene(path, [*base, "time.adaptive=true", "time.accuracy=1e-3"]), tmp_path / "ada").summary
    lefm = 0.946e6  # √(E′G_c/(πa)) of the scene's header
    # the scene's own tolerance (tests/coupler/test_cli.py: within 10 % of LEFM) holds for both ...
    assert abs(fixed["critical_pressure_Pa"] / lefm - 1) < 0.10
    assert abs(ada["critical_pressure_Pa"] / lefm - 1) < 0.10
    # ... and they agree far closer: the controller locates p_c inside a step (measured 0.05 %)
    assert ada["critical_pressure_Pa"] == pytest.approx(fixed["critical_pressure_Pa"], rel=5e-3)
    a = ada["adaptive"]
    t_c, ev = ada["nucleation_time_s"], a["settings"]["event_dt"]
    steps = list(zip(a["step_times_s"], a["step_sizes_s"], strict=True))
    crossing = next(t for t, dt in steps if t >= t_c)  # the end of the accepted step across the onset
    # it ends event_dt/2 after the onset the controller's forecast predicts on the mesh of the step
    # (event_dt = accuracy·p_ref/rate = 0.02 s); the controller then refines ahead of the tips and
    # locates the onset on the finer mesh 0.7 event_dt earlier (measured), so: ≤ 2 event_dt
    assert crossing - t_c <= 2 * ev
    assert a["rejected_event"] >= 1  # the large step across the onset was rolled back and retaken
    assert max(dt for t, dt in steps if t < t_c) >= 4 * 0.97  # where nothing changes the steps grow
    assert ada["solves"] < 0.6 * 19.25 / ev  # far fewer solves than uniform event_dt steps
    # the rolled-back attempt left nothing behind in the controller: every event is from the retaken steps
    events = json.loads((tmp_path / "ada" / "events.json").read_text())["events"]
    assert len(events) == ada["events"] > 0
    assert min(e["time_s"] for e in events) >= t_c - ev

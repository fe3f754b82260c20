"""Adaptive steps on a topology scene: the nucleation forecast, no repeated nucleations, p_c.

A coarse version of the Griffith scene (4 m block, δ = 5 cm, no tip refinement; 1.2e4 cells)
whose first nucleation is at t ≈ 22.2 s of the 0.05 MPa/s ramp (p_c ≈ 1.11 MPa).
"""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

import topology
from coupler.build import build_simulation
from coupler.run import load_scene, run
from topology.controller import TopologyController

SCENE = Path(__file__).resolve().parents[2] / "scenes" / "pressurized_crack.toml"
SMALL = ["domain.width=4 m", "domain.height=4 m", "domain.origin=['-2 m', '-2 m']", "mesh.size=0.4 m",
         "mesh.refine=[{shape='fault', margin='0.4 m', size='0.05 m'}, "
         "{shape='fault', margin='0.05 m', size='0.0125 m'}]",
         "fault.width=0.05 m", "well.radius=0.025 m", "topology.refinement.enabled=false", "schedule.cap=2 MPa",
         "output.figures=false", "output.vtu=false", "time.end=23 s", "time.steps=23"]


def _same(a, b) -> bool:
    """Deep equality of controller attributes: arrays by value, containers and dataclasses by item."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.shape == b.shape \
            and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return type(a) is type(b) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        return type(a) is type(b) and all(_same(getattr(a, f.name), getattr(b, f.name))
                                          for f in dataclasses.fields(a))
    if isinstance(a, float | int | str | bool | type(None)):
        return a == b or (isinstance(a, float) and np.isnan(a) and np.isnan(b))
    return a is b  # the simulation, the log callback, the settings: the very same objects


def _snapshot(ctl: TopologyController) -> dict:
    sim = ctl.simulation
    return {"controller": copy.deepcopy(vars(ctl), {id(sim): sim}), "time": sim.time,
            "mechanics": sim.mechanics.get_state(), "flow": sim.flow.get_state(),
            "inputs": {k: sim.mechanics.get(k) for k in ("stiffness_factor", "biot_alpha", "strain", "pressure")}}


@pytest.fixture(scope="module")
def stepped():
    """The controller and its simulation after one 23 s step across the onset (nothing nucleated yet)."""
    scene = load_scene(SCENE, SMALL)
    sim = build_simulation(scene)
    ctl = topology.build_controller(scene, sim)
    before_onset = copy.deepcopy(vars(ctl), {id(sim): sim}), sim.mechanics.get_state(), sim.flow.get_state()
    ctl.simulation.step(10.0)
    far = ctl.nucleation_forecast()  # p̄ = 0.5 MPa: well below p_c
    # back to t = 0 and one step to 23 s
    vars(ctl).update(copy.deepcopy(before_onset[0], {id(sim): sim}))
    sim.mechanics.set_state(before_onset[1])
    sim.flow.set_state(before_onset[2])
    sim.time = 0.0
    sim.step(23.0)
    return ctl, far


def test_forecast_is_side_effect_free_and_predicts_the_located_onset(stepped):
    ctl, far = stepped
    assert far is None  # below p_c nothing would nucleate
    before = _snapshot(ctl)
    f = ctl.nucleation_forecast()
    after = _snapshot(ctl)
    assert _same(before, after)  # deep compare: controller attributes, component states, inputs
    assert f is not None
    assert f.first
    assert 0 < f.load_factor < 1  # the onset lies inside the step
    events = ctl.after_step(ctl.simulation)
    assert events  # the forecast was right: the step nucleates
    assert not _same(before, _snapshot(ctl))  # and the deep compare does see a change of state
    # without tip refinement or a contact rule the forecast is the controller's own quadratic onset on
    # the same fields; both bisect to 1e-12 in s, so they agree to round-off of t = s·23 s
    assert f.time == pytest.approx(ctl.nucleation_time, abs=1e-9)
    assert f.well_pressure == pytest.approx(ctl.critical_pressure, rel=1e-12)


def _counting_nucleations(monkeypatch) -> list[int]:
    calls: list[int] = []
    original = TopologyController._nucleate

    def counted(self, *args, **kwargs):
        calls.append(1)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(TopologyController, "_nucleate", counted)
    return calls


def test_adaptive_topology_run_never_repeats_a_nucleation_and_matches_the_fixed_critical_pressure(
        tmp_path, monkeypatch) -> None:
    fixed = run(load_scene(SCENE, SMALL), tmp_path / "fixed").summary
    calls = _counting_nucleations(monkeypatch)
    out = tmp_path / "ada"
    ada = run(load_scene(SCENE, [*SMALL, "time.adaptive=true", "time.accuracy=1e-2"]), out).summary
    a = ada["adaptive"]
    assert a["rejected_event"] >= 1  # the first large step across the onset was rolled back ...
    events = json.loads((out / "events.json").read_text())["events"]
    # ... before it nucleated: every nucleation computed is one of the run's accepted events
    assert len(calls) == ada["events"] == len(events) > 0
    t_c, ev = ada["nucleation_time_s"], a["settings"]["event_dt"]
    crossing = next(t for t in a["step_times_s"] if t >= t_c)
    assert crossing - t_c <= ev * (1 + 1e-9)  # the accepted step crossed the onset by ≤ event_dt
    assert min(e["time_s"] for e in events) == pytest.approx(crossing)
    # both locate p_c inside the step from the quadratic dependence of D_T on the load; they differ by
    # the departure of the pressure from an affine path over the step that crosses the onset (1 s
    # against ≤ 2 event steps), far below the accuracy·p_ref = 1e-2 × 1.15 MPa p_c resolution the
    # adaptive run asks for (measured 2e-7 relative); the bound is that resolution
    p_ref = a["settings"]["p_ref"]
    assert abs(ada["critical_pressure_Pa"] - fixed["critical_pressure_Pa"]) <= 1e-2 * p_ref
    assert ada["critical_pressure_Pa"] == pytest.approx(fixed["critical_pressure_Pa"], rel=1e-3)


def test_adaptive_run_stops_at_its_first_unsettled_step(tmp_path) -> None:
    """``topology.on_unsettled = "stop"`` in the adaptive loop: the run ends after the first accepted
    step whose growth did not settle (rejected attempts do not count: their controller state, the
    stop request with it, is rolled back), with that step's outputs written."""
    sets = [*SMALL, "time.adaptive=true", "time.accuracy=1e-2", "topology.max_inner_iterations=1",
            "topology.on_unsettled=stop", "time.end=40 s", "time.steps=40"]
    s = run(load_scene(SCENE, sets), tmp_path / "ada").summary
    assert s["status"] == "stopped"
    assert "growth not settled" in s["stop_reason"]
    assert s["topology"]["capped_times_s"] == [s["time_s"]]
    assert s["time_s"] < 40.0
    assert s["output_times_s"][-1] == s["time_s"]

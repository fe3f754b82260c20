"""Killed and resumed runs reproduce the uninterrupted outputs; the topology hook and its state."""

from __future__ import annotations

import json
import pickle
import signal
import subprocess
import sys
import time
import types
from pathlib import Path
from typing import Any

import meshio
import numpy as np
import pytest

from coupler.cli import main
from coupler.run import CHECKPOINT, Progress, RunFailed, TopologyUnavailable, load_scene, run
from coupler.scene import SceneError

SCENES_DIR = Path(__file__).parents[2] / "scenes"
TERZAGHI = SCENES_DIR / "terzaghi.toml"
MANDEL = SCENES_DIR / "mandel.toml"
QUIET = ["output.figures=false"]


def _kill_after(step: int):
    def progress(p: Progress) -> None:
        if p.step == step:
            raise KeyboardInterrupt  # what Ctrl-C does between two steps
    return progress


def _same_outputs(a: Path, b: Path) -> None:
    assert (a / "probes.csv").read_bytes() == (b / "probes.csv").read_bytes()
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    assert sa["coupling_iterations"] == sb["coupling_iterations"]
    assert sa["events"] == sb["events"]
    if sa["events"]:
        assert (a / "events.json").read_bytes() == (b / "events.json").read_bytes()
    if (a / "fields.pvd").exists():
        assert (a / "fields.pvd").read_bytes() == (b / "fields.pvd").read_bytes()
        last = sorted((a / "fields").glob("*.vtu"))[-1].name
        ma, mb = meshio.read(a / "fields" / last), meshio.read(b / "fields" / last)
        for name in ma.point_data:
            np.testing.assert_array_equal(ma.point_data[name], mb.point_data[name])


@pytest.mark.parametrize(("path", "overrides"), [
    (TERZAGHI, ["time.steps=20", "output.checkpoint_every=4", "output.every=3"]),
    (MANDEL, ["time.steps=16", "time.end=400 s", "output.checkpoint_every=5", "coupling.reuse=2", "output.vtu=false"]),
    (TERZAGHI, ["time.steps=12", "output.checkpoint_every=5", "coupling.scheme=monolithic"]),
], ids=["terzaghi-anderson", "mandel-anderson-reuse", "terzaghi-monolithic"])
def test_interrupted_and_resumed_run_matches_uninterrupted(tmp_path: Path, path: Path, overrides: list[str]) -> None:
    scene = load_scene(path, [*overrides, *QUIET])
    full, killed = tmp_path / "full", tmp_path / "killed"
    run(scene, full)
    with pytest.raises(KeyboardInterrupt):
        run(scene, killed, progress=_kill_after(scene.time.steps - 2))
    assert json.loads((killed / "summary.json").read_text())["status"] == "failed"
    res = run(scene, killed, resume=True)
    every = scene.output.checkpoint_every
    assert res.resumed_from_step == (scene.time.steps - 2) // every * every
    assert res.summary["status"] == "completed"
    assert res.summary["steps"] == scene.time.steps
    _same_outputs(full, killed)


def test_resumed_gap_law_topology_run_matches_uninterrupted(tmp_path: Path) -> None:
    """§6.2 case 1 through its first nucleation (step 58) and two propagation steps, killed after
    step 59 and resumed from the checkpoint of step 58: the controller's state (damage, crack
    normals, events) and the mechanics' contact inputs come back, so the events, probes and
    iterations are those of the uninterrupted run, bit for bit."""
    scene = load_scene(SCENES_DIR / "stratified_case1.toml",
                       ["time.end=7.2 h", "time.steps=60", "output.checkpoint_every=58", "output.vtu=false", *QUIET])
    full, killed = tmp_path / "full", tmp_path / "killed"
    run(scene, full)
    with pytest.raises(KeyboardInterrupt):
        run(scene, killed, progress=_kill_after(59))
    res = run(scene, killed, resume=True)
    assert res.resumed_from_step == 58
    assert res.summary["events"] > 0  # the resumed steps nucleate
    _same_outputs(full, killed)


def _checkpoint_step(path: Path) -> int:
    try:
        with path.open("rb") as fh:
            return pickle.load(fh)["book"].step
    except FileNotFoundError:
        return -1


def test_sigkilled_run_resumes_to_the_same_probes(tmp_path: Path) -> None:
    overrides = ["time.steps=150", "output.checkpoint_every=10", "output.vtu=false", *QUIET]
    killed, full = tmp_path / "killed", tmp_path / "full"
    sets = [a for o in overrides for a in ("--set", o)]
    proc = subprocess.Popen([sys.executable, "-m", "coupler", "run", str(TERZAGHI), "--out", str(killed), *sets],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while proc.poll() is None and time.monotonic() < deadline and _checkpoint_step(killed / CHECKPOINT) < 10:
            time.sleep(0.002)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run ended before it could be killed"
    rows = (killed / "probes.csv").read_text().splitlines()
    assert all(len(r.split(",")) == 4 for r in rows)  # never half written
    assert not (killed / "summary.json").exists()
    resumed = subprocess.run([sys.executable, "-m", "coupler", "run", "--resume", str(killed)],
                             capture_output=True, text=True, check=False)
    assert resumed.returncode == 0, resumed.stderr
    assert "(resumed from step" in resumed.stdout
    run(load_scene(TERZAGHI, overrides), full)
    assert (killed / "probes.csv").read_bytes() == (full / "probes.csv").read_bytes()


def test_resume_refuses_a_different_scene(tmp_path: Path) -> None:
    base = ["time.steps=4", *QUIET]
    run(load_scene(TERZAGHI, base), tmp_path)
    other = load_scene(TERZAGHI, [*base, "material.E=5 GPa", "coupling.rel_tol=1e-6"])
    with pytest.raises(SceneError) as info:
        run(other, tmp_path, resume=True)
    assert sorted(i.path for i in info.value.issues) == ["coupling.rel_tol", "material.E"]
    argv = ["run", str(TERZAGHI), "--out", str(tmp_path), "--resume", *[a for o in base for a in ("--set", o)],
            "--set", "material.E=5 GPa"]
    assert main(argv) == 2


def test_resume_without_checkpoint_starts_fresh_and_finished_run_is_a_no_op(tmp_path: Path) -> None:
    scene = load_scene(TERZAGHI, ["time.steps=4", *QUIET])
    first = run(scene, tmp_path, resume=True)
    assert first.resumed_from_step is None
    again = run(scene, tmp_path, resume=True)
    assert again.resumed_from_step == 4
    assert again.summary["coupling_iterations"] == first.summary["coupling_iterations"]
    np.testing.assert_array_equal(again.probes["p_base"], first.probes["p_base"])


# -- topology hook -----------------------------------------------------------------------------
class FakeController:
    """Implements the runner's side of the controller protocol: damages cell 0 at step 3."""

    def __init__(self, scene: Any, sim: Any) -> None:
        self.simulation = sim
        self.steps = 0
        self._damage = np.zeros(sim.domain.n_cells, dtype=bool)
        self.critical_pressure: float | None = None
        self.nucleation_time: float | None = None

    @property
    def damage(self) -> np.ndarray:
        return self._damage.astype(float)

    @property
    def damaged_area(self) -> float:
        return float(self.simulation.domain.areas[self._damage].sum())

    def after_step(self, sim: Any, report: Any) -> list[dict[str, float]]:
        assert sim is self.simulation
        assert report.converged
        self.steps += 1
        if self.steps != 3:
            return []
        self._damage[0] = True
        self.critical_pressure, self.nucleation_time = 1.5e6, float(sim.time)
        return [{"time_s": float(sim.time), "cells": 1}]

    def get_state(self) -> dict[str, Any]:
        return {"steps": self.steps, "damage": self._damage.copy(), "pc": self.critical_pressure,
                "tn": self.nucleation_time}

    def set_state(self, state: dict[str, Any]) -> None:
        self.steps, self._damage = state["steps"], state["damage"].copy()
        self.critical_pressure, self.nucleation_time = state["pc"], state["tn"]


TOPOLOGY = ["topology.enabled=true", "topology.fracture_energy=100 J/m^2", "topology.delta=0.1 m",
            "time.steps=8", "time.end=40 s", "output.checkpoint_every=4", *QUIET]


def _fake_topology(monkeypatch: pytest.MonkeyPatch, **attrs: Any) -> None:
    module = types.ModuleType("topology")
    for k, v in attrs.items():
        setattr(module, k, v)
    monkeypatch.setitem(sys.modules, "topology", module)


def test_topology_results_reach_the_summary_and_the_damage_field(tmp_path: Path,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    _fake_topology(monkeypatch, build_controller=FakeController)
    scene = load_scene(TERZAGHI, TOPOLOGY)
    res = run(scene, tmp_path / "full")
    s = res.summary
    assert s["critical_pressure_Pa"] == 1.5e6
    assert s["nucleation_time_s"] == pytest.approx(15.0)
    assert s["damaged_area_m2"] == pytest.approx(0.125)  # one triangle of the 0.5 m mesh
    assert s["events"] == 1
    events = json.loads((tmp_path / "full" / "events.json").read_text())
    assert events == {"events": [{"time_s": 15.0, "cells": 1}]}
    before = meshio.read(tmp_path / "full" / "fields" / "step_000002.vtu").cell_data["damage"][0]
    after = meshio.read(tmp_path / "full" / "fields" / "step_000003.vtu").cell_data["damage"][0]
    assert before.sum() == 0.0
    assert after.tolist() == [1.0] + [0.0] * (after.size - 1)
    with pytest.raises(KeyboardInterrupt):
        run(scene, tmp_path / "killed", progress=_kill_after(6))
    resumed = run(scene, tmp_path / "killed", resume=True)
    assert resumed.resumed_from_step == 4
    _same_outputs(tmp_path / "full", tmp_path / "killed")
    assert resumed.summary["critical_pressure_Pa"] == 1.5e6


def test_missing_topology_controller_is_a_clear_failure(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    _fake_topology(monkeypatch)
    scene = load_scene(TERZAGHI, TOPOLOGY)
    with pytest.raises(TopologyUnavailable, match="topology controller not available"):
        run(scene, tmp_path)
    assert issubclass(TopologyUnavailable, RunFailed)
    argv = ["run", str(TERZAGHI), "--out", str(tmp_path), *[a for o in TOPOLOGY for a in ("--set", o)]]
    assert main(argv) == 1
    assert "topology controller not available" in capsys.readouterr().err


def test_missing_fmus_fail_the_run_with_the_export_command(tmp_path: Path) -> None:
    from coupler.fmu_adapter import FmuError

    # a RuntimeError: the CLI turns it into exit code 1 with this message
    with pytest.raises(FmuError, match=r"missing .*mechanics\.fmu.*tdfrac export-fmu"):
        run(load_scene(TERZAGHI, ["time.steps=2", *QUIET]), tmp_path, fmu_dir=tmp_path / "fmus")


# -- adaptive steps ------------------------------------------------------------------------------
ADAPTIVE = ["time.adaptive=true", "time.accuracy=1e-3", "time.steps=200", "output.checkpoint_every=4",
            "output.interval=25 s", *QUIET]


@pytest.mark.parametrize("topology", [False, True], ids=["terzaghi", "terzaghi-fake-topology"])
def test_killed_and_resumed_adaptive_run_is_byte_identical(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                           topology: bool) -> None:
    over = list(ADAPTIVE)
    if topology:
        _fake_topology(monkeypatch, build_controller=FakeController)
        over = [o for o in TOPOLOGY if not o.startswith(("time.steps", "output.checkpoint"))] + over
    scene = load_scene(TERZAGHI, over)
    full, killed = tmp_path / "full", tmp_path / "killed"
    res = run(scene, full)
    k = res.summary["steps"]
    assert k >= 10
    assert res.summary["adaptive"]["accepted"] == k
    assert res.summary["adaptive"]["rejected_error"] > 0  # rollbacks happened before the kill
    # output at every multiple of output.interval, the figure times (10, 50, 250 s) and the end, landed exactly
    end = scene.time.end
    expected = sorted({0.0, end, *(t for t in (10.0, 50.0, 250.0, *(25.0 * np.arange(11))) if t <= end)})
    np.testing.assert_allclose(res.times, expected, rtol=1e-12)
    with pytest.raises(KeyboardInterrupt):
        run(scene, killed, progress=_kill_after(k - 2))
    resumed = run(scene, killed, resume=True)
    assert resumed.resumed_from_step == (k - 2) // 4 * 4
    _same_outputs(full, killed)
    a, b = (json.loads((d / "summary.json").read_text())["adaptive"] for d in (full, killed))
    assert a["step_sizes_s"] == b["step_sizes_s"]  # the same steps, bit for bit
    assert a["rejected_error"] == b["rejected_error"]
    if topology:
        assert resumed.summary["critical_pressure_Pa"] == 1.5e6
        assert a["rejected_event"] >= 1  # the fake nucleation was crossed by too large a step and retaken

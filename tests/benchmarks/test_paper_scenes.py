"""``benchmarks/paper_scenes.py`` feeds the Cost table and the figures of docs/paper-reproduction.md.
On the Griffith scene, cut short: a run with ``topology.on_unsettled = "stop"`` ends at its first
unsettled step as the runner does (status "stopped", the reason, the steps before it), a ``--tag``
keeps the entry and its figure beside the untagged ones, and a bad tag is refused before any run.
"""

from __future__ import annotations

import json

import numpy as np
import pytest


def test_stop_at_the_first_unsettled_step_under_a_tag(tmp_path, script):
    ps = script("paper_scenes")
    docs = tmp_path / "docs"
    sets = ["topology.max_inner_iterations=1", "topology.on_unsettled=stop", "time.end='40 s'",
            "time.steps=40", "schedule.cap='2 MPa'"]
    argv = ["--scene", "pressurized_crack", "--budget", "600", "--clock", "cpu", "--tag", "stop", "--docs", str(docs)]
    assert ps.main(argv + [a for s in sets for a in ("--set", s)]) == 0
    entry = json.loads((docs / "paper-results.json").read_text())["pressurized_crack:stop"]
    assert entry["status"] == "stopped"
    assert "growth not settled" in entry["stop_reason"]
    assert entry["steps"] < entry["steps_planned"] == 40
    assert entry["capped_times_s"] == [entry["time_reached_s"]]
    assert len(entry["cpu_after_step_s"]) == entry["steps"]
    # the per-step work records behind growth_table: events and solves after each step
    assert len(entry["events_after_step"]) == len(entry["solves_after_step"]) == entry["steps"]
    assert entry["events_after_step"][-1] == entry["events"]
    assert np.all(np.diff(entry["solves_after_step"]) >= 0)
    row = ps.growth_table({"pressurized_crack:stop": entry}).splitlines()[-1].split("|")
    # the one capped step (the last) holds the one nucleation the cap of 1 allows
    last = entry["events_after_step"][-1] - entry["events_after_step"][-2]
    assert [c.strip() for c in row[3:4] + row[6:7]] == ["1", str(last)]
    assert (docs / "figures" / "damage_pressurized_crack_stop.png").is_file()
    assert not (docs / "figures" / "damage_pressurized_crack.png").exists()


def test_each_completed_step_is_reported_before_the_next(tmp_path, script):
    """A run killed on the way keeps a provisional entry of the steps it completed."""
    ps = script("paper_scenes")
    reports: list[dict] = []
    sets = ["time.end='3 s'", "time.steps=3"]
    entry = ps.run_scene("pressurized_crack", tmp_path, 600.0, sets, "cpu", progress=reports.append)
    assert [r["steps"] for r in reports] == [1, 2, 3]
    assert entry["steps"] == 3
    assert all(r["status"] == "running" for r in reports)
    assert entry["status"] == "completed"
    assert [len(r["cpu_after_step_s"]) for r in reports] == [1, 2, 3]  # copies, not the growing list
    assert reports[-1]["cpu_after_step_s"] == entry["cpu_after_step_s"]
    assert "critical_pressure_Pa" in reports[-1]  # the controller's summary, as in the final entry
    assert ps.cost_table({"pressurized_crack": reports[-1]}).count("\n") == 1  # header only: not a row


@pytest.mark.slow
def test_the_steady_time_takes_the_runs_overrides(script):
    """A drained bottom and sides shorten the path to a drained boundary from the 5 m block
    height to about the fault's 1 m, so the pressure settles far sooner than with the scene's
    no-flow sides: the overrides must reach the steady-state run (they once did not)."""
    ps = script("paper_scenes")
    scene = ps.ROOT / "scenes" / "stratified_case2.toml"
    drained = [f"boundaries.{side}.flow=drained" for side in ("bottom", "left", "right")]
    t_scene, t_drained = ps.steady_time(scene), ps.steady_time(scene, drained)
    assert t_drained < 0.5 * t_scene  # diffusion time ∝ length²: far below, whatever the details


def test_a_bad_tag_fails_before_any_run(tmp_path, capsys, script):
    ps = script("paper_scenes")
    with pytest.raises(SystemExit):
        ps.main(["--scene", "pressurized_crack", "--tag", "a/b", "--docs", str(tmp_path)])
    assert "--tag 'a/b'" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())

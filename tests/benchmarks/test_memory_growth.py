"""``benchmarks/memory_growth.py`` feeds the Memory table of docs/paper-reproduction.md.
A short Griffith run records the resident size and its peak per step, and the live size after
malloc_trim; a bad step count or scene is refused before any run.
"""

from __future__ import annotations

import json

import pytest


def test_resident_size_and_peak_per_step(tmp_path, script):
    mg = script("memory_growth")
    out = tmp_path / "memory.json"
    assert mg.main(["--scene", "pressurized_crack", "--steps", "2", "--out", str(out)]) == 0
    entry = json.loads(out.read_text())["pressurized_crack"]
    rows = entry["rows"]
    assert [r["step"] for r in rows] == [1, 2]
    # VmHWM is the peak of VmRSS so far: it bounds every reading and never falls
    assert all(r["rss_mib"] <= r["peak_rss_mib"] for r in rows)
    assert rows[0]["peak_rss_mib"] <= rows[1]["peak_rss_mib"]
    # trimming returns free pages only: the live size is positive and at most the peak
    assert 0 < entry["rss_after_trim_mib"] <= rows[-1]["peak_rss_mib"]
    assert "Python 3" in entry["machine"]  # step_breakdown.machine(), as the other benchmarks
    assert entry["complete"] is True


def test_each_step_is_merged_before_the_next(script):
    mg = script("memory_growth")
    reports: list[dict] = []
    entry = mg.run("pressurized_crack", 2, progress=reports.append)
    assert [len(r["rows"]) for r in reports] == [1, 2]  # copies of the rows so far
    assert not any(r["complete"] for r in reports)
    assert entry["complete"] is True
    assert reports[-1]["rows"] == entry["rows"]


@pytest.mark.parametrize(("argv", "message"), [
    (["--scene", "pressurized_crack", "--steps", "0"], "--steps 0: allowed 1..20"),
    (["--scene", "no_such_scene", "--steps", "2"], "--scene 'no_such_scene'"),
])
def test_bad_arguments_fail_before_any_run(tmp_path, capsys, script, argv, message):
    mg = script("memory_growth")
    out = tmp_path / "memory.json"
    with pytest.raises(SystemExit):
        mg.main([*argv, "--out", str(out)])
    assert message in capsys.readouterr().err
    assert not out.exists()

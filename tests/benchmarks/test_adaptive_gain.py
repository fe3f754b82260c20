"""``benchmarks/adaptive_gain.py`` merges rows of separate runs without putting stale ones back.

[TEST_1] a merged row replaces the stored row of its (problem, setting) unless the stored one
finished later; rows without a finish time count as older than any with one, and replace each
other (the behaviour before rows carried the time); other rows are kept.
"""

from __future__ import annotations


def _row(setting: str, cpu: float, finished: str | None = None) -> dict:
    r = {"problem": "insitu_uniaxial", "setting": setting, "cpu_s": cpu}
    if finished is not None:
        r["finished_utc"] = finished
    return r


def test_merge_keeps_the_newer_row_of_each_setting(script):
    merge = script("adaptive_gain").merge_rows
    stored = [_row("fixed paper Δt", 1.0), _row("adaptive 1e-2", 2.0)]
    # a fixed run's directory: its new fixed row, and the stale adaptive row it was copied with
    fixed_run = [_row("fixed paper Δt", 10.0, "2026-12-13T23:41:00Z"), _row("adaptive 1e-2", 2.0)]
    merged = merge(stored, fixed_run)
    # an adaptive run's directory: its new adaptive row, and the stale fixed row
    adaptive_run = [_row("fixed paper Δt", 1.0), _row("adaptive 1e-2", 20.0, "2026-12-13T23:39:00Z")]
    merged = merge(merged, adaptive_run)
    assert {r["setting"]: r["cpu_s"] for r in merged} == {"fixed paper Δt": 10.0, "adaptive 1e-2": 20.0}
    # an older timed row does not replace a newer one; untimed rows replace untimed ones
    assert merge(merged, [_row("fixed paper Δt", 5.0, "2026-12-13T20:00:00Z")]) == merged
    assert merge([_row("x", 1.0)], [_row("x", 3.0)]) == [_row("x", 3.0)]
    assert len(merge(merged, [_row("adaptive 3e-2", 7.0)])) == 3

"""``tdfrac export-fmu`` and ``tdfrac run SCENE --fmu DIR`` on the shipped Terzaghi scene."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from coupler.cli import main

pytestmark = pytest.mark.fmu
pytest.importorskip("fmpy")

SCENE = str(Path(__file__).parents[2] / "scenes" / "terzaghi.toml")


def _probes(path: Path) -> list[list[str]]:
    with (path / "probes.csv").open() as fh:
        return list(csv.reader(fh))


@pytest.mark.parametrize("fmi", ["2", "3"])
def test_export_all_then_run_through_fmus_reproduces_the_in_process_run(tmp_path, fmi, monkeypatch):
    monkeypatch.setenv("TDFRAC_NO_PROGRESS", "1")
    # FMI 2 through plain FMI calls, FMI 3 on the default (same-interpreter fast path)
    monkeypatch.setenv("TDFRAC_FMU_EXCHANGE", "fmi" if fmi == "2" else "auto")
    fmus = tmp_path / "fmus"
    assert main(["export-fmu", SCENE, "--all", "--fmi", fmi, "--out", str(fmus)]) == 0
    assert {p.name for p in fmus.iterdir()} >= {"mechanics.fmu", "flow.fmu", "SystemStructure.ssd", "system.ssp"}
    steps = ["--set", "time.steps=4"]
    assert main(["run", SCENE, *steps, "--fmu", str(fmus), "--out", str(tmp_path / "fmu_run")]) == 0
    assert main(["run", SCENE, *steps, "--out", str(tmp_path / "ref_run")]) == 0
    assert _probes(tmp_path / "fmu_run") == _probes(tmp_path / "ref_run")
    a, b = (json.loads((tmp_path / d / "summary.json").read_text()) for d in ("fmu_run", "ref_run"))
    assert a["steps"] == b["steps"] == 4


@pytest.mark.parametrize("fmi", ["2", "3"])
def test_p2_scene_exchanges_vertex_stress_through_fmus(tmp_path, fmi, monkeypatch):
    # P2 mechanics: the flow takes σ̄ at the cell vertices (flow.stress_exchange = "auto"); the
    # FMUs carry it as three cell fields, tunable as reference, connected in the SSD by vertex
    monkeypatch.setenv("TDFRAC_NO_PROGRESS", "1")
    monkeypatch.setenv("TDFRAC_FMU_EXCHANGE", "fmi")
    mandel = str(Path(SCENE).with_name("mandel.toml"))
    p2 = ["--set", "mechanics.element=P2", "--set", "time.steps=3", "--set", "time.end=75 s"]
    fmus = tmp_path / "fmus"
    assert main(["export-fmu", mandel, "--all", "--fmi", fmi, "--out", str(fmus), *p2[:2]]) == 0
    ssd = (fmus / "SystemStructure.ssd").read_text()
    assert "mean_total_stress_vertices" in ssd
    assert main(["run", mandel, *p2, "--fmu", str(fmus), "--out", str(tmp_path / "fmu_run")]) == 0
    assert main(["run", mandel, *p2, "--out", str(tmp_path / "ref_run")]) == 0
    # the same arithmetic in the same order on both paths: probes equal as printed
    assert _probes(tmp_path / "fmu_run") == _probes(tmp_path / "ref_run")


def test_export_one_component_and_refuse_a_mismatched_scene(tmp_path, capsys):
    out = tmp_path / "one"
    assert main(["export-fmu", SCENE, "--component", "flow", "--fmi", "3", "--out", str(out)]) == 0
    assert [p.name for p in out.iterdir()] == ["flow.fmu"]
    fmus = tmp_path / "fmus"
    assert main(["export-fmu", SCENE, "--all", "--fmi", "3", "--out", str(fmus)]) == 0
    code = main(["run", SCENE, "--set", "time.steps=1", "--set", "material.E='4 GPa'", "--fmu", str(fmus),
                 "--out", str(tmp_path / "bad")])
    assert code == 1
    assert "other material or parameters" in capsys.readouterr().err


def test_bad_exchange_setting_is_refused_before_compute(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("TDFRAC_FMU_EXCHANGE", "shm")
    code = main(["run", SCENE, "--fmu", str(tmp_path), "--out", str(tmp_path / "run")])
    assert code == 2
    assert "TDFRAC_FMU_EXCHANGE" in capsys.readouterr().err

"""Output files: they open with meshio, the summary carries the contract, writes are atomic, no NaN."""

from __future__ import annotations

import csv
import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import meshio
import numpy as np
import pytest

from components import exact
from coupler.output import OutputError, atomic_path, write_json, write_probes_csv
from coupler.run import Result, load_scene, run

SCENES_DIR = Path(__file__).parents[2] / "scenes"
TERZAGHI = SCENES_DIR / "terzaghi.toml"
MANDEL = SCENES_DIR / "mandel.toml"
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def terzaghi_run(tmp_path_factory: pytest.TempPathFactory) -> Result:
    """The shipped Terzaghi scene, 10 steps, every output (figures included)."""
    scene = load_scene(TERZAGHI, ["time.steps=10", "time.end=50 s", "output.every=2",
                                  "output.figure_times=['10 s', '50 s']", "output.checkpoint_every=4"])
    return run(scene, tmp_path_factory.mktemp("terzaghi"))


def test_vtu_series_opens_with_meshio(terzaghi_run: Result) -> None:
    out = terzaghi_run.out
    root = ET.parse(out / "fields.pvd").getroot()
    assert root.get("type") == "Collection"
    datasets = root.findall("./Collection/DataSet")
    times = [float(d.get("timestep")) for d in datasets]
    assert times == pytest.approx([0.0, 10.0, 20.0, 30.0, 40.0, 50.0])
    assert times == pytest.approx(list(terzaghi_run.times))
    for d in datasets:
        m = meshio.read(out / d.get("file"))
        n, nc = len(m.points), len(m.cells_dict["triangle"])
        assert m.point_data["pressure"].shape == (n,)
        assert m.point_data["displacement"].shape == (n, 3)
        for name in ("mean_total_stress", "damage", "permeability"):
            assert m.cell_data[name][0].shape == (nc,)
            assert np.all(np.isfinite(m.cell_data[name][0]))
        np.testing.assert_allclose(m.cell_data["permeability"][0], 9.86e-14)


def test_fields_are_physical(terzaghi_run: Result) -> None:
    """At 50 s (T_v = 0.23) the base pressure is still ≈ p0 = 1 MPa and the top is drained."""
    m = meshio.read(terzaghi_run.out / "fields" / "step_000010.vtu")
    y, p = m.points[:, 1], m.point_data["pressure"]
    assert np.max(np.abs(p[np.isclose(y, 10.0)])) == 0.0
    consts = exact.BiotConstants.from_E_nu(3.7288e9, 0.264, alpha=1.0, biot_modulus=math.inf,
                                           permeability=9.86e-14, viscosity=1e-3)
    expected = exact.terzaghi_pressure(y, 50.0, height=10.0, load=1e6, consts=consts)
    assert np.max(np.abs(p - expected)) < 0.02e6  # 2 % of p0 on a 0.5 m mesh with dt = 5 s


def test_summary_carries_the_contract(terzaghi_run: Result) -> None:
    s = json.loads((terzaghi_run.out / "summary.json").read_text())
    assert s["status"] == "completed"
    assert s["steps"] == 10
    assert len(s["coupling_iterations"]) == 10
    assert all(isinstance(i, int) and i >= 1 for i in s["coupling_iterations"])
    assert s["critical_pressure_Pa"] is None
    assert s["nucleation_time_s"] is None
    assert s["damaged_area_m2"] == 0.0
    assert s["wall_time_s"] > 0
    assert {"python", "numpy", "scipy", "scikit-fem", "meshio", "pint"} <= set(s["versions"])
    assert s["scene"]["material"]["biot_modulus"] == "inf"  # strict JSON: inf as a string
    assert s["scene"]["time"] == {"end": 50.0, "steps": 10}
    assert s == terzaghi_run.summary


def test_probes_csv_has_time_then_one_column_per_probe(terzaghi_run: Result) -> None:
    with (terzaghi_run.out / "probes.csv").open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["time", "p_base", "p_mid", "settlement"]
    data = np.array(rows[1:], dtype=float)
    np.testing.assert_array_equal(data[:, 0], terzaghi_run.times)
    np.testing.assert_array_equal(data[:, 1], terzaghi_run.probes["p_base"])
    assert data[0, 1:].tolist() == [0.0, 0.0, 0.0]
    assert np.all(data[1:, 3] < 0)  # the top settles


def test_figures_are_pngs(terzaghi_run: Result) -> None:
    figs = sorted(p.name for p in (terzaghi_run.out / "figures").iterdir())
    assert figs == ["damage_t10s.png", "damage_t50s.png", "pressure_t10s.png", "pressure_t50s.png", "probes.png"]
    for name in figs:
        assert (terzaghi_run.out / "figures" / name).read_bytes()[:8] == PNG
    assert terzaghi_run.summary["files"]["figures"] == figs


def test_no_temporary_files_are_left(terzaghi_run: Result) -> None:
    leftovers = [p for p in terzaghi_run.out.rglob("*") if ".tmp" in p.name]
    assert leftovers == []


def test_mandel_scene_shows_the_mandel_cryer_rise(tmp_path: Path) -> None:
    res = run(load_scene(MANDEL, ["time.steps=20", "time.end=500 s", "output.vtu=false", "output.figures=false"]),
              tmp_path)
    consts = exact.BiotConstants(lam=1.65e9, mu=2.475e9, alpha=1.0, biot_modulus=1.65e10,
                                 permeability=9.869e-14, viscosity=1e-3)
    p0 = exact.mandel_initial_pressure(a=100.0, force=6e8, consts=consts)
    centre = res.probes["p_centre"]
    assert centre[-1] / p0 == pytest.approx(1.054, abs=0.01)  # physics.md §3.3: p(0, 500 s)/p0 = 1.05379
    assert centre[-1] > centre[1]


# -- atomic writes and NaN --------------------------------------------------------------------
def test_a_failed_write_keeps_the_previous_file(tmp_path: Path) -> None:
    target = tmp_path / "probes.csv"
    write_probes_csv(target, ["a"], [[0.0, 1.0]])
    before = target.read_text()

    def killed_while_writing() -> None:
        with atomic_path(target) as tmp:
            tmp.write_text("time,a\n0.0,")  # half written
            raise RuntimeError("killed")

    with pytest.raises(RuntimeError, match="killed"):
        killed_while_writing()
    assert target.read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["probes.csv"]


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_nan_is_never_written(tmp_path: Path, bad: float) -> None:
    with pytest.raises(OutputError, match=r"non-finite value"):
        write_probes_csv(tmp_path / "probes.csv", ["a"], [[0.0, 1.0], [1.0, bad]])
    with pytest.raises(OutputError, match=r"summary\.x\[1\]"):
        write_json(tmp_path / "summary.json", {"x": [1.0, bad]})
    assert list(tmp_path.iterdir()) == []


def test_nan_in_a_field_fails_the_run_with_a_message(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from coupler import run as run_module

    real = run_module._Runner._snapshot

    def poisoned(self):
        snap = real(self)
        if self.book.step >= 2:
            snap["pressure"] = snap["pressure"].copy()
            snap["pressure"][3] = math.nan
        return snap

    monkeypatch.setattr(run_module._Runner, "_snapshot", poisoned)
    scene = load_scene(TERZAGHI, ["time.steps=4", "output.figures=false"])
    with pytest.raises(OutputError, match=r"pressure in step_000002\.vtu: non-finite value nan at index 3"):
        run(scene, tmp_path)
    assert not (tmp_path / "fields" / "step_000002.vtu").exists()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "failed"
    assert "non-finite" in summary["error"]

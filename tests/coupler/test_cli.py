"""The ``tdfrac`` command line: exit codes, bad input without tracebacks, --set, --probe, show, progress."""

from __future__ import annotations

import contextlib
import copy
import csv
import io
import json
import math
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path
from typing import Any

import meshio
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from matplotlib.tri import LinearTriInterpolator, TrapezoidMapTriFinder, Triangulation

from coupler import cli
from coupler.cli import main

SCENES_DIR = Path(__file__).parents[2] / "scenes"
TERZAGHI = SCENES_DIR / "terzaghi.toml"
FAST = ["--set", "time.steps=6", "--set", "output.figures=false", "--set", "output.checkpoint_every=0"]


def _run_main(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse: --help and usage errors
            code = int(exc.code or 0)
    return code, out.getvalue(), err.getvalue()


# -- a tiny TOML writer for generated scenes --------------------------------------------------
def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, int | str):
        # JSON string escapes are TOML escapes too; TOML also forbids a raw DEL
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f") if isinstance(v, str) else str(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"


def _toml(raw: dict[str, Any]) -> str:
    return "\n".join(f"{json.dumps(k)} = {_toml_value(v)}" for k, v in raw.items()) + "\n"


BASE = tomllib.loads(TERZAGHI.read_text())
TEXT = st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=6)


def test_toml_writer_round_trips_the_shipped_scene() -> None:
    assert tomllib.loads(_toml(BASE)) == BASE
    odd = {"s": "a\x7f\x00\n\"\\é\U0001f600", "f": [math.inf, -0.0], "t": {"x y": True}}
    assert tomllib.loads(_toml(odd)) == odd


# -- hypothesis: bad scenes ---------------------------------------------------------------------
SECTIONS = [(), ("domain",), ("mesh",), ("material",), ("fluid",), ("load",), ("time",), ("coupling",),
            ("output",), ("boundaries", "top"), ("output", "probes", "p_mid"), ("topology",), ("schedule",)]
# leaf → values that are invalid for it (wrong type or out of range)
BAD_LEAVES: dict[tuple[str, ...], st.SearchStrategy] = {
    ("material", "E"): st.one_of(st.floats(max_value=0.0), st.just("10 m"), st.booleans(), st.lists(st.floats())),
    ("material", "nu"): st.one_of(st.floats(min_value=0.5), st.floats(max_value=0.0), TEXT),
    ("material", "alpha"): st.one_of(st.floats(min_value=1.0, exclude_min=True), st.floats(max_value=-1e-9)),
    ("material", "permeability"): st.one_of(st.floats(max_value=0.0), st.just("1 GPa"), st.just("inf")),
    ("material", "biot_modulus"): st.one_of(st.floats(max_value=0.0), st.just("-inf"), st.dictionaries(
        st.sampled_from("ab"), st.integers(), min_size=1)),
    ("fluid", "viscosity"): st.one_of(st.floats(max_value=0.0), st.just("1 m"), st.just(math.nan)),
    ("domain", "width"): st.one_of(st.floats(max_value=0.0), st.just("wide")),
    ("domain", "height"): st.one_of(st.floats(max_value=0.0), st.just([1, 2])),
    ("mesh", "size"): st.one_of(st.floats(max_value=0.0), st.just("0 m")),
    ("load", "traction"): st.one_of(st.floats(max_value=-1e-9), st.just("1 m/s")),
    ("time", "end"): st.one_of(st.floats(max_value=0.0), st.just("-1 h"), st.just(math.inf)),
    ("time", "steps"): st.one_of(st.integers(max_value=0), st.floats(allow_nan=False), st.just("10")),
    ("coupling", "scheme"): TEXT.filter(lambda s: s not in (
        "fixed_stress", "fixed_strain", "drained", "undrained", "monolithic")),
    ("coupling", "max_iterations"): st.one_of(st.integers(max_value=0), st.just(2.5)),
    ("output", "every"): st.one_of(st.integers(max_value=0), st.booleans()),
    ("boundaries", "top", "flow"): st.sampled_from(["drain", "open", 1, ""]),
    ("output", "probes", "p_mid", "at"): st.one_of(st.just([0.5]), st.just([50.0, 5.0]), st.just("x")),
}


def _leaf_key(path: tuple[str, ...]) -> str:
    return ".".join(path)


def _assert_bad_input(raw: dict[str, Any], expected_path: str) -> None:
    with tempfile.TemporaryDirectory() as d:
        scene = Path(d) / "bad.toml"
        scene.write_text(_toml(raw))
        code, _, err = _run_main(["validate", str(scene)])
    assert code == 2, err
    assert expected_path in err
    assert "Traceback" not in err


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(section=st.sampled_from(SECTIONS),
       key=st.from_regex(r"[a-z][a-z_]{0,8}_zz", fullmatch=True), value=st.integers() | TEXT)
def test_unknown_keys_exit_2_with_key_path(section: tuple[str, ...], key: str, value: Any) -> None:
    """Keys ending in ``_zz`` are never valid; they may sit in any table of the scene."""
    raw = copy.deepcopy(BASE)
    node = raw
    for part in section:
        node = node.setdefault(part, {})
    node[key] = value
    _assert_bad_input(raw, _leaf_key((*section, key)))


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_bad_types_and_ranges_exit_2_with_key_path(data: st.DataObject) -> None:
    path = data.draw(st.sampled_from(sorted(BAD_LEAVES)))
    value = data.draw(BAD_LEAVES[path])
    raw = copy.deepcopy(BASE)
    node = raw
    for part in path[:-1]:
        node = node[part]
    node[path[-1]] = value
    _assert_bad_input(raw, _leaf_key(path))


@settings(max_examples=30, deadline=None)
@given(path=st.sampled_from(sorted(BAD_LEAVES)), data=st.data())
def test_bad_set_overrides_exit_2_with_key_path(path: tuple[str, ...], data: st.DataObject) -> None:
    value = data.draw(BAD_LEAVES[path])
    code, _, err = _run_main(["validate", str(TERZAGHI), "--set", f"{_leaf_key(path)}={_toml_value(value)}"])
    assert code == 2, err
    assert _leaf_key(path) in err
    assert "Traceback" not in err


def test_bad_scene_through_the_real_entry_point_has_no_traceback(tmp_path: Path) -> None:
    raw = copy.deepcopy(BASE)
    raw["material"]["nu"] = 0.7
    raw["materail"] = {"E": 1}
    scene = tmp_path / "bad.toml"
    scene.write_text(_toml(raw))
    proc = subprocess.run([sys.executable, "-m", "coupler", "validate", str(scene)],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 2
    assert "material.nu: out of range: must be < 0.5 (got 0.7)" in proc.stderr
    assert "materail: unknown key; did you mean 'material'?" in proc.stderr
    assert "Traceback" not in proc.stderr


# -- help and exit codes ------------------------------------------------------------------------
@pytest.mark.parametrize("argv", [["--help"], ["run", "--help"], ["validate", "--help"], ["show", "--help"]])
def test_help_on_every_command(argv: list[str]) -> None:
    code, out, _ = _run_main(argv)
    assert code == 0
    assert out.startswith("usage: tdfrac")


@pytest.mark.parametrize(("argv", "fragment"), [
    (["validate", "/no/such/scene.toml"], "scene file not found"),
    (["run", str(TERZAGHI), "--probe", "p1=pressure"], "expected NAME=FIELD@X,Y"),
    (["run", str(TERZAGHI), "--set", "material.E"], "expected key.path=value"),
    (["run", "--resume"], "give a scene file, or --resume DIR"),
    (["frobnicate"], "invalid choice"),
])
def test_bad_arguments_exit_2(argv: list[str], fragment: str) -> None:
    code, _, err = _run_main(argv)
    assert code == 2
    assert fragment in err
    assert "Traceback" not in err


def test_failed_run_exits_1_with_the_coupling_message(tmp_path: Path) -> None:
    code, _, err = _run_main(["run", str(TERZAGHI), "--out", str(tmp_path), *FAST,
                              "--set", "coupling.max_iterations=2"])
    assert code == 1
    assert "run failed: fixed_stress coupling did not converge in 2 iterations" in err
    assert "Traceback" not in err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "failed"
    assert "did not converge" in summary["error"]


def test_successful_run_exits_0(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "coupler", "run", str(TERZAGHI), "--out", str(tmp_path), *FAST],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    assert "completed 6 steps" in proc.stdout
    assert proc.stderr == ""  # no progress bar when stderr is not a terminal


def test_a_run_with_unsettled_growth_says_so(tmp_path: Path) -> None:
    """Steps stopped at the cap of nucleations (growth not settled at frozen pressure) are counted
    in summary.json and named on stdout, not only warned about."""
    scene = SCENES_DIR / "pressurized_crack.toml"
    code, out, err = _run_main(["run", str(scene), "--out", str(tmp_path),
                                "--set", "topology.max_inner_iterations=1"])
    assert code == 0, err
    topo = json.loads((tmp_path / "summary.json").read_text())["topology"]
    assert topo["capped_steps"] == len(topo["capped_times_s"]) > 0
    assert f"note: {topo['capped_steps']} step(s) stopped at topology.max_inner_iterations" in out


def test_on_unsettled_stop_ends_the_run_after_the_first_unsettled_step(tmp_path: Path) -> None:
    """``topology.on_unsettled = "stop"``: a scene that only needs p_c and the onset of growth ends
    at the first step whose growth did not settle, with its outputs written for that step, status
    "stopped" and the reason; a resumed run goes on and stops at the next such step. A bad value is
    refused before any compute with the key and the allowed values."""
    scene = SCENES_DIR / "pressurized_crack.toml"
    sets = ["--set", "topology.max_inner_iterations=1", "--set", "topology.on_unsettled=stop",
            "--set", "time.end='40 s'", "--set", "time.steps=40", "--set", "schedule.cap='2 MPa'",
            "--set", "output.checkpoint_every=10"]
    code, out, err = _run_main(["run", str(scene), "--out", str(tmp_path), *sets])
    assert code == 0, err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "stopped"
    assert summary["steps"] < 40
    first = summary["topology"]["capped_times_s"]
    assert first == [summary["time_s"]]  # it stopped at the first unsettled step
    assert "growth not settled" in summary["stop_reason"]
    assert summary["output_times_s"][-1] == summary["time_s"]  # that step's outputs are written
    assert out.startswith(f"stopped (growth not settled at t = {summary['time_s']:g} s")

    code, out, err = _run_main(["run", "--resume", str(tmp_path)])
    assert code == 0, err
    resumed = json.loads((tmp_path / "summary.json").read_text())
    assert resumed["status"] == "stopped"
    assert resumed["steps"] > summary["steps"]
    assert resumed["topology"]["capped_times_s"] == [*first, resumed["time_s"]]

    code, _, err = _run_main(["run", str(scene), "--out", str(tmp_path / "bad"),
                              "--set", "topology.on_unsettled=halt"])
    assert code == 2
    assert "topology.on_unsettled" in err
    assert "'continue', 'stop'" in err
    assert "halt" in err


# -- --set and --probe ---------------------------------------------------------------------------
def test_set_changes_the_run(tmp_path: Path) -> None:
    code, _, err = _run_main(["run", str(TERZAGHI), "--out", str(tmp_path), *FAST,
                              "--set", "material.biot_modulus=1e9", "--set", "time.end=60 s"])
    assert code == 0, err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["scene"]["material"]["biot_modulus"] == 1e9
    assert summary["scene"]["time"] == {"end": 60.0, "steps": 6}
    assert summary["time_s"] == pytest.approx(60.0)


def _probe_rows(path: Path) -> list[dict[str, float]]:
    with path.open() as fh:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(fh)]


def test_probe_values_match_the_fields_at_those_points(tmp_path: Path) -> None:
    probes = {"node_p": ("pressure", (1.0, 5.0)), "mid_p": ("pressure", (0.3, 6.2)),
              "ux": ("displacement_x", (0.7, 3.3)), "uy": ("displacement_y", (0.2, 8.9)),
              "sig": ("mean_total_stress", (0.4, 1.1)), "dmg": ("damage", (0.5, 4.4))}
    argv = ["run", str(TERZAGHI), "--out", str(tmp_path), *FAST, "--set", "output.every=3"]
    for name, (fld, (x, y)) in probes.items():
        argv += ["--probe", f"{name}={fld}@{x},{y}"]
    code, _, err = _run_main(argv)
    assert code == 0, err
    rows = _probe_rows(tmp_path / "probes.csv")
    header = (tmp_path / "probes.csv").read_text().splitlines()[0].split(",")
    assert header[:1] == ["time"]
    assert set(header[1:]) == {"p_base", "p_mid", "settlement", *probes}
    assert [r["time"] for r in rows] == pytest.approx([0.0, 125.0, 250.0])
    mesh = meshio.read(tmp_path / "fields" / "step_000006.vtu")
    tri = Triangulation(mesh.points[:, 0], mesh.points[:, 1], mesh.cells_dict["triangle"])
    finder = TrapezoidMapTriFinder(tri)
    last = rows[-1]
    for name, (fld, (x, y)) in probes.items():
        if fld in ("mean_total_stress", "damage"):
            expected = mesh.cell_data[fld][0][int(finder(x, y))]
        else:
            values = mesh.point_data["pressure"] if fld == "pressure" else \
                mesh.point_data["displacement"][:, "xy".index(fld[-1])]
            expected = float(LinearTriInterpolator(tri, values, trifinder=finder)(x, y))
        assert last[name] == pytest.approx(expected, rel=1e-10, abs=1e-12 * (1 + abs(expected))), name
    node = int(np.argmin(np.hypot(mesh.points[:, 0] - 1.0, mesh.points[:, 1] - 5.0)))
    assert last["node_p"] == pytest.approx(mesh.point_data["pressure"][node], rel=1e-13)


def test_probe_outside_the_domain_is_bad_input(tmp_path: Path) -> None:
    code, _, err = _run_main(["run", str(TERZAGHI), "--out", str(tmp_path), "--probe", "far=pressure@3,5"])
    assert code == 2
    assert "output.probes.far.at: must lie inside the domain (got [3.0, 5.0])" in err


# -- show and progress ---------------------------------------------------------------------------
def test_show_writes_a_png(tmp_path: Path) -> None:
    png = tmp_path / "scene.png"
    code, out, err = _run_main(["show", str(TERZAGHI), "--out", str(png), "--set",
                                "well.segment=[[0.0, 0.0], [0.5, 0.0]]", "--set",
                                "fault={center=[0.5, 5.0], length=0.6, width=0.1, angle=30}", "--set",
                                "mesh.refine=[{shape='fault', margin=0.1, size=0.05}]"])
    assert code == 0, err
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert str(png) in out


class _FakeTTY(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_bar_only_on_a_terminal(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv("TDFRAC_NO_PROGRESS", raising=False)
    monkeypatch.setattr(sys, "stderr", io.StringIO())
    assert cli._progress_bar()[0] is None
    tty = _FakeTTY()
    monkeypatch.setattr(sys, "stderr", tty)
    assert main(["run", str(TERZAGHI), "--out", str(tmp_path), *FAST]) == 0
    text = tty.getvalue()
    assert "6/6" in text
    assert "t = 250/250 s" in text
    assert "coupling iterations" in text


def test_adaptive_run_through_the_cli_shows_its_steps(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv("TDFRAC_NO_PROGRESS", raising=False)
    tty = _FakeTTY()
    monkeypatch.setattr(sys, "stderr", tty)
    argv = ["run", str(TERZAGHI), "--out", str(tmp_path), *FAST, "--set", "time.adaptive=true",
            "--set", "time.accuracy=1e-2", "--set", "output.vtu=false"]
    assert main(argv) == 0
    text = tty.getvalue()
    assert "adaptive dt = " in text
    assert "t = 250/250 s" in text
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["steps"] == s["adaptive"]["accepted"] == len(s["coupling_iterations"])
    assert s["solves"] >= s["steps"]
    code, _, err = _run_main(["run", str(TERZAGHI), "--out", str(tmp_path / "bad"), "--set", "time.adaptive=true",
                              "--set", "time.dt_min=1 h"])
    assert code == 2
    assert "time.dt_min: out of range: must be < time.end = 250 s (got 3600.0)" in err

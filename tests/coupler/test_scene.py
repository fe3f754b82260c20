"""Scenes: shipped files validate, units, ranges, key paths, overrides, and what build makes of them."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from components.mechanics import RigidPlate, Traction
from coupler.build import build_components, build_simulation
from coupler.cli import main
from coupler.scene import SceneError, load_scene, scene_from_dict, scene_to_dict

SCENES_DIR = Path(__file__).parents[2] / "scenes"
SCENES = sorted(SCENES_DIR.glob("*.toml"))
TERZAGHI = SCENES_DIR / "terzaghi.toml"
MANDEL = SCENES_DIR / "mandel.toml"


def _error(path: Path, overrides: list) -> SceneError:
    with pytest.raises(SceneError) as info:
        load_scene(path, overrides)
    return info.value


# -- shipped scenes ------------------------------------------------------------------------
@pytest.mark.parametrize("path", SCENES, ids=lambda p: p.stem)
def test_every_shipped_scene_validates(path: Path) -> None:
    scene = load_scene(path)
    comps = build_components(scene)
    assert comps.domain.n_cells > 0
    assert comps.material.n_cells == comps.domain.n_cells
    assert main(["validate", str(path)]) == 0


@pytest.mark.parametrize(("path", "load_key"), [(TERZAGHI, "traction"), (MANDEL, "force")], ids=["terzaghi", "mandel"])
def test_shipped_scenes_use_the_issue_key_names(path: Path, load_key: str) -> None:
    raw = tomllib.loads(path.read_text())
    for section, keys in {"material": ("E", "nu", "alpha", "biot_modulus", "permeability"),
                          "fluid": ("viscosity",), "domain": ("width", "height"), "load": (load_key,),
                          "time": ("end", "steps"), "mesh": ("size",)}.items():
        for key in keys:
            assert key in raw[section], f"{section}.{key}"


def test_mandel_scene_is_the_quarter_with_its_conditions() -> None:
    scene = load_scene(MANDEL)
    assert scene.domain.origin == (0.0, 0.0)
    assert (scene.domain.width, scene.domain.height) == (100.0, 10.0)
    assert {b.name: (b.mechanics, b.flow) for b in scene.boundaries} == {
        "left": ("roller", "no_flow"), "bottom": ("roller", "no_flow"),
        "right": ("free", "drained"), "top": ("free", "no_flow")}
    bcs = build_components(scene).mechanics.boundary_conditions
    assert RigidPlate(boundary="top", force=6e8) in bcs
    m = scene.material
    assert (m.E, m.nu, m.alpha, m.biot_modulus, m.permeability) == (5.94e9, 0.2, 1.0, 1.65e10, 9.869e-14)


def test_terzaghi_load_is_a_compressive_top_traction() -> None:
    comps = build_components(load_scene(TERZAGHI, ["load.traction=2 MPa"]))
    assert Traction(boundary="top", traction=(0.0, -2e6)) in comps.mechanics.boundary_conditions
    assert comps.flow.drained == ("top",)


# -- units -----------------------------------------------------------------------------------
@pytest.mark.parametrize(("override", "attr", "expected"), [
    ("material.E=10 GPa", ("material", "E"), 1e10),
    ("material.permeability=1 mD", ("material", "permeability"), 9.869233e-16),
    ("material.permeability=40 mD", ("material", "permeability"), 40 * 9.869233e-16),
    ("time.end=24 h", ("time", "end"), 86400.0),
    ("schedule.rate=0.6667 MPa/h", ("schedule", "rate"), 0.6667e6 / 3600),
    ("fluid.viscosity=1 cP", ("fluid", "viscosity"), 1e-3),
    ("domain.width='150 cm'", ("domain", "width"), 1.5),
    ("material.biot_modulus=inf", ("material", "biot_modulus"), math.inf),
    ("material.biot_modulus='inf'", ("material", "biot_modulus"), math.inf),
    ("schedule.cap=8e6", ("schedule", "cap"), 8e6),
], ids=lambda v: v if isinstance(v, str) else None)
def test_quantities_are_si_numbers_or_strings_with_units(override: str, attr: tuple[str, str],
                                                         expected: float) -> None:
    scene = load_scene(TERZAGHI, [override])
    assert getattr(getattr(scene, attr[0]), attr[1]) == pytest.approx(expected, rel=1e-12)


def test_fault_angle_is_in_degrees() -> None:
    fault = {"center": [0.5, 5.0], "length": 0.6, "width": 0.2}
    for angle, expected in ((30, 30.0), ("30 deg", 30.0), ("0.5 rad", math.degrees(0.5))):
        scene = load_scene(TERZAGHI, [("fault", {**fault, "angle": angle})])
        assert scene.fault.angle == pytest.approx(expected)


@pytest.mark.parametrize(("value", "fragment"), [
    ("10 m", "not compatible with Pa"), ("10", "needs a unit"), ("ten GPa", "cannot read"),
    (True, "expected a number"), ([1.0], "expected a number"), (math.nan, "finite"), (math.inf, "finite"),
])
def test_bad_quantities_name_path_and_value(value: object, fragment: str) -> None:
    err = _error(TERZAGHI, [("material.E", value)])
    assert "material.E" in str(err)
    assert fragment in str(err)
    assert repr(value) in str(err)


# -- ranges, types, unknown keys ------------------------------------------------------------
FAULT = {"center": [0.5, 5.0], "length": 0.6, "width": 0.1, "angle": 30}


@pytest.mark.parametrize(("path", "value"), [
    ("material.nu", 0.5), ("material.nu", 0.0), ("material.E", -1.0), ("material.alpha", 1.5),
    ("material.permeability", 0.0), ("material.biot_modulus", "-1 GPa"), ("fluid.viscosity", "-1 Pa*s"),
    ("time.end", 0.0), ("time.steps", 0), ("mesh.size", "0 m"), ("domain.height", -1.0),
    ("fault", {**FAULT, "width": 0.0}), ("fault", {**FAULT, "length": "-1 m"}),
    ("coupling.relaxation", 3.0), ("coupling.max_iterations", 0), ("topology.rho0", 1.0),
])
def test_out_of_range_values_are_rejected_with_key_path(path: str, value: object) -> None:
    err = _error(TERZAGHI, [(path, value)])
    assert len(err.issues) == 1
    issue = err.issues[0]
    assert issue.path.startswith(path)
    assert "out of range" in issue.message
    assert issue.path in str(err)
    assert "got" in str(err)


@pytest.mark.parametrize(("path", "value", "fragment"), [
    ("time.steps", 2.5, "expected an integer"), ("time.steps", "10", "expected an integer"),
    ("output.vtu", 1, "expected true or false"), ("coupling.scheme", "fixed-stress", "did you mean 'fixed_stress'"),
    ("mechanics.element", "P3", "allowed: 'P1', 'P2'"), ("domain.origin", [0.0], "list of 2"),
    ("boundaries.top", 3, "expected a table"), ("output.fields", ["pressure", "velocity"], "output.fields[1]"),
])
def test_wrong_types_are_rejected_with_key_path(path: str, value: object, fragment: str) -> None:
    err = _error(TERZAGHI, [(path, value)])
    assert path in str(err)
    assert fragment in str(err)


@pytest.mark.parametrize(("key", "suggestion"), [
    ("material.permeabilty", "material.permeability"), ("coupling.accelertion", "coupling.acceleration"),
    ("matrial.E", "material"), ("output.checkpoint_evry", "output.checkpoint_every"),
    ("boundaries.top.mechanic", "boundaries.top.mechanics"),
])
def test_unknown_keys_suggest_the_closest_valid_key(key: str, suggestion: str) -> None:
    err = _error(TERZAGHI, [(key, 1)])
    assert f"{key.split('.E')[0]}: unknown key; did you mean {suggestion!r}?" in str(err)


def test_unknown_boundary_names_suggest_the_closest() -> None:
    err = _error(TERZAGHI, [("boundaries.bottm.mechanics", "fixed")])
    assert "boundaries.bottm" in str(err)
    assert "did you mean 'bottom'" in str(err)


def test_all_problems_are_reported_together() -> None:
    err = _error(TERZAGHI, ["material.nu=0.7", "time.steps=0", "fluid.viscosty=1"])
    assert sorted(i.path for i in err.issues) == ["fluid.viscosty", "material.nu", "time.steps"]


@pytest.mark.parametrize(("overrides", "path", "fragment"), [
    ([("output.probes.far", {"field": "pressure", "at": [5.0, 5.0]})], "output.probes.far.at", "inside the domain"),
    (["boundaries.top.mechanics=roller"], "boundaries.top.mechanics", "carries load"),
    ([("well", {"segment": [[0.2, 0.5], [0.4, 0.5]]})], "well.segment[0]", "on the domain boundary"),
    ([("well", {"center": [0.5, 5.0]})], "well.radius", "needs both"),
    ([("mesh.refine", [{"shape": "fault", "size": 0.1}])], "mesh.refine[0].shape", "[fault]"),
    ([("mesh.refine", [{"shape": "disc", "center": [0.5, 5], "radius": 1, "x_min": 0, "size": 0.1}])],
     "mesh.refine[0].x_min", "not used by shape 'disc'"),
    (["topology.enabled=true", ("fault", FAULT)], "topology.fracture_energy", "required"),
    (["topology.enabled=true", "topology.fracture_energy=100"], "topology.delta", "[fault]"),
    (["coupling.scheme=undrained"], "coupling.scheme", "finite material.biot_modulus"),
    ([("material.noise", {"seed": 1, "tau_e": 2.0})], "material.noise.tau_e", "must be < 1"),
    ([("material.layers", [{"name": "a", "y_min": 5, "y_max": 2}])], "material.layers[0].y_max", "> y_min"),
])
def test_cross_checks_name_the_key_path(overrides: list, path: str, fragment: str) -> None:
    err = _error(TERZAGHI, overrides)
    assert any(i.path == path and fragment in i.message for i in err.issues), str(err)


ADAPTIVE = "time.adaptive=true"


@pytest.mark.parametrize(("overrides", "path", "value", "fragment"), [
    ([ADAPTIVE, "time.accuracy=2"], "time.accuracy", 2, "out of range: must be < 0.5"),
    ([ADAPTIVE, "time.accuracy=0"], "time.accuracy", 0, "out of range: must be > 0"),
    ([ADAPTIVE, "time.accuracy='x'"], "time.accuracy", "x", "cannot read a quantity"),
    ([ADAPTIVE, "time.dt_min=-1"], "time.dt_min", -1, "must be > 0 s"),
    ([ADAPTIVE, "time.dt_min=300 s"], "time.dt_min", 300.0, "must be < time.end = 250 s"),
    ([ADAPTIVE, "time.dt_min=10 s", "time.dt_max=1 s"], "time.dt_max", 1.0, "must be >= time.dt_min = 10 s"),
    ([ADAPTIVE, "time.dt_max=10 s", "time.event_dt=20 s"], "time.event_dt", 20.0, "in [dt_min, dt_max]"),
    ([ADAPTIVE, "time.coupling_fraction=1.5"], "time.coupling_fraction", 1.5, "must be <= 1"),
    ([ADAPTIVE, "time.pressure_scale=0 Pa"], "time.pressure_scale", "0 Pa", "must be > 0 Pa"),
    (["time.accuracy=1e-4"], "time.accuracy", 1e-4, "no effect unless time.adaptive = true"),
    (["time.dt_max=1 s"], "time.dt_max", 1.0, "no effect unless time.adaptive = true"),
    (["output.interval=10 s"], "output.interval", 10.0, "needs time.adaptive = true"),
    ([ADAPTIVE, "time.adaptve=true"], "time.adaptve", True, "did you mean 'time.adaptive'"),
], ids=lambda x: x if isinstance(x, str) else None)
def test_bad_adaptive_keys_name_key_value_and_range(overrides: list, path: str, value: object, fragment: str) -> None:
    err = _error(TERZAGHI, overrides)
    hit = [i for i in err.issues if i.path == path]
    assert hit, str(err)
    assert fragment in hit[0].message, str(err)
    assert hit[0].value == value


def test_adaptive_keys_are_read_in_si_and_the_accuracy_sets_the_controls() -> None:
    from coupler.build import build_adaptive_settings

    scene = load_scene(TERZAGHI, [ADAPTIVE, "time.accuracy='1e-3'", "time.dt_min=1 ms", "time.dt_max=1 min"])
    a = build_adaptive_settings(scene)
    assert (a.accuracy, a.dt_min, a.dt_max) == (1e-3, 1e-3, 60.0)
    assert a.coupling_fraction == 0.1
    assert a.coupling_floor == scene.coupling.rel_tol
    assert a.p_ref is None  # no schedule: the largest |p| after the first step
    assert scene_from_dict(scene_to_dict(scene)) == scene
    ramp = load_scene(SCENES_DIR / "insitu_uniaxial.toml", [ADAPTIVE, "time.accuracy=1e-2"])
    b = build_adaptive_settings(ramp)
    # p_ref = |p̄(end)| = the 8 MPa cap; event_dt: the ramp (2/3 MPa/h) moves p̄ by accuracy·p_ref
    assert b.p_ref == 8e6
    assert b.event_dt == pytest.approx(1e-2 * 8e6 / (0.6666667e6 / 3600), rel=1e-12)


# -- overrides ---------------------------------------------------------------------------------
def test_set_overrides_merge_before_validation() -> None:
    base = load_scene(TERZAGHI)
    s = load_scene(TERZAGHI, ["material.E=7 GPa", "coupling.scheme=monolithic", "output.every=5",
                              "output.fields=['pressure']"])
    assert (s.material.E, s.coupling.scheme, s.output.every, s.output.fields) == (7e9, "monolithic", 5, ("pressure",))
    assert s.material.nu == base.material.nu
    assert s.time == base.time
    err = _error(TERZAGHI, ["material.E=-7 GPa"])
    assert err.issues[0].path == "material.E"


def test_set_reaches_array_entries_and_creates_tables() -> None:
    layers = [{"name": "upper", "y_min": 5.0, "E": "6 GPa"}]
    s = load_scene(TERZAGHI, [("material.layers", layers), "material.layers[0].nu=0.3",
                              "well.segment=[[0.0, 0.0], [0.5, 0.0]]"])
    assert s.material.layers[0].nu == 0.3
    assert s.material.layers[0].E == 6e9
    assert s.well.segment == ((0.0, 0.0), (0.5, 0.0))
    with pytest.raises(SceneError, match=r"material\.layers\[3\] is not an existing array entry"):
        load_scene(TERZAGHI, [("material.layers", layers), "material.layers[3].nu=0.3"])
    with pytest.raises(SceneError, match=r"material\.E is not a table"):
        load_scene(TERZAGHI, ["material.E.x=1"])
    with pytest.raises(SceneError, match=r"expected key\.path=value"):
        load_scene(TERZAGHI, ["material.E"])


@pytest.mark.parametrize("path", SCENES, ids=lambda p: p.stem)
def test_resolved_scene_round_trips_as_strict_json(path: Path) -> None:
    scene = load_scene(path, ["material.biot_modulus=inf"])
    data = json.loads(json.dumps(scene_to_dict(scene), allow_nan=False))
    assert scene_from_dict(data) == scene


# -- build ---------------------------------------------------------------------------------------
def test_layers_regions_and_seeded_noise_give_per_cell_values() -> None:
    noise = {"seed": 7, "tau_p": 0.5, "tau_e": 0.8, "amplitude": 0.5}
    scene = load_scene(TERZAGHI, [
        ("material.layers", [{"name": "upper", "y_min": 5.0, "E": "7.4576 GPa", "permeability": "4.93e-14 m^2"}]),
        ("material.regions", [{"name": "lens", "shape": "disc", "center": [0.5, 2.0], "radius": 0.8, "alpha": 0.5}]),
        ("material.noise", noise)])
    c = build_components(scene)
    y = c.domain.centroids[:, 1]
    s = np.random.default_rng(7).uniform(0.0, 0.5, c.domain.n_cells)
    E0 = np.where(y >= 5.0, 7.4576e9, 3.7288e9)
    k0 = np.where(y >= 5.0, 4.93e-14, 9.86e-14)
    np.testing.assert_allclose(c.material.E, E0 * (1 - 0.8 * s), rtol=1e-14)
    np.testing.assert_allclose(c.material.permeability, k0 * (1 - 0.5 * s), rtol=1e-14)
    lens = np.hypot(c.domain.centroids[:, 0] - 0.5, y - 2.0) <= 0.8
    assert lens.any()
    assert np.all(c.material.alpha[lens] == 0.5)
    assert np.all(c.material.alpha[~lens] == 1.0)
    again = build_components(scene).material
    np.testing.assert_array_equal(again.E, c.material.E)  # seeded


def _segment_distance(x: np.ndarray, center: np.ndarray, angle_deg: float, length: float) -> tuple[np.ndarray, ...]:
    """Along- and across-coordinates of points x relative to the fault, and the distance to its segment."""
    th = math.radians(angle_deg)
    rel = x - center
    along, across = rel @ [math.cos(th), math.sin(th)], rel @ [-math.sin(th), math.cos(th)]
    return along, across, np.hypot(along - np.clip(along, -length / 2, length / 2), across)


@pytest.mark.parametrize("shape", ["stadium", "rectangle"])
def test_fault_band_is_refined_and_starts_damaged(shape: str) -> None:
    import topology

    scene = load_scene(TERZAGHI, [("fault", {**FAULT, "shape": shape}),
                                  ("mesh.refine", [{"shape": "fault", "margin": 0.1, "size": 0.05}]),
                                  "topology.rho0=1e-4", "topology.permeability_contrast=100"])
    sim = build_simulation(scene)
    d = sim.domain
    cells = d.regions["fault"]
    assert cells.size > 0
    along, across, dist = _segment_distance(d.centroids, np.array([0.5, 5.0]), 30.0, 0.6)
    # the geometric definition, written out independently of coupler.build (1e-12: round-off of the rotation)
    box = (np.abs(along) <= 0.3 + 1e-12) & (np.abs(across) <= 0.05 + 1e-12)
    expected = dist <= 0.05 + 1e-12 if shape == "stadium" else box
    np.testing.assert_array_equal(np.flatnonzero(expected), np.sort(cells))
    if shape == "stadium":
        assert np.any(np.abs(along[cells]) > 0.3)  # the rounded ends reach past the segment
    # refinement zone: the same shape grown by the margin 0.1 m
    grown = dist <= 0.15 if shape == "stadium" else (np.abs(along) <= 0.4) & (np.abs(across) <= 0.15)
    assert d.h_cells()[grown].max() <= 0.05 * (1 + 1e-9)
    rho = sim.mechanics.get("stiffness_factor")
    k = sim.flow.get("permeability")
    assert np.all(rho[cells] == 1e-4)
    assert np.count_nonzero(rho < 1) == cells.size
    np.testing.assert_allclose(k[cells], 100 * 9.86e-14)
    # the controller's initial damage is the same cells, by the region and by its own fault_mask
    topo = load_scene(TERZAGHI, [("fault", {**FAULT, "shape": shape}),
                                 ("mesh.refine", [{"shape": "fault", "margin": 0.1, "size": 0.05}]),
                                 "topology.enabled=true", "topology.fracture_energy=100 J/m^2"])
    tsim = build_simulation(topo)
    ctl = topology.build_controller(topo, tsim)
    np.testing.assert_array_equal(np.flatnonzero(ctl.initial_damage), np.sort(tsim.domain.regions["fault"]))
    own = topology.fault_mask(tsim.domain.centroids, center=(0.5, 5.0), length=0.6, width=0.1, angle_deg=30.0,
                              shape=shape)
    np.testing.assert_array_equal(own, ctl.initial_damage)


def test_unresolved_fault_band_is_a_scene_error() -> None:
    with pytest.raises(SceneError, match=r"fault\.width.*refine"):
        build_components(load_scene(TERZAGHI, [("fault", {**FAULT, "width": 1e-4, "center": [0.4, 5.3]})]))


def test_well_segment_and_disc() -> None:
    seg = build_components(load_scene(TERZAGHI, ["well.segment=[[0.0, 0.0], [0.5, 0.0]]"]))
    m = seg.domain.mesh
    mid = m.p[:, m.facets[:, seg.domain.boundaries["well"]]].mean(axis=1)
    assert mid.shape[1] > 0
    assert np.all(np.abs(mid[1]) < 1e-12)
    assert np.all(mid[0] <= 0.5)
    assert seg.flow.well == "well"
    disc = build_components(load_scene(TERZAGHI, [("well", {"center": [0.5, 5.0], "radius": 0.6})]))
    assert disc.domain.regions["well"].size > 0
    assert "well" not in disc.domain.boundaries


# -- σ̄ exchange form -------------------------------------------------------------------------
def test_p2_scenes_exchange_vertex_stress_by_default() -> None:
    from coupler.build import build_flow_params

    p1 = load_scene(MANDEL)
    p2 = load_scene(MANDEL, [("mechanics.element", "P2")])
    assert build_flow_params(p1).stress_exchange == "cell_mean"
    # P2 div u is linear in a cell: only the vertex form makes the split the monolithic P2-P1 system
    assert build_flow_params(p2).stress_exchange == "vertices"
    forced = load_scene(MANDEL, [("mechanics.element", "P2"), ("flow.stress_exchange", "cell_mean")])
    assert build_flow_params(forced).stress_exchange == "cell_mean"


def test_vertex_stress_exchange_with_p1_mechanics_is_refused_before_compute() -> None:
    err = _error(MANDEL, [("flow.stress_exchange", "vertices")])
    assert "flow.stress_exchange" in str(err)
    assert "mechanics.element = 'P2'" in str(err)


@pytest.mark.parametrize(("overrides", "key", "allowed"), [
    ([("topology.alpha_f", 0.8)], "topology.alpha_f", "must be 1"),
    ([("mechanics.element", "P2")], "mechanics.element", "must be 'P1'"),
    ([("insitu_stress.follows_damage", True)], "topology.contact_law", "follows_damage = 'open'"),
], ids=["alpha_f", "element", "follows"])
def test_gap_contact_law_is_refused_where_it_does_not_apply(overrides, key, allowed) -> None:
    case1 = SCENES_DIR / "stratified_case1.toml"
    load_scene(case1, [("topology.contact_law", "gap")])  # the §6.2 scene itself qualifies
    err = _error(case1, [("topology.contact_law", "gap"), *overrides])
    assert key in str(err)
    assert allowed in str(err)
    err = _error(case1, [("topology.contact_law", "smeared")])
    assert "topology.contact_law" in str(err)
    assert "'gap'" in str(err)


def test_per_front_reaches_the_controller_and_is_validated() -> None:
    from topology import settings_from_scene

    case1 = SCENES_DIR / "stratified_case1.toml"
    for value in (True, False):
        scene = load_scene(case1, [("topology.per_front", value)])
        assert settings_from_scene(scene).per_front is value
    err = _error(case1, [("topology.per_front", "sometimes")])
    assert "topology.per_front" in str(err)
    assert "'sometimes'" in str(err)

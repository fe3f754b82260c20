"""Built FMUs run through fmpy: coupled equivalence, rollback, restart in a fresh process, conformance.

Every test here builds (once per session) the mechanics and flow FMUs of a 91-node
heterogeneous column for FMI 2 (pythonfmu, indexed scalars) and FMI 3 (pythonfmu3, arrays).

Tolerances: the FMU path runs the same solver code on the same doubles (FMI moves IEEE
doubles unchanged), so results are expected to be bit-identical; the acceptance bound of
issue 5 is 1e-10 relative, asserted as such.
"""

from __future__ import annotations

import gc
import pickle
import subprocess
import sys
import textwrap
import zipfile
from xml.etree import ElementTree as ET

import numpy as np
import pytest

from coupler import Simulation
from coupler.fmu_adapter import FmuComponent, FmuError, fmu_simulation, open_fmu_pair

from .conftest import DT

pytestmark = pytest.mark.fmu
fmpy = pytest.importorskip("fmpy")

VERSIONS = pytest.mark.parametrize("version", [2, 3], ids=["fmi2", "fmi3"])
FIELDS = ("pressure", "mean_total_stress", "volumetric_strain", "displacement", "strain", "darcy_velocity")


def _in_process(case) -> Simulation:
    s = case.spec
    return Simulation.build(s.domain, s.material, s.mechanics, s.flow, case.coupling)


def _rel(a, b) -> float:
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(a)), 1e-300))


@VERSIONS
@pytest.mark.parametrize("exchange", ["fmi", "direct"])
def test_coupled_run_through_fmus_matches_in_process(case, exported, version, exchange):
    """SplitCoupler over two FmuComponents = in-process run: fields ≤ 1e-10 rel., same iterations.

    Between steps 3 and 4 the damage input changes on both components (what the topology
    controller does on a fixed mesh), so input updates between steps are covered too. Both
    exchange paths: plain FMI transfers (what any importer does) and the same-interpreter
    fast path to the tdfrac facade.
    """
    ref = _in_process(case)
    mech, flow = open_fmu_pair(exported[version].mechanics.parent, exchange=exchange)
    with mech, flow:
        assert mech.exchange == flow.exchange == exchange
        sim = fmu_simulation(mech, flow, case.coupling)
        rho = np.ones(case.spec.n_cells)
        rho[: case.spec.n_cells // 4] = 0.3
        for k in range(6):
            if k == 3:
                ref.set_cell_inputs(stiffness_factor=rho)
                sim.set_cell_inputs(stiffness_factor=rho)
            ref.step(DT)
            sim.step(DT)
        assert sim.iterations == ref.iterations, "FMU path needs other iteration counts"
        assert min(ref.iterations) > 2, "the test case should need several fixed-stress iterations"
        for name in FIELDS:
            err = _rel(ref.field(name), sim.field(name))
            assert err <= 1e-10, f"{name}: relative difference {err:.3e} through FMI {version}"


@VERSIONS
def test_rollback_repeats_a_step_exactly(case, exported, version):
    """get state, step, set state, step again with the same inputs → identical outputs."""
    mech, flow = open_fmu_pair(exported[version].mechanics.parent)
    with mech, flow:
        sim = fmu_simulation(mech, flow, case.coupling)
        sim.run(dt=DT, n_steps=2)
        saved = (mech.get_state(), flow.get_state())
        p = flow.get("pressure") * 1.1 + 1e3

        def step():
            mech.set("pressure", p)
            mech.do_step(sim.time, DT)
            flow.set("mean_total_stress", mech.get("mean_total_stress"))
            flow.set("pressure_iterate", p)
            flow.do_step(sim.time, DT)
            return flow.get("pressure"), mech.get("displacement"), flow.get("reference_mean_total_stress")

        p_start, u_start = flow.get("pressure"), mech.get("displacement")
        first = step()
        assert not np.array_equal(first[0], p_start), "the step must change the pressure"
        mech.set_state(saved[0])
        flow.set_state(saved[1])
        # the rollback restores the finite-element fields, not only registered scalars
        np.testing.assert_array_equal(flow.get("pressure"), p_start)
        np.testing.assert_array_equal(mech.get("displacement"), u_start)
        second = step()
        for a, b in zip(first, second, strict=True):
            np.testing.assert_array_equal(a, b)


@VERSIONS
def test_state_snapshot_is_a_deep_copy(case, exported, version):
    """Changing the live FMU after get_state never changes the snapshot (style rule 4)."""
    with FmuComponent(exported[version].flow) as flow:
        flow.setup(0.0)
        s = flow.get_state()
        frozen = s.fields["fmu_state"].copy()
        flow.set("mean_total_stress", -1e5)
        flow.do_step(0.0, DT)
        np.testing.assert_array_equal(s.fields["fmu_state"], frozen)
        restored = pickle.loads(pickle.dumps(s))
        flow.set_state(restored)
        assert flow.time == 0.0
        np.testing.assert_array_equal(flow.get("pressure"), np.zeros(case.spec.n_nodes))


_CHILD = textwrap.dedent("""
    import pickle, sys
    import numpy as np
    from coupler.fmu_adapter import FmuComponent
    path, state_file, out_file = sys.argv[1:4]
    with open(state_file, "rb") as fh:
        job = pickle.load(fh)
    with FmuComponent(path) as comp:
        comp.setup(0.0)
        comp.set_state(job["state"])
        print("restored", flush=True)
        for name, value in job["inputs"].items():
            comp.set(name, value)
        comp.do_step(job["time"], job["dt"])
        np.savez(out_file, **{n: comp.get(n) for n in job["outputs"]})
        print("written", flush=True)
    print("closed", flush=True)
""")


@VERSIONS
@pytest.mark.parametrize("component", ["mechanics", "flow"])
def test_serialized_state_continues_identically_in_a_fresh_process(case, exported, version, component,
                                                                     tmp_path):
    """Serialise after 2 coupled steps, restore in a new interpreter, step: same outputs."""
    mech, flow = open_fmu_pair(exported[version].mechanics.parent)
    with mech, flow:
        sim = fmu_simulation(mech, flow, case.coupling)
        sim.run(dt=DT, n_steps=2)
        comp = mech if component == "mechanics" else flow
        inputs = ({"pressure": flow.get("pressure") * 0.9} if component == "mechanics" else
                  {"mean_total_stress": mech.get("mean_total_stress") * 1.05,
                   "pressure_iterate": flow.get("pressure")})
        outputs = ["mean_total_stress", "displacement"] if component == "mechanics" else ["pressure"]
        job = {"state": comp.get_state(), "inputs": inputs, "time": sim.time, "dt": DT, "outputs": outputs}
        (tmp_path / "job.pkl").write_bytes(pickle.dumps(job))
        for name, value in inputs.items():
            comp.set(name, value)
        comp.do_step(sim.time, DT)
        here = {n: comp.get(n) for n in outputs}
    path = exported[version].mechanics if component == "mechanics" else exported[version].flow
    res = subprocess.run([sys.executable, "-c", _CHILD, str(path), str(tmp_path / "job.pkl"),
                          str(tmp_path / "out.npz")], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, f"stdout: {res.stdout!r}; stderr: {res.stderr[-3000:]}"
    with np.load(tmp_path / "out.npz") as there:
        for n in outputs:
            np.testing.assert_array_equal(here[n], there[n], err_msg=f"{component}.{n} after restart")


@VERSIONS
def test_validate_fmu_reports_no_problems(exported, version):
    from fmpy.validation import validate_fmu

    for path in (exported[version].mechanics, exported[version].flow):
        assert validate_fmu(str(path)) == [], path.name


def _md(path):
    with zipfile.ZipFile(path) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


def test_fmi2_model_description_names_flags_and_initial_unknowns(case, exported):
    n, m = case.spec.n_nodes, case.spec.n_cells
    for kind in ("mechanics", "flow"):
        root = _md(getattr(exported[2], kind))
        cs = root.find("CoSimulation")
        assert cs.get("canGetAndSetFMUstate") == "true"
        assert cs.get("canSerializeFMUstate") == "true"
        svs = root.find("ModelVariables").findall("ScalarVariable")
        by_name = {sv.get("name"): sv for sv in svs}
        for ident in ("n_nodes", "n_cells", "mesh_sha256"):
            assert by_name[ident].get("causality") == "parameter"
            assert by_name[ident].get("variability") == "fixed"
        assert by_name["mesh_sha256"].find("String").get("start") == case.spec.mesh_sha256
        outputs = {i + 1 for i, sv in enumerate(svs) if sv.get("causality") == "output"}
        initial = {int(u.get("index")) for u in root.find("ModelStructure/InitialUnknowns")}
        assert initial == outputs
        assert all(sv.get("variability") is not None for sv in svs if sv.find("Real") is None)
    mech, flow = (set(ET.tostring(_md(getattr(exported[2], k)), encoding="unicode").split('name="')[1:])
                  for k in ("mechanics", "flow"))
    mech_names = {s.split('"', 1)[0] for s in mech}
    flow_names = {s.split('"', 1)[0] for s in flow}
    for base, size in (("pressure", n), ("stiffness_factor", m), ("biot_alpha", m), ("mean_total_stress", m),
                       ("volumetric_strain", m), ("displacement_x", n), ("displacement_y", n),
                       ("pressure_iterate", None), ("strain_xx", m), ("undrained_stabilisation", m)):
        if size is None:
            continue
        assert {f"{base}[1]", f"{base}[{size}]"} <= mech_names, base
        assert f"{base}[{size + 1}]" not in mech_names
    for base, size in (("mean_total_stress", m), ("permeability", m), ("biot_alpha", m), ("pressure", n),
                       ("pressure_iterate", n), ("stiffness_factor", m), ("initial_pressure", n),
                       ("reference_mean_total_stress", m)):
        assert {f"{base}[1]", f"{base}[{size}]"} <= flow_names, base
    assert {"well_pressure", "stabilisation_scale"} <= flow_names
    flow_root = _md(exported[2].flow)
    var = {sv.get("name"): sv for sv in flow_root.find("ModelVariables")}
    assert var["stabilisation_scale"].get("variability") == "tunable"
    assert var["reference_mean_total_stress[1]"].get("variability") == "tunable"
    assert var["initial_pressure[1]"].get("variability") == "fixed"
    # non-uniform start values are exact per scalar
    alpha = case.spec.material.alpha
    assert float(var[f"biot_alpha[{m}]"].find("Real").get("start")) == alpha[-1]


def test_fmi3_model_description_arrays_and_start_values(case, exported):
    root = _md(exported[3].flow)
    var = {v.get("name"): v for v in root.find("ModelVariables")}
    assert var["pressure"].find("Dimension").get("start") == str(case.spec.n_nodes)
    assert var["mean_total_stress"].find("Dimension").get("start") == str(case.spec.n_cells)
    perm = [float(x) for x in var["permeability"].get("start").split()]
    np.testing.assert_array_equal(perm, case.spec.material.permeability)  # not truncated to 1 char
    assert var["reference_mean_total_stress"].get("start") == "0.0"  # uniform → one value
    assert var["time"].get("causality") == "independent"
    cs = root.find("CoSimulation")
    assert cs.get("canGetAndSetFMUState") == "true"
    assert cs.get("canSerializeFMUState") == "true"


@VERSIONS
def test_ssp_loads_with_fmpy(case, exported, version):
    from fmpy.ssp.ssd import read_ssd

    ssd = read_ssd(str(exported[version].ssp), validate=True)
    names = {e.name: e for e in ssd.system.elements}
    assert set(names) == {"mechanics", "flow"}
    assert names["mechanics"].source == "mechanics.fmu"
    n, m = case.spec.n_nodes, case.spec.n_cells
    expected = 1 + (n + m if version == 2 else 2)
    assert len(ssd.system.connections) == expected
    with zipfile.ZipFile(exported[version].ssp) as z:
        assert {"SystemStructure.ssd", "mechanics.fmu", "flow.fmu"} <= set(z.namelist())


def test_many_instances_of_one_fmu_in_one_process(exported):
    """Several instances share the facade module; the interpreter must survive a full GC.

    Regression guard for pythonfmu 0.7.0, whose native loader drops a reference to the facade
    module's globals per instantiation unless the slave class defines a method in that module.
    """
    comps = [FmuComponent(exported[2].flow, instance_name=f"flow{i}") for i in range(4)]
    try:
        module = sys.modules["flow_fmu"]
        before = sys.getrefcount(module.__dict__)
        comps.append(FmuComponent(exported[2].flow, instance_name="flow4"))
        gc.collect()
        assert sys.getrefcount(module.__dict__) >= before
        for c in comps:
            c.setup(0.0)
            c.get_state()
        gc.collect()
    finally:
        for c in comps:
            c.close()


def test_open_fmu_pair_refuses_fmus_of_different_meshes(case, exported, tmp_path):
    from components.mesh import rectangle
    from fmu.export import export_fmu
    from fmu.spec import ComponentSpec

    s = case.spec
    d = rectangle(0.5, 1.0, 0.25)
    other = ComponentSpec(domain=d, material=s.material.subset(np.arange(d.n_cells)),
                          mechanics=s.mechanics, flow=s.flow)
    export_fmu(other, "flow", tmp_path, 3)
    (tmp_path / "mechanics.fmu").write_bytes(exported[3].mechanics.read_bytes())
    with pytest.raises(FmuError, match="meshes differ"):
        open_fmu_pair(tmp_path)


def test_fmu_rejects_bad_input_like_the_in_process_component(exported):
    from components.interface import InputError

    with FmuComponent(exported[3].mechanics) as mech:
        with pytest.raises(InputError, match="stiffness_factor"):
            mech.set("stiffness_factor", 0.0)
        with pytest.raises(InputError, match="not an input"):
            mech.set("mean_total_stress", 0.0)
        with pytest.raises(InputError, match="expected shape"):
            mech.set("pressure", np.zeros(3))


@VERSIONS
def test_fmu_error_carries_the_python_traceback_and_the_instance_closes_cleanly(exported, version):
    """pythonfmu makes every Python exception fatal; the adapter reports it and refuses further calls."""
    comp = FmuComponent(exported[version].mechanics)
    comp.setup(0.0)
    comp._time = 5.0  # desynchronise the adapter's clock to provoke an error inside the FMU
    with pytest.raises(FmuError, match=r"component is at t=0\.0"):
        comp.do_step(5.0, DT)
    with pytest.raises(FmuError, match="unusable"):
        comp.get("pressure")
    comp.close()  # no terminate after a fatal error: must not crash


@VERSIONS
def test_snapshots_outlive_their_fmu_state_handles_and_the_fmu(case, exported, version):
    """Serialisation is deferred, but a snapshot stays valid after eviction and after close."""
    flow = FmuComponent(exported[version].flow, keep_states=2)
    flow.setup(0.0)
    flow.set("mean_total_stress", -1e4)
    first = flow.get_state()
    p0 = flow.get("pressure")
    for k in range(4):  # more snapshots than handles kept: `first` is serialised on eviction
        flow.do_step(k * DT, DT)
        flow.get_state()
    moved = pickle.loads(pickle.dumps(first))
    flow.set_state(moved)
    np.testing.assert_array_equal(flow.get("pressure"), p0)
    flow.do_step(0.0, DT)
    kept = flow.get_state()
    p1 = flow.get("pressure")
    flow.close()  # `kept` is serialised before its handle is freed
    with FmuComponent(exported[version].flow) as again:
        again.setup(0.0)
        again.set_state(pickle.loads(pickle.dumps(kept)))
        np.testing.assert_array_equal(again.get("pressure"), p1)

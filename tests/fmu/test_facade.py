"""In-process tier: the FMU facades, spec files and naming, without building an FMU.

The facade classes are instantiated directly on a staged ``resources`` folder (what the
exporter zips), and driven through the same methods pythonfmu's native layer calls
(``get_real``/``set_real``, ``get_float64``/``set_float64``, ``_get_fmu_state`` ...).
"""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

from components.interface import InputError
from fmu.bundle import BUILD_INFO, DATA_DIR, BundleMismatch
from fmu.facade import FacadeError
from fmu.naming import fmi_fields
from fmu.spec import ComponentSpec, SpecError

pytest.importorskip("pythonfmu")
pytest.importorskip("pythonfmu3")

from fmu.export import stage_resources
from fmu.flow_fmu import TdfracFlow
from fmu.flow_fmu3 import TdfracFlow3
from fmu.mechanics_fmu import TdfracMechanics

from .conftest import DT


@pytest.fixture
def staged(case, tmp_path):
    """{(component, fmi_version): resources folder}."""
    out = {}
    for comp in ("mechanics", "flow"):
        for v in (2, 3):
            out[comp, v] = tmp_path / f"{comp}{v}"
            stage_resources(case.spec, comp, out[comp, v], v)
    return out


def _block(slave, name):
    """First value reference and size of an FMI 2 field block (from the facade's table)."""
    f = slave._facade
    first = 3
    for field in f.fields:
        if field.name == name:
            return np.arange(first, first + field.size)
        first += field.size
    raise KeyError(name)


def test_spec_roundtrip_keeps_mesh_boundaries_material_and_parameters(case, tmp_path):
    s = case.spec
    back = ComponentSpec.load(s.save(tmp_path / "spec.npz"))
    assert back.mesh_sha256 == s.mesh_sha256
    assert back.sha256() == s.sha256()
    assert back.mechanics == s.mechanics
    assert back.flow == s.flow
    for k, v in s.domain.boundaries.items():
        np.testing.assert_array_equal(back.domain.boundaries[k], v)
    np.testing.assert_array_equal(back.material.permeability, s.material.permeability)
    assert back.metadata == {"scene": "fmu-test-column"}
    assert back.build("flow").n_nodes == s.n_nodes


def test_spec_refuses_types_outside_the_project(case, tmp_path):
    path = case.spec.save(tmp_path / "spec.npz")
    with np.load(path) as z:
        data = {k: z[k] for k in z.files}
    doc = json.loads(str(data["params_json"]))
    doc["flow"]["__dataclass__"] = "os:system"
    data["params_json"] = np.asarray(json.dumps(doc))
    np.savez(tmp_path / "evil.npz", **data)
    with pytest.raises(SpecError, match="refusing"):
        ComponentSpec.load(tmp_path / "evil.npz")


def test_fmi_field_names_follow_the_issue(case):
    mech = case.spec.build("mechanics")
    names = [f.name for f in fmi_fields(mech.variables.values(), case.spec.n_nodes, case.spec.n_cells)]
    for n in ("pressure", "stiffness_factor", "biot_alpha", "mean_total_stress", "volumetric_strain",
              "displacement_x", "displacement_y", "strain_xx", "strain_yy", "strain_xy",
              "undrained_stabilisation", "volumetric_strain_iterate"):
        assert n in names


def test_fmi2_facade_matches_the_component_and_vectorises(case, staged):
    slave = TdfracMechanics(instance_name="m", resources=str(staged["mechanics", 2]))
    ref = case.spec.build("mechanics")
    p = np.linspace(0.0, 1e5, case.spec.n_nodes)
    slave.set_real(_block(slave, "pressure").tolist(), p.tolist())
    ref.set("pressure", p)
    slave.setup_experiment(0.0)
    slave.exit_initialization_mode()
    ref.setup(0.0)
    assert slave.do_step(0.0, DT)
    ref.do_step(0.0, DT)
    sig = slave.get_real(_block(slave, "mean_total_stress").tolist())
    np.testing.assert_array_equal(sig, ref.get("mean_total_stress"))
    ux = slave.get_real(_block(slave, "displacement_y").tolist())
    np.testing.assert_array_equal(ux, ref.get("displacement")[:, 1])
    # a mixed request spanning two variables, in arbitrary order
    vr = np.concatenate([_block(slave, "volumetric_strain")[::-7], _block(slave, "pressure")[:3]])
    got = slave.get_real(vr.tolist())
    want = np.concatenate([ref.get("volumetric_strain")[::-7], p[:3]])
    np.testing.assert_array_equal(got, want)


def test_fmi2_partial_set_keeps_the_other_entries(case, staged):
    slave = TdfracFlow(instance_name="f", resources=str(staged["flow", 2]))
    vr = _block(slave, "permeability")
    before = np.asarray(slave.get_real(vr.tolist()))
    slave.set_real(vr[:5].tolist(), [2e-13] * 5)
    after = np.asarray(slave.get_real(vr.tolist()))
    np.testing.assert_array_equal(after[:5], 2e-13)
    np.testing.assert_array_equal(after[5:], before[5:])
    np.testing.assert_array_equal(slave._facade.component.get("permeability"), after)


def test_facade_rejects_writes_to_outputs_and_fixed_parameters(case, staged):
    slave = TdfracFlow(instance_name="f", resources=str(staged["flow", 2]))
    with pytest.raises(FacadeError, match="output"):
        slave.set_real(_block(slave, "pressure")[:1].tolist(), [1.0])
    slave.exit_initialization_mode()
    with pytest.raises(FacadeError, match="fixed parameter"):
        slave.set_real(_block(slave, "initial_pressure")[:1].tolist(), [1.0])
    with pytest.raises(FacadeError, match="n_nodes"):
        slave._facade.expect("n_nodes", case.spec.n_nodes + 1)
    with pytest.raises(InputError, match="permeability"):
        slave.set_real(_block(slave, "permeability").tolist(), [-1.0] * case.spec.n_cells)


def test_fmu_state_is_a_deep_copy_and_round_trips_through_bytes(case, staged):
    slave = TdfracFlow(instance_name="f", resources=str(staged["flow", 2]))
    slave.exit_initialization_mode()
    sig_vr = _block(slave, "mean_total_stress").tolist()
    slave.set_real(sig_vr, [-1e4] * len(sig_vr))
    handle = slave._get_fmu_state()
    p0 = handle["state"].fields["p"].copy()
    slave.do_step(0.0, DT)
    p1 = np.asarray(slave.get_real(_block(slave, "pressure").tolist()))
    assert not np.array_equal(p0, p1)
    np.testing.assert_array_equal(handle["state"].fields["p"], p0)  # the live step did not leak in
    restored = TdfracFlow._fmu_state_from_bytes(TdfracFlow._fmu_state_to_bytes(handle))
    slave._set_fmu_state(restored)
    np.testing.assert_array_equal(slave.get_real(_block(slave, "pressure").tolist()), p0)
    slave.do_step(0.0, DT)
    np.testing.assert_array_equal(slave.get_real(_block(slave, "pressure").tolist()), p1)
    other = TdfracMechanics(instance_name="m", resources=str(staged["mechanics", 2]))
    with pytest.raises(FacadeError, match="belongs to component 'flow'"):
        other._set_fmu_state(restored)


def test_fmi3_facade_arrays(case, staged):
    slave = TdfracFlow3(instance_name="f", resources=str(staged["flow", 3]))
    vr = {v.name: k for k, v in slave.vars.items()}
    ref = case.spec.build("flow")
    sig = np.linspace(-1e5, 0.0, case.spec.n_cells)
    slave.set_float64([vr["mean_total_stress"], vr["well_pressure"]], [*sig.tolist(), 3.0])
    ref.set("mean_total_stress", sig)
    ref.set("well_pressure", 3.0)
    slave.set_float64([vr["start_time"]], [10.0])
    slave.exit_initialization_mode()
    ref.setup(10.0)
    slave.do_step(10.0, DT)
    ref.do_step(10.0, DT)
    got = slave.get_float64([vr["pressure"], vr["time"]])
    np.testing.assert_array_equal(got[:-1], ref.get("pressure"))
    assert got[-1] == 10.0 + DT
    with pytest.raises(FacadeError, match="has 144 values"):
        slave._facade.set_array(vr["permeability"], [1.0])


def test_bundle_check_refuses_other_code(case, staged, monkeypatch):
    info_path = staged["mechanics", 2] / DATA_DIR / BUILD_INFO
    info = json.loads(info_path.read_text())
    info["digests"]["components"] = "0" * 64
    info_path.write_text(json.dumps(info))
    with pytest.raises(BundleMismatch, match="components sources differ"):
        TdfracMechanics(instance_name="m", resources=str(staged["mechanics", 2]))
    monkeypatch.setenv("TDFRAC_FMU_ALLOW_MISMATCH", "1")
    TdfracMechanics(instance_name="m", resources=str(staged["mechanics", 2]))


def test_describe_mode_registers_one_scalar_per_entry(case, staged, monkeypatch):
    monkeypatch.setenv("TDFRAC_FMU_DESCRIBE", "1")
    slave = TdfracMechanics(instance_name="m", resources=str(staged["mechanics", 2]))
    sizes = sum(f.size for f in slave._facade.fields)
    assert len(slave.vars) == 3 + sizes
    names = [v.name for v in slave.vars.values()]
    assert names[3] == "pressure[1]"
    assert f"pressure[{case.spec.n_nodes}]" in names
    root = slave.to_xml()
    assert root.find("ModelVariables") is not None


def test_checkpoint_pickles(case, staged):
    slave = TdfracMechanics(instance_name="m", resources=str(staged["mechanics", 2]))
    slave.exit_initialization_mode()
    h = slave._get_fmu_state()
    again = pickle.loads(pickle.dumps(h["state"]))
    np.testing.assert_array_equal(again.fields["u"], h["state"].fields["u"])


def test_direct_peer_is_the_one_live_facade_of_a_resources_folder(case, staged):
    """The fast path's lookup: exactly one live facade of the right kind and mesh, else None."""
    import gc

    from fmu.facade import direct_peer

    folder = staged["flow", 2]
    sha = case.spec.mesh_sha256
    slave = TdfracFlow(instance_name="f", resources=str(folder))
    peer = direct_peer(folder, "flow", sha)
    assert peer is slave._facade
    assert direct_peer(folder, "mechanics", sha) is None
    assert direct_peer(folder, "flow", "0" * 64) is None
    p = np.linspace(0.0, 1e4, case.spec.n_nodes)
    peer.set_variable("pressure_iterate", p)  # what fmi2SetReal of the whole block writes
    np.testing.assert_array_equal(slave.get_real(_block(slave, "pressure_iterate").tolist()), p)
    with pytest.raises(FacadeError, match="output"):
        peer.set_variable("pressure", p)
    other = TdfracFlow(instance_name="g", resources=str(folder))
    assert direct_peer(folder, "flow", sha) is None, "two instances from one folder: ambiguous"
    del other, slave, peer
    gc.collect()
    assert direct_peer(folder, "flow", sha) is None

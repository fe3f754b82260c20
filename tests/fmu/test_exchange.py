"""How FmuComponent moves values: the fast path against plain FMI, and the inputs it holds back.

* ``exchange="direct"`` hands whole variables to the FMU's tdfrac facade in this interpreter;
  the values must be exactly those plain ``fmi2GetReal``/``fmi3GetFloat64`` calls see, both ways.
* ``pressure_iterate`` is not sent while the flow ignores it; the rule
  (:func:`coupler.fmu_adapter.pressure_iterate_redundant`) is checked against the flow solver
  itself, and a run where the flow needs it (scale ≠ 1) must still match in-process.

Tolerances: the same doubles go through both paths, so equality is exact, except for the
coupled run (≤ 1e-10 relative, the issue-5 bound, as in ``test_fmu_integration.py``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from components.flow import FlowSolver
from coupler import Simulation
from coupler.fmu_adapter import FmuComponent, FmuError, fmu_simulation, open_fmu_pair, pressure_iterate_redundant

from .conftest import DT

pytestmark = pytest.mark.fmu
pytest.importorskip("fmpy")

VERSIONS = pytest.mark.parametrize("version", [2, 3], ids=["fmi2", "fmi3"])


def _plain_get(comp: FmuComponent, name: str) -> np.ndarray:
    """The variable read with fmpy's ordinary list API (what any importer does), FMI order."""
    tr = comp._transfers[name]
    vrs = [int(v) for v in tr.vrs]
    if comp.fmi_version == 2:
        return np.asarray(comp._fmu.getReal(vrs))
    return np.asarray(comp._fmu.getFloat64(vrs, nValues=tr.buf.size))


def _plain_set(comp: FmuComponent, name: str, values: np.ndarray) -> None:
    tr = comp._transfers[name]
    vrs = [int(v) for v in tr.vrs]
    if comp.fmi_version == 2:
        comp._fmu.setReal(vrs, list(values))
    else:
        comp._fmu.setFloat64(vrs, list(values))


@pytest.mark.parametrize(("changes", "redundant"), [
    ({}, True),
    ({"stabilisation_scale": 0.5}, False),
    ({"stabilisation_scale": 0.0}, False),
    ({"bulk_modulus": "2d"}, False),
    ({"bulk_modulus": "oedometric"}, False),
    ({"stabilisation": "global"}, False),
    ({"pressure_stabilisation": 1.0}, True),
])
def test_pressure_iterate_redundant_exactly_when_the_flow_ignores_it(case, changes, redundant):
    """Two flow steps from one state, different pressure_iterate: same pressure iff the rule says so.

    Part of the cells are damaged (ρ = 0.3) and α varies per cell, so the rule must hold for
    any ρ and α, not only for uniform rock.
    """
    s = case.spec
    params = replace(s.flow, **changes)
    assert pressure_iterate_redundant(params, params.stabilisation_scale) is redundant
    flow = FlowSolver(s.domain, s.material, params)
    rho = np.ones(s.n_cells)
    rho[: s.n_cells // 3] = 0.3
    flow.set("stiffness_factor", rho)
    flow.set("mean_total_stress", np.linspace(-2e5, -1e5, s.n_cells))
    flow.setup(0.0)
    saved = flow.get_state()
    out = []
    for p_iter in (np.zeros(s.n_nodes), np.linspace(0.0, 5e4, s.n_nodes)):
        flow.set_state(saved)
        flow.set("pressure_iterate", p_iter)
        flow.do_step(0.0, DT)
        out.append(flow.get("pressure"))
    assert np.array_equal(out[0], out[1]) is redundant


@VERSIONS
def test_direct_exchange_writes_what_plain_fmi_reads_and_back(case, exported, version):
    """Values set on the fast path are what fmi2GetReal/fmi3GetFloat64 return, and vice versa."""
    rng = np.random.default_rng(7)
    with FmuComponent(exported[version].mechanics, exchange="direct") as mech:
        assert mech.exchange == "direct"
        rho = rng.uniform(0.2, 1.0, case.spec.n_cells)
        mech.set("stiffness_factor", rho)
        np.testing.assert_array_equal(_plain_get(mech, "stiffness_factor"), rho)
        p = rng.uniform(0.0, 1e5, case.spec.n_nodes)
        _plain_set(mech, "pressure", p)
        np.testing.assert_array_equal(mech.get("pressure"), p)
        mech.setup(0.0)
        mech.do_step(0.0, DT)
        u = mech.get("displacement")  # two components: FMI order is all x, then all y
        np.testing.assert_array_equal(_plain_get(mech, "displacement"), u.T.reshape(-1))


@VERSIONS
def test_plain_exchange_is_available_on_request_and_direct_is_refused_without_a_facade(exported, version,
                                                                                        monkeypatch):
    with FmuComponent(exported[version].flow, exchange="fmi") as flow:
        assert flow.exchange == "fmi"
    monkeypatch.setattr("fmu.facade.direct_peer", lambda *a: None)  # e.g. the FMU in another process
    with FmuComponent(exported[version].flow) as flow:
        assert flow.exchange == "fmi", "auto must fall back to plain FMI"
    with pytest.raises(FmuError, match="exchange='direct' needs"):
        FmuComponent(exported[version].flow, exchange="direct")
    with pytest.raises(ValueError, match="allowed 'fmi', 'auto', 'direct'"):
        FmuComponent(exported[version].flow, exchange="shm")


@VERSIONS
@pytest.mark.parametrize("exchange", ["fmi", "direct"])
def test_held_back_pressure_iterate_reaches_states_and_reads(case, exported, version, exchange):
    """A held-back input reads back as set, is inside every FMU state, and is sent once it matters."""
    n = case.spec.n_nodes
    with FmuComponent(exported[version].flow, exchange=exchange) as flow:
        flow.setup(0.0)
        a, b = np.full(n, 3e4), np.linspace(0.0, 1e4, n)
        flow.set("pressure_iterate", a)
        np.testing.assert_array_equal(flow.get("pressure_iterate"), a)
        saved = flow.get_state()  # sends it first
        np.testing.assert_array_equal(_plain_get(flow, "pressure_iterate"), a)
        flow.set("pressure_iterate", b)
        flow.set_state(saved)
        np.testing.assert_array_equal(flow.get("pressure_iterate"), a)
        flow.set("pressure_iterate", b)
        flow.set("stabilisation_scale", 0.5)  # now the flow uses p^k: the held value goes out
        np.testing.assert_array_equal(_plain_get(flow, "pressure_iterate"), b)
        flow.set("pressure_iterate", a)  # and later ones go out at once
        np.testing.assert_array_equal(_plain_get(flow, "pressure_iterate"), a)


@VERSIONS
def test_coupled_run_where_the_flow_needs_the_pressure_iterate_matches_in_process(case, exported, version):
    """Stabilisation scale 0.5 (tunable FMU parameter): pressure_iterate is sent every iteration."""
    s = case.spec
    ref = Simulation.build(s.domain, s.material, s.mechanics, s.flow, case.coupling)
    ref.flow.set("stabilisation_scale", 0.5)
    mech, flow = open_fmu_pair(exported[version].mechanics.parent, exchange="fmi")
    with mech, flow:
        sim = fmu_simulation(mech, flow, case.coupling)
        flow.set("stabilisation_scale", 0.5)
        for _ in range(3):
            ref.step(DT)
            sim.step(DT)
        assert sim.iterations == ref.iterations
        for name in ("pressure", "mean_total_stress", "displacement"):
            a, b = ref.field(name), sim.field(name)
            assert float(np.max(np.abs(a - b)) / np.max(np.abs(a))) <= 1e-10, name

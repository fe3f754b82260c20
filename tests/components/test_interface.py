"""The shared component interface: declarations, validation and state copies."""

from __future__ import annotations

import numpy as np
import pytest

from components.flow import FlowParams, FlowSolver
from components.interface import Causality, Component, ComponentState, InputError, Location
from components.materials import PoroMaterial
from components.mechanics import Fixed, MechanicsParams, MechanicsSolver
from components.mesh import rectangle


@pytest.fixture
def pair():
    d = rectangle(1.0, 1.0, 0.25)
    mat = PoroMaterial.uniform(d.n_cells, E=1e9, nu=0.3, alpha=0.9, biot_modulus=1e10,
                               permeability=1e-15, viscosity=1e-3)
    m = MechanicsSolver(d, mat, MechanicsParams(boundary_conditions=(Fixed(boundary="bottom"),)))
    f = FlowSolver(d, mat, FlowParams(drained=("top",)))
    return m, f


def test_components_satisfy_protocol(pair):
    for c in pair:
        assert isinstance(c, Component)


def test_declared_variables_have_location_unit_and_causality(pair):
    m, f = pair
    names = {
        "mechanics": {"pressure": "input", "stiffness_factor": "input", "biot_alpha": "input",
                      "displacement": "output", "mean_total_stress": "output", "volumetric_strain": "output"},
        "flow": {"mean_total_stress": "input", "permeability": "input", "biot_alpha": "input",
                 "well_pressure": "input", "pressure": "output", "darcy_velocity": "output"},
    }
    for c in pair:
        for name, caus in names[c.name].items():
            v = c.variables[name]
            assert v.causality == Causality(caus)
            assert v.unit
    assert m.variables["pressure"].location is Location.NODE
    assert m.variables["mean_total_stress"].location is Location.CELL
    assert f.variables["well_pressure"].location is Location.GLOBAL


def test_set_rejects_bad_shape_nan_and_range_with_names(pair):
    m, f = pair
    with pytest.raises(InputError, match=r"mechanics.pressure: expected shape"):
        m.set("pressure", np.zeros(3))
    v = np.zeros(m.n_nodes)
    v[2] = np.nan
    with pytest.raises(InputError, match=r"non-finite value at index 2"):
        m.set("pressure", v)
    with pytest.raises(InputError, match=r"stiffness_factor: value 0.0 at index 0 violates stiffness_factor > 0"):
        m.set("stiffness_factor", 0.0)
    with pytest.raises(InputError, match=r"permeability"):
        f.set("permeability", -1.0)
    with pytest.raises(InputError, match=r"not an input"):
        f.set("pressure", 0.0)


def test_do_step_requires_setup_and_matching_time(pair):
    m, _ = pair
    with pytest.raises(RuntimeError, match="setup"):
        m.do_step(0.0, 1.0)
    m.setup(0.0)
    with pytest.raises(InputError, match=r"component is at t=0\.0"):
        m.do_step(5.0, 1.0)
    with pytest.raises(InputError, match=r"dt must be finite and > 0"):
        m.do_step(0.0, 0.0)


def test_state_copy_is_deep():
    s = ComponentState(component="x", time=1.0, fields={"a": np.ones(3)}, extra={"l": [1]})
    c = s.copy()
    c.fields["a"][0] = 5.0
    c.extra["l"].append(2)
    assert s.fields["a"][0] == 1.0
    assert s.extra["l"] == [1]


def test_state_of_other_component_rejected(pair):
    m, f = pair
    m.setup()
    f.setup()
    with pytest.raises(InputError, match="belongs to 'flow'"):
        m.set_state(f.get_state())


def test_every_output_is_returned_as_an_unshared_array(pair):
    """get() copies what the component keeps; outputs built afresh are handed over uncopied,
    so writing into any returned array must never reach the component or a later get()."""
    m, f = pair
    for c in pair:
        c.setup(0.0)
    m.set("pressure", np.linspace(0, 1e6, m.n_nodes))
    m.do_step(0.0, 1.0)
    f.set("well_pressure", 1e6)
    f.do_step(0.0, 1.0)
    for c in pair:
        for name, v in c.variables.items():
            if v.causality is not Causality.OUTPUT:
                continue
            first = c.get(name)
            keep = first.copy()
            first[...] = -7.0
            assert np.array_equal(c.get(name), keep), f"{c.name}.{name}"


def test_all_finite_finds_nan_and_inf_and_tolerates_huge_values():
    from components.interface import all_finite

    x = np.linspace(-1.0, 1.0, 1001)
    assert all_finite(x)
    for bad in (np.nan, np.inf, -np.inf):
        y = x.copy()
        y[517] = bad
        assert not all_finite(y), bad
    assert all_finite(np.full(10, 1e300))  # the sum of squares overflows; the values do not
    with pytest.raises(InputError, match="non-finite value at index 3"):
        FlowSolver(rectangle(1.0, 1.0, 0.5), PoroMaterial.uniform(
            8, E=1e9, nu=0.3, alpha=0.9, biot_modulus=1e10, permeability=1e-15, viscosity=1e-3),
            FlowParams()).set("initial_pressure", np.array([0.0, 1.0, 2.0, np.nan, 4.0, 5.0, 6.0, 7.0, 8.0]))

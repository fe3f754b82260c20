"""The ``memoryless`` declaration: a step that depends only on the inputs.

The coupler skips the rollback of a memoryless component between the passes of a step, so
the declaration must hold: a step after arbitrary earlier steps gives exactly what a fresh
component gives with the same inputs. The flow has memory (pⁿ, σ̄ⁿ) and must not claim it.
"""

from __future__ import annotations

import numpy as np
import pytest

from components.flow import FlowParams, FlowSolver
from components.interface import Causality, InputError
from components.materials import PoroMaterial
from components.mechanics import Fixed, MechanicsParams, MechanicsSolver, Roller, Traction
from components.mesh import rectangle


def _domain_material():
    d = rectangle(1.0, 1.0, 0.125)
    mat = PoroMaterial.uniform(d.n_cells, E=1e9, nu=0.3, alpha=0.9, biot_modulus=1e10,
                               permeability=1e-15, viscosity=1e-3)
    return d, mat


def _mechanics():
    d, mat = _domain_material()
    bcs = (Fixed(boundary="bottom"), Roller(boundary="left"), Traction(boundary="top", traction=(0.0, -1e6)))
    m = MechanicsSolver(d, mat, MechanicsParams(boundary_conditions=bcs, insitu_stress=(-1e6, -2e6, 0.0, -1.5e6)))
    m.setup(0.0)
    return m


def _flow():
    d, mat = _domain_material()
    f = FlowSolver(d, mat, FlowParams(well="left", drained=("right",)))
    f.set("well_pressure", 1e6)
    f.setup(0.0)
    return f


def _outputs(c):
    return {k: c.get(k) for k, v in c.variables.items() if v.causality is Causality.OUTPUT}


def _final_inputs(c, rng):
    return {"pressure": rng.uniform(0, 1e6, c.n_nodes),
            "stiffness_factor": rng.uniform(0.5, 1.0, c.n_cells),
            "biot_alpha": rng.uniform(0.5, 1.0, c.n_cells)}


def test_mechanics_step_after_arbitrary_history_equals_fresh_step(rng):
    used, fresh = _mechanics(), _mechanics()
    assert MechanicsSolver.memoryless
    t = 0.0
    for dt in (1.0, 7.0, 0.5):  # a history with other pressures, damage and α (refactorisations)
        for name, v in _final_inputs(used, rng).items():
            used.set(name, v)
        used.do_step(t, dt)
        t += dt
    final = _final_inputs(used, rng)
    for c in (used, fresh):
        for name, v in final.items():
            c.set(name, v)
    used.do_step(t, 3.0)
    fresh.do_step(0.0, 3.0)
    a, b = _outputs(used), _outputs(fresh)
    for k in a:  # bit for bit: the same inputs give the same matrix, factorisation and solve
        assert np.array_equal(a[k], b[k]), k


def test_flow_has_memory_and_does_not_claim_otherwise(rng):
    used, fresh = _flow(), _flow()
    assert not FlowSolver.memoryless
    used.do_step(0.0, 10.0)  # one earlier step changes pⁿ
    used.do_step(10.0, 10.0)
    fresh.do_step(0.0, 10.0)
    assert not np.allclose(used.get("pressure"), fresh.get("pressure"))


def test_memoryless_component_may_repeat_only_its_last_step():
    m = _mechanics()
    m.do_step(0.0, 1.0)
    m.do_step(1.0, 1.0)
    m.do_step(1.0, 1.0)  # the last step again, without set_state
    assert m.time == 2.0
    with pytest.raises(InputError, match=r"component is at t=2\.0"):
        m.do_step(0.0, 1.0)  # not an earlier one


def test_component_with_memory_may_not_repeat_a_step():
    f = _flow()
    f.do_step(0.0, 1.0)
    with pytest.raises(InputError, match=r"do_step\(t=0\.0\) but component is at t=1\.0"):
        f.do_step(0.0, 1.0)

"""The topology controller with Taylor–Hood P2-P1 mechanics, split and monolithic.

The coarse Griffith scene of ``tests/coupler/test_adaptive_topology.py`` (1.2e4 cells, no tip
refinement), run past its first nucleation with P2 mechanics. With ``flow.stress_exchange =
"auto"`` the fixed-stress split exchanges σ̄ at the cell vertices, so at convergence it solves
the monolithic P2-P1 system: the critical pressure and the damage must agree with the monolithic
run, not merely be close. The controller resets the flow's σ̄ reference in the vertex form after
each nucleation (``TopologyController._update_flow_reference``).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from coupler.run import load_scene, run
from tests.coupler.test_adaptive_topology import SCENE, SMALL

P2 = [*SMALL, "mechanics.element=P2", "time.end=24 s", "time.steps=24", "coupling.rel_tol=1e-10"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = {}
    for scheme in ("monolithic", "fixed_stress"):
        d = tmp_path_factory.mktemp(scheme)
        out[scheme] = run(load_scene(SCENE, [*P2, f"coupling.scheme={scheme}"]), d).summary, d
    return out


def test_p2_split_and_monolithic_give_the_same_critical_pressure(runs):
    mono, split = runs["monolithic"][0], runs["fixed_stress"][0]
    assert mono["critical_pressure_Pa"] is not None, "the window must contain the first nucleation"
    # same discrete system, coupling tolerance 1e-10: p_c is located from the same D_T
    # polynomial, so it may differ only by the converged split's residual (bound 1e-6 relative,
    # measured ≈ 1e-10 on the full Griffith scene); the cell-mean exchange differs by ≈ 1e-4
    assert split["critical_pressure_Pa"] == pytest.approx(mono["critical_pressure_Pa"], rel=1e-6)


def _events(run_dir):
    return json.loads((run_dir / "events.json").read_text())["events"]


def test_p2_split_and_monolithic_damage_the_same_cells(runs):
    mono, split = runs["monolithic"][0]["topology"], runs["fixed_stress"][0]["topology"]
    assert mono["events"] >= 2, "the window must contain propagation"
    assert mono["nucleated_area_m2"] > 0
    same = 0
    for em, es in zip(_events(runs["monolithic"][1]), _events(runs["fixed_stress"][1]), strict=False):
        # the same D_T field, to the converged split's residual (≈ 1e-10 relative): its minimum
        # agrees to 1e-6 relative (as p_c above)
        assert es["min_td_J_m3"] == pytest.approx(em["min_td_J_m3"], rel=1e-6)
        if es["n_cells_nucleated"] != em["n_cells_nucleated"]:
            # a cell whose D_T lies within that residual of the β-bisection threshold may go
            # either way (a BLAS with other rounding moves one); the damage then differs and
            # the later events are those of another crack, so the comparison stops here
            assert abs(es["n_cells_nucleated"] - em["n_cells_nucleated"]) == 1
            break
        # the same cells: the same count, area and place, to rounding of their sums
        assert es["area_m2"] == pytest.approx(em["area_m2"], rel=1e-12)
        assert np.allclose(es["centroid_m"], em["centroid_m"], rtol=0.0, atol=1e-12)
        same += 1
    else:
        assert split["events"] == mono["events"]
    assert same >= 2, "fewer than two identical events: the comparison would not cover propagation"

"""Adaptive time stepping: more accuracy per solve, and a coupling tolerance tied to it."""

from __future__ import annotations

import numpy as np
import pytest

from components.flow import FlowParams
from components.materials import PoroMaterial
from components.mechanics import MechanicsParams, Roller
from components.mesh import rectangle
from coupler import CouplingSettings, Simulation, WellSchedule
from coupler.adaptive import AdaptiveSettings

H = 3600.0


def _ramp_sim():
    """Ramped well pressure (seed eq. 35) into a tight block: a 24 h transient with a cap at 12 h."""
    d = rectangle(5.0, 5.0, 0.5)
    mat = PoroMaterial.uniform(d.n_cells, E=17e9, nu=0.3, alpha=0.75, biot_modulus=1e10,
                               permeability=4e-14, viscosity=0.6)
    mech = MechanicsParams(boundary_conditions=tuple(Roller(boundary=b) for b in ("bottom", "left", "right", "top")))
    return Simulation.build(d, mat, mech, FlowParams(well="left", drained=("right",)),
                            CouplingSettings(rel_tol=1e-10), schedule=WellSchedule(rate=8e6 / (12 * H), cap=8e6))


def test_adaptive_ramp_is_more_accurate_per_solve_and_couples_less():
    report = np.arange(1, 25) * H
    ref = _ramp_sim()
    p_ref = []
    for t in report:  # reference: 50 uniform steps per hour (error ≈ 1/25 of the uniform run's)
        ref.run(times=np.linspace(ref.time, t, 51)[1:])
        p_ref.append(ref.field("pressure"))

    errs = []

    def probe(sim, _r):
        k = len(errs)
        if k < len(report) and abs(sim.time - report[k]) < 1e-6:
            errs.append(np.max(np.abs(sim.field("pressure") - p_ref[k])) / 8e6)

    ada = _ramp_sim()
    log = ada.run_adaptive(24 * H, AdaptiveSettings(accuracy=1e-3, p_ref=8e6), dt0=60.0,
                           report_times=report, on_step=probe)
    assert len(errs) == len(report)  # every report time was hit exactly
    per_hour = -(-log.solves // 24)  # uniform steps with at least as many solves
    uni = _ramp_sim()
    errs_u = []
    for k, t in enumerate(report):
        uni.run(times=np.linspace(uni.time, t, per_hour + 1)[1:])
        errs_u.append(np.max(np.abs(uni.field("pressure") - p_ref[k])) / 8e6)
    # measured: adaptive 1.5e-3, uniform 2.9e-3 with 68 vs 72 solves; require ≥ 1.3× better
    assert max(errs) * 1.3 < max(errs_u)
    # the coupling tolerance tied to the time error saves iterations (measured 217 vs 424)
    assert sum(ada.iterations) < 0.8 * sum(uni.iterations)


def test_coupling_tolerance_follows_accuracy(make_terzaghi):
    sim_loose, consts, p0 = make_terzaghi(n=20, coupling=CouplingSettings(rel_tol=1e-12))
    sim_tight, *_ = make_terzaghi(n=20, coupling=CouplingSettings(rel_tol=1e-12))
    t_end = 0.2 / consts.c_v
    sim_loose.run_adaptive(t_end, AdaptiveSettings(accuracy=1e-2, p_ref=p0), dt0=1e-3 * t_end)
    sim_tight.run_adaptive(t_end, AdaptiveSettings(accuracy=1e-4, p_ref=p0), dt0=1e-3 * t_end)
    # a looser accuracy stops the coupling earlier: fewer iterations per step
    assert np.mean(sim_loose.iterations) < np.mean(sim_tight.iterations)


def test_rejected_steps_are_rolled_back(make_terzaghi):
    sim, consts, p0 = make_terzaghi(n=20)
    t_end = 0.1 / consts.c_v
    # a huge first step after a small one forces rejections
    log = sim.run_adaptive(t_end, AdaptiveSettings(accuracy=1e-4, p_ref=p0, grow=50.0), dt0=1e-4 * t_end)
    assert log.rejected
    assert sim.time == pytest.approx(t_end)
    assert len(sim.reports) == len(log.accepted)


def test_bad_settings_named():
    with pytest.raises(ValueError, match=r"time\.adaptive\.accuracy = 2"):
        AdaptiveSettings(accuracy=2)

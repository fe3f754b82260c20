"""Mandel's problem against the series solution, including the Mandel–Cryer rise."""

from __future__ import annotations

import numpy as np
import pytest

from components import exact
from coupler import CouplingSettings

TIMES = (25.0, 50.0, 500.0, 5000.0)
A, B, F = 100.0, 10.0, 6e8


def _nearest(sim, x, y):
    p = sim.domain.mesh.p
    return int(np.argmin(np.hypot(p[0] - x, p[1] - y)))


def _run(make_mandel, acceleration):
    sim, consts, p0 = make_mandel(h=2.0, coupling=CouplingSettings(acceleration=acceleration, rel_tol=1e-10))
    out = {}
    for t in TIMES:
        sim.run(times=np.linspace(sim.time, t, 21)[1:])
        out[t] = (sim.field("pressure"), float(sim.field("plate_displacement_top")))
    return sim, consts, p0, out


@pytest.fixture(scope="module")
def anderson_run(make_mandel):
    return _run(make_mandel, "anderson")


@pytest.mark.parametrize("t", TIMES)
@pytest.mark.parametrize("x_over_a", [0.0, 0.9])
def test_pressure_within_two_percent(anderson_run, t, x_over_a):
    sim, consts, p0, out = anderson_run
    i = _nearest(sim, x_over_a * A, 0.0)
    p_ex = exact.mandel_pressure(x_over_a * A, t, a=A, force=F, consts=consts)
    # acceptance bound of the core issue: 2 % of p0; measured ≤ 1.2 % (worst at 0.9a, 25 s,
    # where the drained edge's boundary layer is two elements thick)
    assert abs(out[t][0][i] - p_ex) / p0 < 0.02


def test_mandel_cryer_rise(anderson_run):
    sim, _, p0, out = anderson_run
    i = _nearest(sim, 0.0, 0.0)
    # the exact centre pressure at 500 s is 1.0538 p0; the computed one must rise above p0 by
    # at least 4 % (its exact rise 5.4 % minus the 2 % accuracy bound), and above its 25 s value
    assert out[500.0][0][i] / p0 > 1.04
    assert out[500.0][0][i] > out[25.0][0][i]


@pytest.mark.parametrize("t", TIMES)
def test_plate_displacement_within_one_percent(anderson_run, t):
    _, consts, _, out = anderson_run
    u_ex = exact.mandel_plate_displacement(t, a=A, b=B, force=F, consts=consts)
    # acceptance bound of the core issue: 1 %; measured ≤ 0.1 %
    assert abs(out[t][1] / u_ex - 1) < 0.01


def test_anderson_cuts_iterations_by_1_5(anderson_run, make_mandel):
    sim_a = anderson_run[0]
    sim_p, *_ = _run(make_mandel, "none")
    total_a, total_p = sum(sim_a.iterations), sum(sim_p.iterations)
    # the core issue asks for a factor ≥ 1.5; measured ≈ 2.0 with AA(5)
    assert total_p / total_a >= 1.5, (total_p, total_a)
    # and the plain split is a contraction: every step converged within the cap
    assert all(r.converged for r in sim_p.reports)

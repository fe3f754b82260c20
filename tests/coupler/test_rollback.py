"""get_state / set_state give bit-for-bit rollback and never alias live fields."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture
def sim(make_mandel):
    s, *_ = make_mandel(h=5.0)
    s.run(dt=10.0, n_steps=2)
    return s


@pytest.mark.parametrize("component", ["flow", "mechanics"])
def test_step_reproduced_bit_for_bit(sim, component):
    c = getattr(sim, component)
    state = c.get_state()
    c.do_step(sim.time, 10.0)
    first = {k: c.get(k) for k, v in c.variables.items() if v.causality.value == "output"}
    c.set_state(state)
    assert c.time == state.time
    c.do_step(sim.time, 10.0)
    for k, v in first.items():
        assert np.array_equal(c.get(k), v), k  # bit for bit: same inputs, same factorisation


def test_coupled_step_reproduced_bit_for_bit(sim):
    states = (sim.flow.get_state(), sim.mechanics.get_state())
    t = sim.time
    sim.coupler.step(t, 10.0)
    p1, u1 = sim.field("pressure"), sim.field("displacement")
    sim.flow.set_state(states[0])
    sim.mechanics.set_state(states[1])
    sim.coupler.acc.start_step()
    sim.coupler.step(t, 10.0)
    assert np.array_equal(sim.field("pressure"), p1)
    assert np.array_equal(sim.field("displacement"), u1)


@pytest.mark.parametrize("component", ["flow", "mechanics"])
def test_saved_state_does_not_alias_live_fields(sim, component):
    c = getattr(sim, component)
    state = c.get_state()
    snapshot = {k: v.copy() for k, v in state.fields.items()}
    c.set("stiffness_factor", 0.5)     # change a live input
    c.do_step(sim.time, 10.0)          # change live fields
    for k, v in state.fields.items():
        assert np.array_equal(v, snapshot[k]), f"{component} state field {k} changed"
    # and a restored state is not aliased either: mutating the snapshot afterwards does nothing
    c.set_state(state)
    before = c.get_state()
    for v in state.fields.values():
        v[...] = np.nan if v.dtype.kind == "f" else v
    after = c.get_state()
    for k in before.fields:
        assert np.array_equal(before.fields[k], after.fields[k], equal_nan=False), k


def test_get_returns_copies(sim):
    p = sim.flow.get("pressure")
    p[:] = -1.0
    assert not np.array_equal(sim.flow.get("pressure"), p)

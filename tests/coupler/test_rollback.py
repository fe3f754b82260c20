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


def _counting_set_state(component):
    calls = []
    original = component.set_state

    def set_state(state):
        calls.append(state)
        original(state)

    component.set_state = set_state
    return calls


def test_memoryless_mechanics_is_not_rolled_back_between_passes(make_mandel):
    skip, _, _ = make_mandel(h=5.0)
    full, _, _ = make_mandel(h=5.0)
    full.mechanics.memoryless = False  # as an FMU without the declaration: rolled back every pass
    calls = _counting_set_state(skip.mechanics)
    skip.run(dt=10.0, n_steps=3)
    full.run(dt=10.0, n_steps=3)
    assert calls == []
    assert skip.iterations == full.iterations
    for name in ("pressure", "displacement"):  # bit for bit: the declaration holds
        assert np.array_equal(skip.field(name), full.field(name)), name


def test_failed_step_rolls_back_memoryless_mechanics(make_mandel):
    from coupler import CouplingDidNotConverge, CouplingSettings

    sim, _, _ = make_mandel(h=5.0, coupling=CouplingSettings(rel_tol=1e-12, max_iterations=3))
    before = sim.mechanics.get_state()
    with pytest.raises(CouplingDidNotConverge):
        sim.step(10.0)
    after = sim.mechanics.get_state()
    assert after.time == before.time
    for k in before.fields:
        assert np.array_equal(after.fields[k], before.fields[k]), k


@pytest.mark.parametrize("component", ["flow", "mechanics"])
def test_restoring_the_same_snapshot_again_restores_everything(sim, component, rng):
    """set_state may skip fields not replaced since this snapshot was last taken or restored;
    whatever happened in between (inputs, steps, another snapshot), every field comes back."""
    c = getattr(sim, component)
    state = c.get_state()
    other_inputs = [k for k, v in c.variables.items() if v.causality.value == "input" and v.location.value == "cell"]
    for round_ in range(3):
        for name in other_inputs:
            c.set(name, rng.uniform(0.5, 1.0, c.n_cells))
        c.do_step(sim.time, 10.0)
        if round_ == 1:
            c.set_state(c.get_state())  # another snapshot in between
        c.set_state(state)
        now = c.get_state()
        assert now.time == state.time
        assert set(now.fields) == set(state.fields)
        for k in state.fields:
            assert np.array_equal(now.fields[k], state.fields[k]), (round_, k)


def test_flow_rollback_borrows_the_snapshot_read_only_until_the_next_snapshot(sim):
    """The flow restores by holding the snapshot's arrays (no copy per pass): meanwhile a write
    into the snapshot raises instead of silently changing the restored component, and the next
    get_state hands them back writeable and no longer shared."""
    f = sim.flow
    state = f.get_state()
    f.do_step(sim.time, 10.0)
    f.set_state(state)
    p = state.fields["p"]
    with pytest.raises(ValueError, match="read-only"):
        p[0] = np.nan
    restored = f.get("pressure")
    assert np.array_equal(restored, p)
    f.get_state()  # hands the borrowed arrays back
    p[...] = np.nan  # a (forbidden) write now only changes the old snapshot
    assert np.array_equal(f.get("pressure"), restored)

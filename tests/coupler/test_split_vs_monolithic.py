"""The iterative splits converge to the monolithic solution of the same discretisation."""

from __future__ import annotations

import numpy as np
import pytest

from coupler import CouplingSettings


def _rel(a, b):
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


@pytest.mark.parametrize(
    "settings",
    [
        CouplingSettings(scheme="fixed_stress", acceleration="none", rel_tol=1e-10),
        CouplingSettings(scheme="fixed_stress", acceleration="anderson", rel_tol=1e-10),
        CouplingSettings(scheme="fixed_stress", acceleration="aitken", rel_tol=1e-10),
        CouplingSettings(scheme="fixed_stress", acceleration="anderson", reuse=2, rel_tol=1e-10),
        # τ = α²M/K_dr = 4 on Mandel: only the unconditionally stable splits, accelerated
        CouplingSettings(scheme="undrained", acceleration="anderson", rel_tol=1e-10),
    ],
    ids=["plain", "anderson", "aitken", "anderson-reuse", "undrained-anderson"],
)
def test_mandel_split_matches_monolithic(make_mandel, settings):
    mono, *_ = make_mandel(h=5.0, coupling=CouplingSettings(scheme="monolithic"))
    split, *_ = make_mandel(h=5.0, coupling=settings)
    times = np.linspace(0, 500.0, 11)[1:]
    mono.run(times=times)
    split.run(times=times)
    # issue bound: ≤ 1e-7 relative at coupling tolerance 1e-10 (the split error is
    # ~ tolerance × contraction/(1 − contraction) per step, accumulated over 10 steps)
    for name in ("pressure", "displacement", "mean_total_stress"):
        assert _rel(split.field(name), mono.field(name)) < 1e-7, name


@pytest.mark.parametrize("scheme", ["fixed_strain", "drained", "undrained"])
def test_weakly_coupled_splits_match_monolithic(make_terzaghi, scheme):
    # τ = α²M/K_dr = 0.125 < 1: every split converges here (Kim et al.), to the same answer
    coupling = CouplingSettings(scheme=scheme, acceleration="none", rel_tol=1e-11)
    mono, *_ = make_terzaghi(n=20, biot_modulus=1e7, coupling=CouplingSettings(scheme="monolithic"))
    split, *_ = make_terzaghi(n=20, biot_modulus=1e7, coupling=coupling)
    for sim in (mono, split):
        sim.run(dt=5.0, n_steps=5)
    assert _rel(split.field("pressure"), mono.field("pressure")) < 1e-7
    assert _rel(split.field("displacement"), mono.field("displacement")) < 1e-7


def test_monolithic_factorises_once_for_fixed_dt(make_mandel):
    mono, *_ = make_mandel(h=5.0, coupling=CouplingSettings(scheme="monolithic"))
    mono.run(dt=10.0, n_steps=5)
    assert mono.coupler.n_factorizations == 1


def test_split_factorises_once_while_matrices_fixed(make_mandel):
    sim, *_ = make_mandel(h=5.0)
    sim.run(dt=10.0, n_steps=5)
    # one flow factorisation for the one Δt and one mechanics factorisation, across
    # ~50 coupling iterations: only right-hand sides change
    assert sim.flow.n_factorizations == 1
    assert sim.mechanics.n_factorizations == 1
    sim.run(dt=20.0, n_steps=1)
    assert sim.flow.n_factorizations == 2  # Δt changed
    assert sim.mechanics.n_factorizations == 1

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


def _mandel_p2(coupling, stress_exchange="vertices", element="P2"):
    """Mandel's quarter specimen (conftest's set) with P2 mechanics, h = 5 m."""
    from components import exact
    from components.flow import FlowParams
    from components.materials import PoroMaterial
    from components.mechanics import MechanicsParams, RigidPlate, Roller
    from components.mesh import rectangle
    from coupler import Simulation
    from tests.conftest import MANDEL as m

    d = rectangle(m["a"], m["b"], 5.0)
    consts = exact.BiotConstants(lam=m["lam"], mu=m["mu"], alpha=m["alpha"], biot_modulus=m["biot_modulus"],
                                 permeability=m["permeability"], viscosity=m["viscosity"])
    mat = PoroMaterial.uniform(d.n_cells, E=consts.E, nu=consts.nu, alpha=m["alpha"],
                               biot_modulus=m["biot_modulus"], permeability=m["permeability"],
                               viscosity=m["viscosity"])
    mech = MechanicsParams(element=element, equilibrate_at_start=True, boundary_conditions=(
        Roller(boundary="left"), Roller(boundary="bottom"), RigidPlate(boundary="top", force=m["force"])))
    return Simulation.build(d, mat, mech, FlowParams(drained=("right",), stress_exchange=stress_exchange),
                            coupling, initial_pressure=exact.mandel_initial_pressure(a=m["a"], force=m["force"],
                                                                                   consts=consts))


@pytest.fixture(scope="module")
def mandel_p2_monolithic():
    mono = _mandel_p2(CouplingSettings(scheme="monolithic"), stress_exchange="cell_mean")
    mono.run(times=np.linspace(0, 500.0, 11)[1:])
    return mono


@pytest.mark.parametrize("acceleration", ["none", "anderson"])
def test_p2_split_with_vertex_stress_matches_monolithic(mandel_p2_monolithic, acceleration):
    split = _mandel_p2(CouplingSettings(scheme="fixed_stress", acceleration=acceleration, rel_tol=1e-10))
    split.run(times=np.linspace(0, 500.0, 11)[1:])
    # the same bound and reason as for P1 above (measured 2.6e-10 / 1.4e-9 on pressure)
    for name in ("pressure", "displacement", "mean_total_stress"):
        assert _rel(split.field(name), mandel_p2_monolithic.field(name)) < 1e-7, name


def test_p2_split_with_cell_means_does_not(mandel_p2_monolithic):
    # the cell-mean exchange integrates the linear div u of a P2 cell as its mean: it converges
    # to another discrete solution (3.6e-4 off in pressure here), which is why "vertices" exists
    split = _mandel_p2(CouplingSettings(scheme="fixed_stress", rel_tol=1e-10), stress_exchange="cell_mean")
    split.run(times=np.linspace(0, 500.0, 11)[1:])
    assert _rel(split.field("pressure"), mandel_p2_monolithic.field("pressure")) > 1e-5


def test_vertex_stress_needs_a_mechanics_that_outputs_it():
    with pytest.raises(ValueError, match="mean_total_stress_vertices"):
        _mandel_p2(CouplingSettings(scheme="fixed_stress"), element="P1")


def test_monolithic_block_does_not_depend_on_the_flow_exchange_form(mandel_p2_monolithic):
    # the block couples ∫ q α div u exactly whatever σ̄ form the flow records, so a vertex-form
    # flow must give the same monolithic solution (bound: rounding of one factorised solve
    # per step over 10 steps, measured ≈ 1e-14; 1e-10 leaves room for pivot-order changes)
    mono = _mandel_p2(CouplingSettings(scheme="monolithic"), stress_exchange="vertices")
    mono.run(times=np.linspace(0, 500.0, 11)[1:])
    for name in ("pressure", "displacement"):
        assert _rel(mono.field(name), mandel_p2_monolithic.field(name)) < 1e-10, name


def test_split_with_a_released_band_matches_monolithic(make_mandel):
    """A smeared crack (normal release, components/mechanics/release.py) across Mandel's specimen:
    the exchanged σ̄ keeps the fluid content α ε_v of the total strain, so the split converges to
    the monolithic block, which couples through α div u directly."""
    sims = []
    for coupling in (CouplingSettings(scheme="monolithic"),
                     CouplingSettings(scheme="fixed_stress", acceleration="anderson", rel_tol=1e-10)):
        sim, *_ = make_mandel(h=5.0, coupling=coupling)
        y = sim.domain.centroids[:, 1]
        band = np.abs(y - 0.5 * y.max()) < 6.0
        sim.mechanics.set("crack_release", np.where(band, 0.9, 0.0))
        sim.mechanics.set("crack_angle", 0.5 * np.pi + 0.3)
        sim.run(times=np.linspace(0, 500.0, 6)[1:])
        sims.append(sim)
    mono, split = sims
    # Mandel compresses the band: w < 0 (the mechanics releases whatever it is told; keeping
    # w ≥ 0 is the contact rule's job)
    assert mono.mechanics.get("crack_opening").min() < 0
    # the bound of the Mandel comparison above (tolerance 1e-10, five steps)
    for name in ("pressure", "displacement", "mean_total_stress"):
        assert _rel(split.field(name), mono.field(name)) < 1e-7, name
    # and the release matters: without it the pressure differs by far more than that
    plain, *_ = make_mandel(h=5.0, coupling=CouplingSettings(scheme="monolithic"))
    plain.run(times=np.linspace(0, 500.0, 6)[1:])
    assert _rel(plain.field("pressure"), mono.field("pressure")) > 1e-3


def test_cholmod_ldl_block_matches_superlu_and_updates_on_a_contact_toggle(make_mandel):
    """block_solver = "cholmod": the LDLᵀ of the quasi-definite block solves the same system as
    SuperLU's LU (both direct: agreement to rounding, bound 1e-10), and when a band of cells is
    released between steps (a contact toggle, a few rows) the kept factor is updated by low rank,
    not refactorised, and still gives SuperLU's fresh solution."""
    pytest.importorskip("sksparse.cholmod")
    runs = []
    for solver in ("superlu", "cholmod"):
        sim, *_ = make_mandel(h=2.0, coupling=CouplingSettings(scheme="monolithic", block_solver=solver))
        sim.run(times=[100.0, 200.0])
        c = sim.domain.centroids
        mid = 0.5 * c.max(axis=0)
        band = np.argsort(np.hypot(*(c - mid).T))[:8]  # 8 cells: a few rows of the 805-unknown block
        sim.mechanics.set("crack_release", np.where(np.isin(np.arange(len(c)), band), 0.9, 0.0))
        sim.mechanics.set("crack_angle", 0.5 * np.pi + 0.3)
        sim.run(times=[300.0, 400.0])
        runs.append(sim)
    lu, ldl = runs
    for name in ("pressure", "displacement", "mean_total_stress"):
        assert _rel(ldl.field(name), lu.field(name)) < 1e-10, name
    f = ldl.coupler._factor
    assert f.ldl
    assert f.n_factorizations == 1  # the release was an update, not a refactorisation
    assert f.n_updates == 1
    assert f.update_rank > 0
    assert lu.coupler.n_factorizations == ldl.coupler.n_factorizations == 2  # both re-assembled once


def test_cholmod_block_solver_is_refused_without_scikit_sparse(make_mandel, monkeypatch):
    import coupler.monolithic as mono

    monkeypatch.setattr(mono, "_cholmod", lambda: None)
    with pytest.raises(ImportError, match=r"coupling.block_solver = 'cholmod' needs scikit-sparse"):
        make_mandel(h=5.0, coupling=CouplingSettings(scheme="monolithic", block_solver="cholmod"))
    with pytest.raises(ValueError, match=r"coupling.block_solver = 'mumps'"):
        CouplingSettings(scheme="monolithic", block_solver="mumps")


def test_cholmod_block_keeps_one_pattern_when_entries_cancel(make_mandel):
    """The sparse products drop entries that cancel to zero, so the assembled block's pattern
    depends on its values; on the kept pattern (the union of those seen) a changed block has the
    factorised pattern and the same values."""
    import scipy.sparse as sp

    pytest.importorskip("sksparse.cholmod")
    sim, *_ = make_mandel(h=5.0, coupling=CouplingSettings(scheme="monolithic", block_solver="cholmod"))
    c = sim.coupler
    A = sp.csc_matrix(np.array([[4.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 2.0]]))
    B = A.tolil()
    B[0, 1] = B[1, 0] = 0.0  # cancelled: dropped from B's pattern
    B[0, 2] = B[2, 0] = 0.5  # new: outside A's pattern
    B = sp.csc_matrix(B)
    B.eliminate_zeros()
    a, b = c._on_fixed_pattern(A), c._on_fixed_pattern(B)
    again = c._on_fixed_pattern(A)
    assert b.nnz == again.nnz == 9  # the union: every entry of either
    np.testing.assert_array_equal(b.indices, again.indices)
    np.testing.assert_array_equal(b.toarray(), B.toarray())
    np.testing.assert_array_equal(a.toarray(), A.toarray())


def test_cholmod_block_rescales_and_refactorises_for_a_new_dt(make_mandel):
    """A new Δt changes every row of the flow block: the LDLᵀ path scales and factorises afresh
    (rather than updating a factor whose scaling was that of the old Δt), and still matches SuperLU."""
    pytest.importorskip("sksparse.cholmod")
    sims = []
    for solver in ("superlu", "cholmod"):
        sim, *_ = make_mandel(h=5.0, coupling=CouplingSettings(scheme="monolithic", block_solver=solver))
        sim.run(times=[10.0, 20.0, 400.0])  # Δt = 10, 10, 380 s
        sims.append(sim)
    lu, ldl = sims
    assert ldl.coupler._factor_dt == pytest.approx(380.0)
    # scaled for the new Δt: the factorised block has unit diagonal magnitudes again (with the
    # scaling of Δt = 10 s kept, the flow rows' diagonal would be off by the change of Δt·A)
    np.testing.assert_allclose(np.abs(ldl.coupler._factor._A.diagonal()), 1.0, rtol=1e-12)
    for name in ("pressure", "displacement"):
        assert _rel(ldl.field(name), lu.field(name)) < 1e-10, name

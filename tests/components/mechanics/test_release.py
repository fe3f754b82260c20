"""Normal release of a cell (components/mechanics/release.py): a smeared crack in the mechanics.

Checked against closed forms on a homogeneous block (P1 is exact for uniform strain), against an
energy computed cell by cell from the strain output (independent of the assembly), and for the
interface: inputs validated before any solve, full and reduced stiffness consistent, the state
restoring the release bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from components.interface import InputError
from components.materials import PoroMaterial
from components.mechanics import MechanicsParams, MechanicsSolver
from components.mechanics.params import Roller, Traction
from components.mechanics.release import NormalRelease, normal_stiffness
from components.mesh import rectangle

E, NU, T = 1e9, 0.25, 1e6


def _material(domain):
    return PoroMaterial.uniform(domain.n_cells, E=E, nu=NU, alpha=1.0, biot_modulus=1e10,
                                permeability=1e-15, viscosity=1e-3)


def _uniaxial(domain, axis: int, **inputs) -> MechanicsSolver:
    """Rollers on left and bottom, traction T on the face normal to ``axis``."""
    t = (T, 0.0) if axis == 0 else (0.0, T)
    face = "right" if axis == 0 else "top"
    bcs = (Roller(boundary="left"), Roller(boundary="bottom"), Traction(boundary=face, traction=t))
    m = MechanicsSolver(domain, _material(domain), MechanicsParams(boundary_conditions=bcs))
    for k, v in inputs.items():
        m.set(k, v)
    m.setup(0.0)
    m.do_step(0.0, 1.0)
    return m


def _released_compliance(lam: float, mu: float, r: float, axis: int) -> np.ndarray:
    """Strain (xx, yy, engineering xy) of σ = C_r e with σ = T along ``axis``, the crack normal
    along the same axis: C_r = C − r (C n⊗n)(C n⊗n)ᵀ/(λ + 2μ) in Voigt form."""
    C = np.array([[lam + 2 * mu, lam, 0.0], [lam, lam + 2 * mu, 0.0], [0.0, 0.0, mu]])
    cnn = C[:, axis].copy()
    Cr = C - r * np.outer(cnn, cnn) / (lam + 2 * mu)
    s = np.zeros(3)
    s[axis] = T
    return np.linalg.solve(Cr, s)


@pytest.fixture(scope="module")
def block():
    return rectangle(1.0, 1.0, 0.125)


@pytest.mark.parametrize("axis", [0, 1])
def test_uniaxial_load_across_a_released_block_matches_the_released_compliance(block, axis):
    r = 0.9
    m = _uniaxial(block, axis, crack_release=r, crack_angle=0.5 * np.pi * axis)
    lam, mu = m.material.lam[0], m.material.mu[0]
    eps = _released_compliance(lam, mu, r, axis)
    e = m.get("strain")
    # a uniform strain is exact in P1: only the solver's round-off (≈ 1e-13 relative) is left
    np.testing.assert_allclose(e[:, 0], eps[0], rtol=1e-9, atol=1e-9 * abs(eps[axis]))
    np.testing.assert_allclose(e[:, 1], eps[1], rtol=1e-9, atol=1e-9 * abs(eps[axis]))
    np.testing.assert_allclose(e[:, 2], 0.0, atol=1e-9 * abs(eps[axis]))
    # the opening is r times the normal effective stress the rock would carry, over λ + 2μ
    w = r * (lam * (eps[0] + eps[1]) + 2 * mu * eps[axis]) / (lam + 2 * mu)
    np.testing.assert_allclose(m.get("crack_opening"), w, rtol=1e-9)
    # the exchange σ̄ is K_b ε_v of the total strain (α p = 0, no σ0), not the released mean
    # (T + σ_zz)/3 with σ_zz = λ ε_v − λ w, which is lower by K_b w
    kb = lam + 2 * mu / 3
    np.testing.assert_allclose(m.get("mean_total_stress"), kb * (eps[0] + eps[1]), rtol=1e-9)
    np.testing.assert_allclose(kb * (eps[0] + eps[1]) - kb * w, (T + lam * (eps[0] + eps[1]) - lam * w) / 3.0,
                               rtol=1e-9)


def test_without_release_the_block_is_the_rock(block):
    m0 = _uniaxial(block, 0)
    m1 = _uniaxial(block, 0, crack_release=0.0, crack_angle=0.3)
    assert np.array_equal(m0.get("displacement"), m1.get("displacement"))
    assert not np.any(m1.get("crack_opening"))


@pytest.mark.parametrize("theta", [0.0, 0.4, 1.3, 2.9])
def test_released_stiffness_is_the_cell_energy_less_the_released_normal_energy(block, theta):
    """uᵀK_r u = Σ |T| [e:Ce − r (n·Ce·n)²/(λ + 2μ)], with e from the strain output and n·Ce·n
    from the stress helpers of topology.contact: independent of the operator's assembly."""
    from topology.contact import effective_stress, normal_component

    rng = np.random.default_rng(3)
    m = MechanicsSolver(block, _material(block), MechanicsParams(boundary_conditions=(Roller(boundary="left"),)))
    release = np.where(rng.random(block.n_cells) < 0.4, rng.uniform(0.1, 0.99, block.n_cells), 0.0)
    angle = theta + rng.normal(0.0, 0.2, block.n_cells)
    m.set("crack_release", release)
    m.set("crack_angle", angle)
    K = m.system().K
    u = rng.normal(size=m.ndof)
    m.load_solution(0.0, u)
    e = m.get("strain")
    mat = m.material
    sig = effective_stress(e, lam=mat.lam, mu=mat.mu, insitu_stress=np.zeros((block.n_cells, 4)))
    energy = sig[:, 0] * e[:, 0] + sig[:, 1] * e[:, 1] + 2 * sig[:, 2] * e[:, 2]
    n = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    snn = normal_component(sig, n)
    energy -= release * snn ** 2 / (mat.lam + 2 * mat.mu)
    expected = float((block.areas * energy).sum())
    # two sums of the same ~1e3 terms in different orders: 1e-12 relative
    assert float(u @ (K @ u)) == pytest.approx(expected, rel=1e-12)


def test_each_released_cell_is_a_rank_one_change(block):
    m = MechanicsSolver(block, _material(block), MechanicsParams(boundary_conditions=(Roller(boundary="left"),)))
    K0 = m.system().K.toarray()
    cells = np.array([3, 40, 41, 97])
    rel = np.zeros(block.n_cells)
    rel[cells] = 0.999
    m.set("crack_release", rel)
    m.set("crack_angle", 0.7)
    dK = K0 - m.system().K.toarray()
    s = np.linalg.svd(dK, compute_uv=False)
    # one positive singular value per released cell; the rest is round-off of K's entries
    assert np.count_nonzero(s > 1e-9 * s[0]) == cells.size
    assert np.allclose(dK, dK.T, rtol=0, atol=1e-12 * np.abs(K0).max())


def test_reduced_and_full_stiffness_agree(block):
    m = _uniaxial(block, 0, crack_release=np.linspace(0, 0.95, block.n_cells), crack_angle=0.25)
    ms = m.system()
    Kr = (ms.T.T @ ms.K @ ms.T).toarray()
    # the same entries summed in a different order (slot by slot against sparse products): round-off
    np.testing.assert_allclose(m._reduced_stiffness().toarray(), Kr, rtol=0, atol=1e-12 * np.abs(Kr).max())


def test_released_prestress_sheds_the_normal_part_and_keeps_the_shear():
    s0 = np.array([[-2e6, -1e6, 0.3e6, -1.5e6]])
    theta = np.array([0.6])
    lam, mu = np.array([2e9]), np.array([1e9])
    rel = NormalRelease.of(np.array([0.75]), theta, lam=lam, mu=mu,
                           strain=tuple(sp.csr_matrix((1, 6)) for _ in range(3)))
    out = rel.released_prestress(s0)[0]
    n = np.array([np.cos(theta[0]), np.sin(theta[0])])
    t = np.array([-n[1], n[0]])

    def ten(v):
        return np.array([[v[0], v[2]], [v[2], v[1]]])

    assert n @ ten(out) @ n == pytest.approx(0.25 * (n @ ten(s0[0]) @ n), rel=1e-12)
    assert t @ ten(out) @ n == pytest.approx(t @ ten(s0[0]) @ n, rel=1e-12)
    cnn, m = normal_stiffness(theta, lam, mu)
    assert cnn[0, 3] == lam[0]
    assert m[0] == lam[0] + 2 * mu[0]


@pytest.mark.parametrize("value", [1.0, -0.1, 1.5])
def test_release_outside_the_unit_interval_is_rejected_before_a_solve(block, value):
    m = MechanicsSolver(block, _material(block), MechanicsParams(boundary_conditions=(Roller(boundary="left"),)))
    with pytest.raises(InputError, match=r"crack_release: value .* outside the allowed range \[0, 1\)"):
        m.set("crack_release", value)


def test_release_needs_p1(block):
    m = MechanicsSolver(block, _material(block), MechanicsParams(element="P2",
                                                                 boundary_conditions=(Roller(boundary="left"),)))
    m.set("crack_release", 0.0)  # none released: allowed
    with pytest.raises(InputError, match="needs element 'P1'"):
        m.set("crack_release", 0.5)


def test_state_restores_the_release_bit_for_bit(block):
    m = _uniaxial(block, 0, crack_release=0.9, crack_angle=0.2)
    u0 = m.get("displacement")
    st = m.get_state()
    m.set("crack_release", 0.0)  # a live change after get_state leaves the saved copy alone
    m.set("crack_angle", 1.0)
    m.do_step(1.0, 1.0)
    assert not np.array_equal(m.get("displacement"), u0)
    assert np.all(st.fields["in:crack_release"] == 0.9)
    assert np.all(st.fields["in:crack_angle"] == 0.2)
    m.set_state(st)
    m.do_step(1.0, 1.0)
    assert np.array_equal(m.get("displacement"), u0)


@pytest.mark.parametrize("plate", [False, True], ids=["dofs dropped", "rigid plate (merged dofs)"])
def test_stiffness_updated_on_the_changed_cells_equals_a_fresh_assembly_bit_for_bit(plate):
    """The re-solves of the nucleation and contact loops update the kept reduced stiffness on the
    entries of the changed cells only (``_changed_stiffness``). That must be the matrix a fresh
    assembly gives, to the last bit (a resumed run assembles afresh and must continue the
    uninterrupted one bit for bit), and its returned change must be exactly new − old."""
    from components.mechanics.params import Fixed, RigidPlate

    d = rectangle(1.0, 1.0, 0.05)
    top = RigidPlate(boundary="top", force=-1e6) if plate else Traction(boundary="top", traction=(0.0, -T))
    m = MechanicsSolver(d, _material(d), MechanicsParams(boundary_conditions=(Fixed(boundary="bottom"),
                                                                              Roller(boundary="left"), top)))
    rng = np.random.default_rng(7)
    nc = d.n_cells
    rho, rel = np.where(rng.random(nc) < 0.1, 1e-5, 1.0), np.where(rng.random(nc) < 0.2, 0.99, 0.0)
    ang = rng.random(nc) * np.pi
    m.set("stiffness_factor", rho), m.set("crack_release", rel), m.set("crack_angle", ang)
    m.setup(0.0)
    m.do_step(0.0, 1.0)
    n_updated = 0
    for trial in range(6):
        c = rng.choice(nc, 12, replace=False)
        rho[c[:4]] = 1e-5                     # nucleation
        rel[c[4:8]] = 0.99 - rel[c[4:8]]      # contact toggles, both ways
        ang[c[8:]] += 0.3                     # new crack normals (of open and closed cells)
        if trial == 5:
            rel[:] = 0.0                      # every cell closes: the release part vanishes
        old = m._Kred.data.copy()
        m.set("stiffness_factor", rho), m.set("crack_release", rel), m.set("crack_angle", ang)
        delta = m._changed_stiffness()
        fresh = m._reduced_stiffness()
        if delta is None:  # more than INCREMENTAL_CELLS of the cells changed (the last trial)
            assert trial == 5
            continue
        n_updated += 1
        assert np.array_equal(m._Kred.data, fresh.data)
        assert np.array_equal(m._Kred.indices, fresh.indices)
        assert np.array_equal(m._Kred.indptr, fresh.indptr)
        change = (fresh - sp.csc_matrix((old, fresh.indices, fresh.indptr), shape=fresh.shape)).tocoo()
        change.eliminate_zeros()
        assert delta.nnz == change.nnz > 0
        assert np.array_equal(delta.toarray(), change.toarray())
        m._Kred_inputs = tuple(a.copy() for a in m._stiffness_inputs())  # as _ensure_factor records
    assert n_updated == 5


def test_a_failed_refactorisation_leaves_no_half_updated_stiffness(monkeypatch):
    """``_changed_stiffness`` updates the kept matrix in place before the factor is refreshed. If
    that refresh raises (a singular update, an interrupt), the kept matrix no longer matches the
    factor nor the inputs it was recorded with; the next solve must then start afresh and give
    what a fresh component gives, bit for bit, not an update that sees no change."""
    from components.mechanics import solver as solver_module
    from components.mechanics.params import Fixed

    d = rectangle(1.0, 1.0, 0.05)
    params = MechanicsParams(boundary_conditions=(Fixed(boundary="bottom"), Roller(boundary="left"),
                                                  Traction(boundary="top", traction=(0.0, -T))))
    rng = np.random.default_rng(3)
    rel0, ang = np.where(rng.random(d.n_cells) < 0.2, 0.99, 0.0), rng.random(d.n_cells) * np.pi
    m = MechanicsSolver(d, _material(d), params)
    m.set("crack_release", rel0), m.set("crack_angle", ang)
    m.setup(0.0)
    m.do_step(0.0, 1.0)
    rho = np.ones(d.n_cells)
    rho[rng.choice(d.n_cells, 5, replace=False)] = 1e-5  # a nucleation: an in-place update
    m.set("stiffness_factor", rho)

    def failing(*args, **kwargs):
        raise RuntimeError("refactorisation failed")

    real = solver_module.refactor
    monkeypatch.setattr(solver_module, "refactor", failing)
    with pytest.raises(RuntimeError, match="refactorisation failed"):
        m.do_step(1.0, 1.0)
    monkeypatch.setattr(solver_module, "refactor", real)
    m.do_step(1.0, 1.0)

    fresh = MechanicsSolver(d, _material(d), params)
    fresh.set("crack_release", rel0), fresh.set("crack_angle", ang), fresh.set("stiffness_factor", rho)
    fresh.setup(1.0)
    fresh.do_step(1.0, 1.0)
    assert np.array_equal(m.get("displacement"), fresh.get("displacement"))


def test_a_factor_refreshed_with_its_own_matrix_changed_in_place_needs_the_delta():
    """Updated in place, the factorised matrix cannot be compared with itself: without the change
    given, the refresh would silently keep the old factor."""
    from components.fem import Factorization

    A = sp.csc_matrix(np.array([[4.0, 1.0], [1.0, 3.0]]))
    f = Factorization(A, backend="superlu")
    A.data[0] = 5.0
    with pytest.raises(ValueError, match="changed in place needs its delta"):
        f.refreshed(A)
    g = f.refreshed(A, delta=sp.coo_matrix(([1.0], ([0], [0])), shape=(2, 2)))
    np.testing.assert_allclose(g.solve(np.array([5.0, 4.0])), np.linalg.solve(A.toarray(), [5.0, 4.0]))


@pytest.mark.parametrize("follows", [False, True], ids=["prestress carried", "prestress follows damage"])
def test_load_updated_on_the_changed_cells_matches_a_fresh_assembly(follows):
    """A nucleation or contact toggle changes the prestress term of a few cells; the reduced load
    vector is then updated by their difference (``_updated_load``), not assembled over all cells.
    It must equal the fresh load to rounding (the sums run in another order: 1e-12 of its largest
    entry is 1e4 × the double epsilon), be used at all (the test would pass vacuously on the full
    path), and after ``discard_factorizations`` (a checkpoint) the next load is the fresh one bit
    for bit."""
    from components.mechanics.params import Fixed

    d = rectangle(1.0, 1.0, 0.05)
    params = MechanicsParams(boundary_conditions=(Fixed(boundary="bottom"), Roller(boundary="left"),
                                                  Traction(boundary="top", traction=(0.0, -T))),
                             insitu_stress=(-2e6, -3e6, 0.4e6, -2.5e6), prestress_follows_damage=follows)
    m = MechanicsSolver(d, _material(d), params)
    rng = np.random.default_rng(11)
    nc = d.n_cells
    rho, rel, ang = np.ones(nc), np.where(rng.random(nc) < 0.2, 0.99, 0.0), rng.random(nc) * np.pi
    zeta = np.ones(nc)
    for k, v in (("stiffness_factor", rho), ("crack_release", rel), ("crack_angle", ang)):
        m.set(k, v)
    m.setup(0.0)
    m.do_step(0.0, 1.0)
    calls = []
    original = m._updated_load
    m._updated_load = lambda: calls.append(original()) or calls[-1]
    for _ in range(5):
        c = rng.choice(nc, 12, replace=False)
        rho[c[:3]] = 1e-5
        zeta[c[3:5]] = 0.0
        rel[c[5:9]] = 0.99 - rel[c[5:9]]
        ang[c[9:]] += 0.3
        for k, v in (("stiffness_factor", rho), ("prestress_factor", zeta), ("crack_release", rel),
                     ("crack_angle", ang)):
            m.set(k, v)
        m.do_step(0.0, 1.0)
        fresh = m._Tt @ m._external_load() + m._plate_rhs()
        assert np.abs(m._rhs0 - fresh).max() <= 1e-12 * np.abs(fresh).max()
    assert calls == [True] * 5
    m.discard_factorizations()
    m.do_step(0.0, 1.0)
    assert calls[-1] is False
    assert np.array_equal(m._rhs0, m._Tt @ m._external_load() + m._plate_rhs())

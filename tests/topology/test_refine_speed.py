"""Cost levers of the crack-tip refinement and of the re-solves after a nucleation or contact toggle."""

from __future__ import annotations

import doctest

import numpy as np
import pytest
from skfem import Basis, BilinearForm, ElementTriP1, MeshTri
from skfem.helpers import dot, grad

import components.fem as fem
from components.fem import CellwiseMatrix, Factorization, factorization_counts, split_low_rank
from topology.refine import ahead_points


def test_fem_doctests():
    assert doctest.testmod(fem, raise_on_error=False).failed == 0


def test_ahead_track_follows_the_damage_behind_each_tip():
    # two tips of a straight crack along x = y, damage behind each
    s = np.linspace(-1.0, 1.0, 41)
    crack = np.stack([s, s], axis=1) / np.sqrt(2)
    tips = np.array([[0.75, 0.75], [-0.75, -0.75]])
    track = ahead_points(tips, crack[np.abs(s) < 1.0], gap=0.1, reach=0.4, length=0.5, spacing=0.1)
    assert track.shape == (10, 2)
    # every point lies on the crack's line (the direction of growth), beyond its tip
    np.testing.assert_allclose(track[:, 0], track[:, 1], atol=1e-12)
    assert np.all(np.abs(track[:, 0]) > 0.75)
    assert np.abs(track[:, 0]).max() == pytest.approx(0.75 + 0.5 / np.sqrt(2), rel=1e-12)
    # no damage behind: no track
    assert ahead_points(tips, np.empty((0, 2)), gap=0.1, reach=0.4, length=0.5, spacing=0.1).shape == (0, 2)


def _laplace_mass(n: int = 40):
    m = MeshTri.init_tensor(np.linspace(0, 1, n), np.linspace(0, 1, n))
    op = CellwiseMatrix.from_form(BilinearForm(lambda u, v, w: dot(grad(u), grad(v)) + u * v),
                                  Basis(m, ElementTriP1()))
    return m, op


def test_split_low_rank_reproduces_an_indefinite_change():
    m, op = _laplace_mass()
    rng = np.random.default_rng(1)
    c = np.ones(m.t.shape[1])
    c2 = c.copy()
    cells = rng.choice(c.size, 20, replace=False)
    c2[cells[:10]], c2[cells[10:]] = 1e-5, 4.0  # some cells soften, others stiffen
    delta = op.matrix(c2) - op.matrix(c)
    pos, neg = split_low_rank(delta)
    recon = (pos @ pos.T - neg @ neg.T).toarray()
    # round-off of an eigendecomposition of O(1) blocks
    np.testing.assert_allclose(recon, delta.toarray(), atol=1e-12 * abs(delta).max())
    assert pos.shape[1] > 0
    assert neg.shape[1] > 0


def test_contact_toggle_is_a_factor_update_not_a_refactorisation():
    pytest.importorskip("sksparse.cholmod")
    m, op = _laplace_mass()
    rng = np.random.default_rng(2)
    c = np.where(rng.random(m.t.shape[1]) < 0.1, 1e-5, 1.0)
    f = Factorization(op.matrix(c))
    toggled = c.copy()
    flip = rng.choice(c.size, 30, replace=False)
    toggled[flip] = np.where(c[flip] < 1.0, 1.0, 1e-5)  # open cells close and closed ones open
    A = op.matrix(toggled)
    before = factorization_counts()
    g = f.refreshed(A)
    after = factorization_counts()
    assert g is f
    assert after["factorizations"] == before["factorizations"]
    assert after["updates"] == before["updates"] + 1
    b = rng.standard_normal(A.shape[0])
    x = g.solve(b)
    # the updated factor solves the toggled matrix to the accuracy the update check demands
    assert np.linalg.norm(A @ x - b) / np.linalg.norm(b) <= fem.UPDATE_RESIDUAL_TOL
    assert factorization_counts()["fallbacks"] == before["fallbacks"]  # no refactorisation fallback

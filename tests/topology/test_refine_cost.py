"""The faster crack-tip refinement builds exactly the mesh that scikit-fem's refinement builds.

[TEST_1] :func:`components.edges.mesh_edges` (a sort of integer keys) and
:func:`components.edges.edge_cells` give scikit-fem's own ``facets``, ``t2f`` and ``f2t`` of a
triangle mesh, array for array;
[TEST_2] :func:`topology.refine.refined_cells` gives ``mesh.refined(cells)`` (vertices, cells and
subdomains identical) for arbitrary marked sets, including the red-green-blue closure of marks
that propagate across the mesh;
[TEST_3] :func:`topology.refine.refine_mesh_near` gives the mesh of the reference loop (every
pass marks the coarse cells whose centroid lies within the radius, then ``mesh.refined``),
with its edges, the inverse map ``f2t`` and the boundary facets scikit-fem would compute;
[TEST_4] the trigger test of :func:`topology.refine.refine_around` over the coarse cells near the
inclusion answers as the KD-tree query of every centroid.

Equality is exact: the same integer operations on the same arrays, no tolerance involved.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree
from skfem import MeshTri

from components.edges import edge_cells, mesh_edges, with_edges
from components.mesh import Domain
from topology.refine import interpolate_p1, refine_mesh_near, refined_cells, split_cells, transfer_domain


def graded_mesh() -> MeshTri:
    m = MeshTri.init_tensor(np.linspace(-1.0, 1.0, 13), np.linspace(-1.0, 1.0, 11))
    m = m.refined(np.flatnonzero(np.hypot(*m.p[:, m.t].mean(axis=1)) < 0.5))
    rng = np.random.default_rng(3)
    p = m.p.copy()
    inner = ~np.isin(np.arange(p.shape[1]), m.boundary_nodes())
    p[:, inner] += 0.01 * rng.standard_normal((2, int(inner.sum())))
    return MeshTri(p, m.t)


def reference_refine_near(mesh: MeshTri, points: np.ndarray, *, radius: float, size: float) -> MeshTri:
    """The refinement loop before the speed-up (scikit-fem's ``refined`` on every pass)."""
    tree = cKDTree(points)
    for _ in range(40):
        centroids = mesh.p[:, mesh.t].mean(axis=1).T
        dist, _ = tree.query(centroids, k=1, distance_upper_bound=2.0 * radius)
        p, t = mesh.p, mesh.t
        h = np.max([np.linalg.norm(p[:, t[i]] - p[:, t[(i + 1) % 3]], axis=0) for i in range(3)], axis=0)
        marked = (dist <= radius) & (h > size * (1 + 1e-9))
        if not marked.any():
            break
        mesh = mesh.refined(np.flatnonzero(marked))
    return mesh


def assert_same_mesh(a: MeshTri, b: MeshTri) -> None:
    np.testing.assert_array_equal(a.p, b.p)
    np.testing.assert_array_equal(a.t, b.t)


def test_mesh_edges_are_scikit_fems_facets():
    """[TEST_1]"""
    m = graded_mesh()
    edges, t2f = mesh_edges(m.t, m.p.shape[1])
    fresh = MeshTri(m.p, m.t)
    np.testing.assert_array_equal(edges, fresh.facets)
    np.testing.assert_array_equal(t2f, fresh.t2f)
    np.testing.assert_array_equal(edge_cells(t2f), fresh.f2t)
    assert edges.dtype == fresh.facets.dtype
    assert edge_cells(t2f).dtype == fresh.f2t.dtype


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_refined_cells_is_scikit_fems_refinement(seed):
    """[TEST_2] random marks, some neighbouring, on a graded mesh: identical meshes."""
    m = graded_mesh()
    cells = np.sort(np.random.default_rng(seed).choice(m.t.shape[1], size=40, replace=False))
    assert_same_mesh(refined_cells(m, cells), m.refined(cells))


def test_refined_cells_keeps_subdomains_like_scikit_fem():
    """[TEST_2] named subdomains of scikit-fem follow their cells as in ``refined``."""
    m = graded_mesh().with_subdomains({"left": lambda x: x[0] < 0})
    cells = np.arange(0, m.t.shape[1], 7)
    fast, ref = refined_cells(m, cells), m.refined(cells)
    assert_same_mesh(fast, ref)
    np.testing.assert_array_equal(fast.subdomains["left"], ref.subdomains["left"])


def test_refine_mesh_near_is_the_reference_loop_with_its_edges():
    """[TEST_3] several passes (size four halvings below the coarse cells) near two points."""
    m = graded_mesh()
    pts = np.array([[0.3, 0.1], [-0.6, 0.5]])
    fast = refine_mesh_near(m, pts, radius=0.2, size=0.02)
    ref = reference_refine_near(m, pts, radius=0.2, size=0.02)
    assert fast.t.shape[1] > 2 * m.t.shape[1]  # the refinement did happen
    assert_same_mesh(fast, ref)
    for name in ("facets", "t2f", "f2t"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(ref, name))
    np.testing.assert_array_equal(fast.boundary_facets(), ref.boundary_facets())


def test_with_edges_does_not_replace_existing_edges():
    m = graded_mesh()
    facets = m.facets  # built by scikit-fem
    assert with_edges(m).facets is facets


def test_edges_module_doctests():
    import doctest

    import components.edges

    assert doctest.testmod(components.edges, raise_on_error=False).failed == 0


def test_interpolation_with_the_refined_cells_hint_is_the_full_search():
    """The new vertices lie in the refined old cells: searching those gives the same values."""
    m = graded_mesh()
    new = refine_mesh_near(m, np.array([[0.3, 0.1]]), radius=0.2, size=0.02)
    _, parent = transfer_domain(Domain(mesh=m, boundaries={}, regions={}), new)
    refined = split_cells(parent, m.t.shape[1])
    assert 0 < refined.size < m.t.shape[1]
    values = np.sin(3.0 * m.p[0]) * np.cos(2.0 * m.p[1])
    np.testing.assert_array_equal(interpolate_p1(m, values, new.p, cells=refined), interpolate_p1(m, values, new.p))
    # a wrong hint is not trusted: points outside the hinted cells are searched everywhere
    np.testing.assert_array_equal(interpolate_p1(m, values, new.p, cells=np.array([0])),
                                  interpolate_p1(m, values, new.p))


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_trigger_query_over_nearby_coarse_cells_is_the_full_query(seed):
    """[TEST_4] ``_coarse_cell_near`` (the coarse cells of a bounding box only) answers as the
    query of every centroid did, also for a trigger distance that some cell meets exactly."""
    from topology.refine import _coarse_cell_near

    mesh = graded_mesh()
    dom = Domain(mesh=mesh)
    c, h = dom.centroids, dom.h_cells()
    rng = np.random.default_rng(seed)
    size = float(np.median(h))
    for _ in range(40):
        pts = c[rng.choice(c.shape[0], size=int(rng.integers(1, 6)), replace=False)]
        d_all, _ = cKDTree(pts).query(c, k=1)
        coarse = h > size * (1 + 1e-9)
        # triggers below, at and above the distance of the nearest coarse cell
        for trigger in (0.5 * d_all[coarse].min(), d_all[coarse].min(), 0.1, 0.3):
            full, _ = cKDTree(pts).query(c, k=1, distance_upper_bound=2.0 * trigger)
            expected = bool(np.any((full <= trigger) & coarse))
            assert _coarse_cell_near(c, h, pts, size=size, trigger=float(trigger)) is expected

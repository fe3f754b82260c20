r"""Crack-tip mesh refinement and field transfer (seed Algorithm 1, line 6).

Before each nucleation the controller asks :func:`refine_around` to refine the cells within
``radius`` (default 2.5d, d the inclusion diameter) of the cells about to be nucleated (the
active crack tips) and of a straight track of length ``ahead`` (default 10d) ahead of each
tip, in the direction from the damage behind the tip to the tip (:func:`ahead_points`),
until their longest edge is ≤ ``size`` (default δ/4, the resolution at which κ_δ was
calibrated and p_c is mesh-converged), whenever a coarser cell lies within ``trigger``
(default 1.5d) of them. The track is the hysteresis: the tip can advance about ten
inclusions before the next refinement (and rebuild of the simulation), while the band of
fine cells beside the crack stays narrow (2 × 2.5d instead of a disc radius large enough for
the same number of nucleations). Refinement is scikit-fem's conforming red-green-blue ``refined(marked)``,
so the new mesh is *nested*: every new cell lies inside one old cell (its parent) and every
new vertex is an old vertex or lies on an old edge. Transfers are therefore exact:

* cell data (damage, material, per-cell in-situ stress, named regions): copied from the parent;
* nodal pressure: P1 interpolation (exact on nested meshes);
* named boundaries: a new boundary facet belongs to the named boundary of the old facet
  that contains it;
* the mechanics displacement is not transferred: the quasi-static mechanics is re-solved
  on the new mesh at frozen pressure (which is what Algorithm 1 line 7 does anyway).

Only cells near the tips are refined, so the number of cells grows with the crack length,
not with the domain area; the controller records ``(time, cells, damaged length)`` in
``mesh_history``.

A refinement builds new components, hence a **new simulation object**: the controller
stores it in ``controller.simulation``. This needs in-process components
(:class:`components.mechanics.MechanicsSolver`, :class:`components.flow.FlowSolver`).

Fixed meshes (FMUs)
-------------------
An FMU's mesh is fixed at export. There the controller runs with
``refinement.enabled = false`` on a mesh that the scene pre-refines along a band around
the expected crack path (``mesh.zones``); damage can only follow that band at its
resolution, and outside it nucleation happens at the coarse resolution (|ω^β| is then one
coarse cell, larger than πd²/4). This limitation is documented in docs/topology.md.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from types import SimpleNamespace
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree
from skfem import MeshTri

from components.edges import mesh_edges, with_edges
from components.materials import PoroMaterial
from components.mesh import Domain

__all__ = [
    "RefinementLengths",
    "RefinementResult",
    "ahead_points",
    "candidate_points",
    "interpolate_p1",
    "locate_points",
    "rebuild_simulation",
    "refine_around",
    "refine_mesh_near",
    "refined_cells",
    "refinement_lengths",
    "refinement_points",
    "split_cells",
    "tip_clusters",
    "transfer_domain",
]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class RefinementResult:
    """A refined simulation and the parent of every new cell."""

    simulation: Any
    parent: NDArray[np.int64]


def _centroids(mesh: MeshTri) -> Array:
    return mesh.p[:, mesh.t].mean(axis=1).T


def _h(mesh: MeshTri) -> Array:
    """Longest edge per cell: the square root of the largest squared length (sqrt is monotone and
    correctly rounded, so this is bit for bit the largest ``np.linalg.norm`` of the edges)."""
    x, y = mesh.p[0][mesh.t], mesh.p[1][mesh.t]  # (3, cells)
    dx, dy = x - np.roll(x, -1, axis=0), y - np.roll(y, -1, axis=0)
    return np.sqrt(np.max(dx * dx + dy * dy, axis=0))


def refine_mesh_near(mesh: MeshTri, points: Array, *, radius: float, size: float,
                     max_cells: int = 2_000_000, max_passes: int = 40) -> MeshTri:
    """Refine cells with centroid within ``radius`` of any of ``points`` to edge ≤ ``size``.

    Examples
    --------
    >>> m = MeshTri.init_tensor(np.linspace(0, 1, 5), np.linspace(0, 1, 5))
    >>> r = refine_mesh_near(m, np.array([[0.5, 0.5]]), radius=0.2, size=0.1)
    >>> bool(r.t.shape[1] > m.t.shape[1]), bool(_h(r).min() <= 0.1)
    (True, True)
    """
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    if pts.size == 0:
        return mesh
    tree = cKDTree(pts)
    for _ in range(max_passes):
        coarse = np.flatnonzero(_h(mesh) > size * (1 + 1e-9))  # only these can be marked
        centroids = mesh.p[:, mesh.t[:, coarse]].mean(axis=1).T
        dist, _ = tree.query(centroids, k=1, distance_upper_bound=2.0 * radius)  # inf beyond
        marked = coarse[dist <= radius]
        if marked.size == 0 or mesh.t.shape[1] >= max_cells:
            break
        mesh = refined_cells(mesh, marked)
    return with_edges(mesh)


def _fast_refinement_applies(mesh: MeshTri) -> bool:
    """True if ``mesh.refined(cells)`` is scikit-fem's red-green-blue ``MeshTri1._adaptive``."""
    from skfem.mesh.mesh_tri_1 import MeshTri1

    return (type(mesh)._adaptive is MeshTri1._adaptive and mesh.boundaries is None
            and all(hasattr(MeshTri1, f) for f in ("_adaptive_sort_mesh", "_adaptive_find_facets",
                                                    "_adaptive_split_elements")))


def refined_cells(mesh: MeshTri, cells: NDArray[np.int64]) -> MeshTri:
    """``mesh.refined(cells)``: the same red-green-blue refinement and the same mesh, with the
    edges of the intermediate sorted mesh built by :func:`mesh_edges` (the edge construction is
    80 % of scikit-fem's refinement at 1e5 cells). Falls back to ``mesh.refined`` for meshes
    other than scikit-fem's linear triangles or with named boundaries of scikit-fem.

    >>> m = MeshTri().refined(2)
    >>> r = refined_cells(m, np.array([0, 5]))
    >>> q = m.refined(np.array([0, 5]))
    >>> bool(np.array_equal(r.t, q.t) and np.array_equal(r.p, q.p))
    True
    """
    if not _fast_refinement_applies(mesh):
        return mesh.refined(cells)
    t = mesh._adaptive_sort_mesh(mesh.p, mesh.t)  # longest edge (0, 2) in every cell
    edges, t2f = mesh_edges(t, mesh.p.shape[1])
    view = SimpleNamespace(p=mesh.p, t=t, facets=edges, t2f=t2f)  # what the two steps read
    split = mesh._adaptive_find_facets(view, cells)
    doflocs, new_t, subdomains = mesh._adaptive_split_elements(view, split, mesh.subdomains)
    return replace(mesh, doflocs=doflocs, t=new_t, _boundaries=None, _subdomains=subdomains)


def split_cells(parent: NDArray[np.int64], n_old: int) -> NDArray[np.int64]:
    """Old cells that a refinement split (more than one child in ``parent``): every new vertex
    lies in one of them, the hint :func:`interpolate_p1` takes.

    >>> split_cells(np.array([0, 1, 1, 2, 2, 2]), 4).tolist()
    [1, 2]
    """
    return np.flatnonzero(np.bincount(parent, minlength=n_old) > 1)


def tip_clusters(tips: Array, gap: float) -> tuple[int, NDArray[np.int64]]:
    """Clusters of the points ``tips`` (n, 2): points closer than ``gap`` are in one; their number
    and the cluster of every point.

    >>> tip_clusters(np.array([[0.0, 0.0], [0.05, 0.0], [1.0, 0.0]]), 0.1)[1].tolist()
    [0, 0, 1]
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    pairs = cKDTree(tips).query_pairs(gap, output_type="ndarray")
    n = tips.shape[0]
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    n_comp, label = connected_components(graph, directed=False)
    return int(n_comp), label


def ahead_points(tips: Array, behind: Array, *, gap: float, reach: float, length: float,
                 spacing: float, toward: Array | None = None) -> Array:
    """Points on a straight track of ``length`` ahead of each cluster of ``tips`` (n, 2).

    ``tips`` are the centroids of the cells about to be nucleated; points closer than ``gap``
    form one cluster (one crack tip). Its direction of growth points from the mean of the
    damaged centroids ``behind`` within ``reach`` of the cluster's centre to that centre; with
    ``toward`` (the centroids of the candidate cells ω*), from the centre to the mean of those
    within ``reach`` of it (where there are none, from the damage behind). A cluster with no
    direction gets no track. The track is sampled every ``spacing``.

    Examples
    --------
    >>> tips = np.array([[1.0, 0.0]])
    >>> behind = np.array([[0.0, 0.0], [0.5, 0.0]])
    >>> ahead_points(tips, behind, gap=0.1, reach=1.0, length=1.0, spacing=0.5).tolist()
    [[1.5, 0.0], [2.0, 0.0]]
    >>> ahead_points(tips, behind, gap=0.1, reach=1.0, length=1.0, spacing=0.5,
    ...              toward=np.array([[1.0, 0.5]])).tolist()
    [[1.0, 0.5], [1.0, 1.0]]
    """
    tips = np.atleast_2d(np.asarray(tips, dtype=float))
    behind = np.asarray(behind, dtype=float).reshape(-1, 2)
    ahead = np.asarray(toward, dtype=float).reshape(-1, 2) if toward is not None else np.empty((0, 2))
    if tips.shape[0] == 0 or (behind.shape[0] == 0 and ahead.shape[0] == 0) or length <= 0:
        return np.empty((0, 2))
    n_comp, label = tip_clusters(tips, gap)
    trees = [(cKDTree(pts), pts, sign) for pts, sign in ((ahead, 1.0), (behind, -1.0)) if pts.shape[0]]
    s = np.arange(1, int(np.floor(length / spacing + 1e-9)) + 1) * spacing
    out = []
    for i in range(n_comp):
        centre = tips[label == i].mean(axis=0)
        v = _growth_direction(centre, trees, reach)
        if v is not None:
            out.append(centre + np.outer(s, v))
    return np.vstack(out) if out else np.empty((0, 2))


def _growth_direction(centre: Array, trees: list[tuple[Any, Array, float]], reach: float) -> Array | None:
    """Unit vector from ``centre`` to the mean of the first points (in ``trees``: KD-tree, points,
    sign; +1: ahead, −1: behind) with any within ``reach``; None if none gives a direction."""
    for tree, pts, sign in trees:
        near = tree.query_ball_point(centre, reach)
        if not near:
            continue
        v = sign * (pts[near].mean(axis=0) - centre)
        norm = float(np.hypot(v[0], v[1]))
        if norm > 1e-12 * reach:
            return v / norm
    return None


def transfer_domain(old: Domain, mesh: MeshTri) -> tuple[Domain, NDArray[np.int64]]:
    """Named regions and boundaries of ``old`` on the nested refined ``mesh``; the parent map.

    Examples
    --------
    >>> from components.mesh import rectangle
    >>> d = rectangle(1.0, 1.0, 0.5)
    >>> new, parent = transfer_domain(d, d.mesh.refined())
    >>> new.n_cells, sorted(new.boundaries), new.boundaries["left"].size
    (32, ['bottom', 'left', 'right', 'top'], 4)
    """
    parent = _parents(old.mesh, mesh)
    if np.any(parent < 0):
        raise RuntimeError("transfer_domain: a new cell lies outside the old mesh (not nested?)")
    regions = {k: np.flatnonzero(np.isin(parent, v)).astype(np.int64) for k, v in old.regions.items()}
    boundaries: dict[str, NDArray[np.int64]] = {}
    nbf = mesh.boundary_facets()
    mid = mesh.p[:, mesh.facets[:, nbf]].mean(axis=1)  # (2, nb)
    owner = parent[mesh.f2t[0, nbf]]
    cand = old.mesh.t2f[:, owner]  # (3, nb) old facets of the parent cell
    op = old.mesh.p
    for name, facets in old.boundaries.items():
        in_b = np.zeros(old.mesh.facets.shape[1], dtype=bool)
        in_b[facets] = True
        hit = np.zeros(nbf.size, dtype=bool)
        for i in range(3):
            f = cand[i]
            a, b = op[:, old.mesh.facets[0, f]], op[:, old.mesh.facets[1, f]]
            ab = b - a
            am = mid - a
            cross = ab[0] * am[1] - ab[1] * am[0]
            L = np.hypot(ab[0], ab[1])
            t = (ab * am).sum(axis=0) / L**2
            on = (np.abs(cross) <= 1e-9 * L**2) & (t >= -1e-9) & (t <= 1 + 1e-9)
            hit |= in_b[f] & on
        boundaries[name] = nbf[hit].astype(np.int64)
    return Domain(mesh=mesh, boundaries=boundaries, regions=regions), parent


def _keeps_vertices(old: MeshTri, new: MeshTri) -> bool:
    """True if the first vertices of ``new`` are those of ``old`` (scikit-fem's ``refined``)."""
    n = old.p.shape[1]
    return new.p.shape[1] >= n and np.array_equal(new.p[:, :n], old.p)


def _cell_keys(t: NDArray[np.int64], n: int) -> NDArray[np.int64]:
    s = np.sort(t, axis=0).astype(np.int64)
    return (s[0] * n + s[1]) * n + s[2]


def _parents(old: MeshTri, new: MeshTri) -> NDArray[np.int64]:
    """Parent cell in ``old`` of every cell of the nested ``new`` (−1 if none).

    Cells that refinement left untouched (same three old vertices) are matched by their vertex
    triple; only the new cells are located geometrically (:func:`locate_points`).
    """
    parent = -np.ones(new.t.shape[1], dtype=np.int64)
    todo = np.arange(new.t.shape[1])
    n_old = old.p.shape[1]
    n = new.p.shape[1]
    if _keeps_vertices(old, new) and n**3 < np.iinfo(np.int64).max:
        same = np.all(new.t < n_old, axis=0)
        okeys = _cell_keys(old.t, n)
        order = np.argsort(okeys)
        cand = np.flatnonzero(same)
        nkeys = _cell_keys(new.t[:, cand], n)
        pos = np.clip(np.searchsorted(okeys[order], nkeys), 0, order.size - 1)
        hit = okeys[order][pos] == nkeys
        parent[cand[hit]] = order[pos[hit]]
        todo = np.flatnonzero(parent < 0)
    if todo.size:  # a cell kept as it was holds no new cell: search the others only
        kept = np.zeros(old.t.shape[1], dtype=bool)
        kept[parent[parent >= 0]] = True
        parent[todo], _ = locate_points(old, _centroids(new)[todo].T, cells=np.flatnonzero(~kept))
    return parent


def locate_points(mesh: MeshTri, points: Array, *, k: int = 12,
                  cells: NDArray[np.int64] | None = None) -> tuple[NDArray[np.int64], Array]:
    """Cell containing each point (2, n) and its barycentric coordinates (n, 3).

    A KD-tree over the cell centroids gives ``k`` candidate cells per point; the first
    candidate with all barycentric coordinates ≥ −1e-10 wins (``-1`` if none does).
    ``cells``: the cells that can contain the points (a hint that shrinks the tree; points
    found in none of them are searched in all cells).

    Examples
    --------
    >>> m = MeshTri()
    >>> cell, lam = locate_points(m, np.array([[0.25], [0.5]]))
    >>> bool(cell[0] >= 0), bool(np.allclose(lam.sum(axis=1), 1.0))
    (True, True)
    """
    pts = np.asarray(points, dtype=float).T  # (n, 2)
    n = pts.shape[0]
    p, t = mesh.p, mesh.t
    if cells is not None:
        cells = np.asarray(cells, dtype=np.int64)
        if cells.size == 0:
            return locate_points(mesh, points, k=k)
        sub = MeshTri(p, np.ascontiguousarray(t[:, cells]), sort_t=False, validate=False)  # as skfem keeps t
        cell, lam = locate_points(sub, points, k=k)
        found = cell >= 0
        cell[found] = cells[cell[found]]
        miss = np.flatnonzero(~found)
        if miss.size:
            cell[miss], lam[miss] = locate_points(mesh, pts[miss].T, k=k)
        return cell, lam
    k = min(k, t.shape[1])
    _, cand = cKDTree(_centroids(mesh)).query(pts, k=k)
    cand = np.asarray(cand).reshape(n, k)
    x0, x1, x2 = p[:, t[0]].T, p[:, t[1]].T, p[:, t[2]].T  # (nt, 2)
    cell = -np.ones(n, dtype=np.int64)
    lam = np.zeros((n, 3))
    for j in range(k):
        c = cand[:, j]
        todo = cell < 0
        if not todo.any():
            break
        a, b, d = x0[c], x1[c], x2[c]
        v1, v2, w = b - a, d - a, pts - a
        det = v1[:, 0] * v2[:, 1] - v1[:, 1] * v2[:, 0]
        l1 = (w[:, 0] * v2[:, 1] - w[:, 1] * v2[:, 0]) / det
        l2 = (v1[:, 0] * w[:, 1] - v1[:, 1] * w[:, 0]) / det
        l0 = 1.0 - l1 - l2
        ok = todo & (np.minimum(np.minimum(l0, l1), l2) >= -1e-10)
        cell[ok] = c[ok]
        lam[ok] = np.stack([l0, l1, l2], axis=1)[ok]
    miss = np.flatnonzero(cell < 0)
    if miss.size and k < t.shape[1]:  # strongly graded meshes: widen the candidate set
        c2, l2_ = locate_points(mesh, pts[miss].T, k=min(8 * k, t.shape[1]))
        cell[miss], lam[miss] = c2, l2_
    return cell, lam


def interpolate_p1(old_mesh: MeshTri, values: Array, points: Array, *,
                   cells: NDArray[np.int64] | None = None) -> Array:
    """P1 interpolation of nodal ``values`` of ``old_mesh`` at ``points`` (2, n); ``cells``: the
    old cells that can contain the new points (:func:`locate_points`).

    Examples
    --------
    >>> m = MeshTri()
    >>> float(interpolate_p1(m, m.p[0] + 2 * m.p[1], np.array([[0.25], [0.5]]))[0])
    1.25
    """
    pts = np.asarray(points, dtype=float)
    v = np.asarray(values, dtype=float)
    n_old = old_mesh.p.shape[1]
    out = np.empty(pts.shape[1])
    start = 0
    if pts.shape[1] >= n_old and np.array_equal(pts[:, :n_old], old_mesh.p):
        out[:n_old] = v  # the old vertices of a nested refinement keep their values
        start = n_old
    cell, lam = locate_points(old_mesh, pts[:, start:], cells=cells)
    if np.any(cell < 0):
        raise RuntimeError("interpolate_p1: a point lies outside the old mesh")
    out[start:] = (lam * v[old_mesh.t[:, cell].T]).sum(axis=1)
    return out


def _transfer_mech_params(params: Any, parent: NDArray[np.int64], n_old: int) -> Any:
    s = np.asarray(params.insitu_stress, dtype=float)
    if s.ndim == 2 and s.shape[0] == n_old:
        return replace(params, insitu_stress=s[parent])
    return params


def rebuild_simulation(sim: Any, *, domain: Domain, material: PoroMaterial, parent: NDArray[np.int64],
                       cell_inputs: dict[str, Array], pressure: Array, time: float) -> Any:
    """The simulation ``sim`` rebuilt on ``domain`` with ``cell_inputs``, equilibrated at ``pressure``.

    The mechanics is solved at setup with the frozen nodal ``pressure`` (on the new mesh);
    the flow starts from the same pressure, with ``reference_mean_total_stress`` from that
    mechanics solution (the coupler's ``initialize``). Raises NotImplementedError for
    components that are not in-process solvers (FMUs: fixed mesh).
    """
    from components.flow import FlowSolver
    from components.mechanics import MechanicsSolver

    n_old = sim.domain.n_cells
    if hasattr(sim, "rebuilt"):
        params = _transfer_mech_params(sim.mechanics_params, parent, n_old)
        return sim.rebuilt(domain=domain, material=material, mechanics_params=params,
                           cell_inputs=cell_inputs, pressure=pressure, time=time)
    if not (isinstance(sim.mechanics, MechanicsSolver) and isinstance(sim.flow, FlowSolver)):
        raise NotImplementedError("rebuild_simulation needs in-process components (FMU meshes are fixed)")
    from coupler.api import Simulation, make_coupler

    mparams = replace(_transfer_mech_params(sim.mechanics.params, parent, n_old), equilibrate_at_start=True)
    m = MechanicsSolver(domain, material, mparams)
    f = FlowSolver(domain, material, sim.flow.params)
    for k, v in cell_inputs.items():
        for comp in (m, f):
            if k in comp.variables:
                comp.set(k, v)
    f.set("initial_pressure", pressure)
    coupler = make_coupler(m, f, sim.coupler.settings, material)
    coupler.initialize(time)
    return Simulation(domain=domain, material=material, mechanics=m, flow=f, coupler=coupler,
                      schedule=sim.schedule, time=float(time), reports=list(sim.reports))


def _coarse_cell_near(centroids: Array, h: Array, pts: Array, *, size: float, trigger: float) -> bool:
    """True if a cell with longest edge above ``size`` has its centroid within ``trigger`` of ``pts``.

    Only the coarse cells in the bounding box of ``pts`` widened by ``trigger`` (and a relative
    1e-9, against rounding at the edge) are queried: no other centroid can be that close. At each
    nucleation of a late §6.1 step this was a KD-tree query of every centroid (3e5 points).
    """
    lo, hi = pts.min(axis=0) - trigger * (1 + 1e-9), pts.max(axis=0) + trigger * (1 + 1e-9)
    x, y = centroids[:, 0], centroids[:, 1]
    cand = np.flatnonzero((x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1]))
    cand = cand[h[cand] > size * (1 + 1e-9)]
    if cand.size == 0:
        return False
    dist, _ = cKDTree(pts).query(centroids[cand], k=1, distance_upper_bound=2.0 * trigger)  # inf beyond
    return bool(np.any(dist <= trigger))


@dataclass(frozen=True, kw_only=True)
class RefinementLengths:
    """The lengths of :func:`refine_around` with the controller's defaults resolved [m]."""

    size: float
    radius: float
    trigger: float
    ahead: float
    diameter: float
    #: reach of the candidate cells refined around; 0: none
    candidates: float


def refinement_lengths(settings: Any) -> RefinementLengths:
    """Resolved refinement lengths of :class:`topology.controller.TopologySettings` ``settings``."""
    rs, d = settings.refinement, settings.diameter
    return RefinementLengths(size=rs.size if rs.size is not None else settings.delta / 4.0,
                             radius=rs.radius if rs.radius is not None else 2.5 * d,
                             trigger=rs.trigger if rs.trigger is not None else 1.5 * d,
                             ahead=rs.ahead if rs.ahead is not None else 10.0 * d, diameter=d,
                             candidates=rs.candidates or 0.0)


def candidate_points(centroids: Array, candidates: NDArray[np.bool_], pts: Array, reach: float) -> Array:
    """Centroids of the ``candidates`` cells within ``reach`` of any of ``pts`` (n, 2).

    >>> c = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]])
    >>> candidate_points(c, np.array([False, True, True]), np.array([[0.0, 0.0]]), 1.5).tolist()
    [[1.0, 0.0]]
    """
    cand = centroids[candidates]
    if cand.shape[0] == 0 or reach <= 0 or pts.shape[0] == 0:
        return np.empty((0, 2))
    dist, _ = cKDTree(pts).query(cand, k=1, distance_upper_bound=2.0 * reach)  # inf beyond
    return cand[dist <= reach]


def refinement_points(controller: Any, omega: NDArray[np.bool_], td: Array | None = None) -> Array:
    """Points (n, 2) around which :func:`refine_around` refines for the cells ``omega``: their
    centroids, the track ahead of each tip (:func:`ahead_points`, in the settings' ``direction``)
    and, with ``candidates``, the candidate cells ω* = {``td`` < 0} within that reach of ``omega``.
    ``td``: D_T F on the current mesh (computed if needed and not given)."""
    rs = controller.settings.refinement
    L = refinement_lengths(controller.settings)
    centroids = controller.simulation.domain.centroids
    pts = centroids[omega]
    behind = centroids[np.asarray(controller._damage, bool) & ~omega]
    star = None
    if rs.direction == "candidates" or L.candidates > 0:
        star = (controller.topological_derivative() if td is None else np.asarray(td)) < 0
        star &= ~omega
    toward = centroids[star] if rs.direction == "candidates" else None
    track = ahead_points(pts, behind, gap=2.0 * L.diameter, reach=4.0 * L.diameter, length=L.ahead,
                         spacing=0.5 * L.diameter, toward=toward)
    near = candidate_points(centroids, star, pts, L.candidates) if L.candidates > 0 else np.empty((0, 2))
    return np.vstack([pts, track, near])


def refine_around(controller: Any, omega: NDArray[np.bool_], td: Array | None = None) -> RefinementResult | None:
    """Refine around the cells ``omega`` of ``controller.simulation``; None if nothing changed.

    Nothing happens unless a cell coarser than the target size lies within the trigger
    distance of ``omega``; then everything within the radius of :func:`refinement_points`
    is refined. ``td``: D_T F on the current mesh, if known (read for the candidate cells).
    """
    rs = controller.settings.refinement
    L = refinement_lengths(controller.settings)
    sim = controller.simulation
    dom = sim.domain
    if not omega.any() or dom.n_cells >= rs.max_cells:
        return None
    centroids = dom.centroids
    if not _coarse_cell_near(centroids, dom.h_cells(), centroids[omega], size=L.size, trigger=L.trigger):
        return None
    mesh = refine_mesh_near(dom.mesh, refinement_points(controller, omega, td), radius=max(L.radius, L.trigger),
                            size=L.size, max_cells=rs.max_cells)
    if mesh.t.shape[1] == dom.n_cells:
        return None
    new_dom, parent = transfer_domain(dom, mesh)
    material = sim.material.subset(parent)
    damage = controller._damage[parent]
    inputs = controller.cell_inputs(damage=damage, sim=_MaterialView(material, new_dom, parent))
    p_src = sim.flow.get("pressure") if getattr(sim, "flow", None) is not None else sim.mechanics.get("pressure")
    pressure = interpolate_p1(dom.mesh, p_src, mesh.p, cells=split_cells(parent, dom.n_cells))
    new_sim = rebuild_simulation(sim, domain=new_dom, material=material, parent=parent, cell_inputs=inputs,
                                 pressure=pressure, time=sim.time)
    return RefinementResult(simulation=new_sim, parent=parent)


@dataclass(frozen=True)
class _MaterialView:
    """What ``cell_inputs`` reads of a simulation being rebuilt: no components yet."""

    material: PoroMaterial
    domain: Any
    #: the old cell of each new one
    parent: NDArray[np.intp]

"""Triangular meshes with named boundaries and regions, and local refinement zones.

A :class:`Domain` wraps a scikit-fem ``MeshTri`` and keeps boundaries (sets of facets) and
regions (sets of cells) by name, so boundary conditions and materials refer to names, not
indices. Refinement uses scikit-fem's conforming red-green-blue ``refined(marked)``; the
named boundaries of a rectangle are recomputed geometrically after every refinement.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from skfem import MeshTri

from .fem import cell_areas

__all__ = ["Domain", "RefinementZone", "rectangle"]

Predicate = Callable[[NDArray[np.float64]], NDArray[np.bool_]]


@dataclass(frozen=True, kw_only=True)
class RefinementZone:
    """Cells whose centroid satisfies ``contains`` are refined until their size ≤ ``size``.

    ``size`` is the longest edge [m].
    """

    contains: Predicate
    size: float


@dataclass
class Domain:
    """A mesh plus named boundaries (facet indices) and regions (cell indices)."""

    mesh: MeshTri
    boundaries: dict[str, NDArray[np.int64]] = field(default_factory=dict)
    regions: dict[str, NDArray[np.int64]] = field(default_factory=dict)

    @property
    def n_nodes(self) -> int:
        return int(self.mesh.p.shape[1])

    @property
    def n_cells(self) -> int:
        return int(self.mesh.t.shape[1])

    def _cached(self, key: str, compute: Callable[[], NDArray[np.float64]]) -> NDArray[np.float64]:
        """``compute()`` once per mesh object (read many times per nucleation); read-only."""
        cache = self.__dict__.setdefault("_geometry", {})
        hit = cache.get(key)
        if hit is None or hit[0] is not self.mesh:
            value = compute()
            value.setflags(write=False)
            hit = (self.mesh, value)
            cache[key] = hit
        return hit[1]

    @property
    def areas(self) -> NDArray[np.float64]:
        """Cell areas [m^2] (read-only; copy before modifying)."""
        return self._cached("areas", lambda: cell_areas(self.mesh))

    @property
    def centroids(self) -> NDArray[np.float64]:
        """(n_cells, 2) cell centroids [m] (read-only; copy before modifying)."""
        return self._cached("centroids", lambda: np.ascontiguousarray(self.mesh.p[:, self.mesh.t].mean(axis=1).T))

    def boundary_nodes(self, name: str) -> NDArray[np.int64]:
        """Vertices on the named boundary."""
        return np.unique(self.mesh.facets[:, self._boundary(name)])

    def region_nodes(self, name: str) -> NDArray[np.int64]:
        """Vertices of the cells of a named region."""
        return np.unique(self.mesh.t[:, self._region(name)])

    def nodes(self, name: str) -> NDArray[np.int64]:
        """Vertices of a boundary or a region, by name."""
        if name in self.boundaries:
            return self.boundary_nodes(name)
        return self.region_nodes(name)

    def _boundary(self, name: str) -> NDArray[np.int64]:
        if name not in self.boundaries:
            raise KeyError(f"unknown boundary '{name}'; known: {sorted(self.boundaries)}")
        return self.boundaries[name]

    def _region(self, name: str) -> NDArray[np.int64]:
        if name not in self.regions:
            raise KeyError(
                f"unknown boundary or region '{name}'; boundaries: {sorted(self.boundaries)}, "
                f"regions: {sorted(self.regions)}"
            )
        return self.regions[name]

    def h_cells(self) -> NDArray[np.float64]:
        """Longest edge of every cell [m] (read-only; copy before modifying)."""
        return self._cached("h", self._longest_edges)

    def _longest_edges(self) -> NDArray[np.float64]:
        p, t = self.mesh.p, self.mesh.t
        e = [np.linalg.norm(p[:, t[i]] - p[:, t[(i + 1) % 3]], axis=0) for i in range(3)]
        return np.max(e, axis=0)

    def with_regions(self, regions: Mapping[str, Predicate]) -> Domain:
        """Add regions: cells whose centroid satisfies the predicate (x has shape (2, n))."""
        c = self.centroids.T
        new = dict(self.regions)
        for name, pred in regions.items():
            new[name] = np.flatnonzero(pred(c)).astype(np.int64)
        return Domain(mesh=self.mesh, boundaries=dict(self.boundaries), regions=new)


def _refine(mesh: MeshTri, zones: Sequence[RefinementZone], max_passes: int = 30) -> MeshTri:
    for _ in range(max_passes):
        d = Domain(mesh=mesh)
        c = d.centroids.T
        h = d.h_cells()
        marked = np.zeros(mesh.t.shape[1], dtype=bool)
        for z in zones:
            marked |= z.contains(c) & (h > z.size * (1 + 1e-9))
        if not marked.any():
            return mesh
        mesh = mesh.refined(np.flatnonzero(marked))
    return mesh


def rectangle(
    width: float,
    height: float,
    size: float,
    *,
    origin: tuple[float, float] = (0.0, 0.0),
    zones: Sequence[RefinementZone] = (),
    nx: int | None = None,
    ny: int | None = None,
) -> Domain:
    """Structured triangulation of ``[x0, x0+width] × [y0, y0+height]`` with target ``size``.

    Boundaries ``left``, ``right``, ``bottom`` and ``top`` are named. Local zones are refined
    conformingly afterwards.

    Examples
    --------
    >>> d = rectangle(1.0, 2.0, 0.5)
    >>> d.n_cells, sorted(d.boundaries)
    (16, ['bottom', 'left', 'right', 'top'])
    """
    if not (width > 0 and height > 0 and size > 0):
        raise ValueError(f"rectangle: width, height and size must be > 0, got {width, height, size}")
    x0, y0 = origin
    nx = nx or max(1, round(width / size))
    ny = ny or max(1, round(height / size))
    mesh = MeshTri.init_tensor(np.linspace(x0, x0 + width, nx + 1), np.linspace(y0, y0 + height, ny + 1))
    if zones:
        mesh = _refine(mesh, zones)
    return with_rectangle_boundaries(Domain(mesh=mesh), (x0, y0, x0 + width, y0 + height))


def with_rectangle_boundaries(
    domain: Domain, box: tuple[float, float, float, float], extra: Mapping[str, Predicate] | None = None
) -> Domain:
    """(Re)compute the four named sides of a rectangle (and extra facet predicates)."""
    x0, y0, x1, y1 = box
    tol = 1e-9 * max(x1 - x0, y1 - y0)
    m = domain.mesh
    bf = m.boundary_facets()
    mid = m.p[:, m.facets[:, bf]].mean(axis=1)
    preds: dict[str, Predicate] = {
        "left": lambda x: np.abs(x[0] - x0) < tol,
        "right": lambda x: np.abs(x[0] - x1) < tol,
        "bottom": lambda x: np.abs(x[1] - y0) < tol,
        "top": lambda x: np.abs(x[1] - y1) < tol,
    }
    if extra:
        preds.update(extra)
    b = {k: bf[f(mid)].astype(np.int64) for k, f in preds.items()}
    regions = dict(domain.regions)
    return Domain(mesh=m, boundaries=b, regions=regions)

r"""Contact-like damaged cells: a crack sheds σ0 only while it is open (seed §6.2).

With a compressive in-situ stress σ0 (tension positive) neither uniform rule of the
mechanics describes a fluid-filled crack in compressed rock:

* ζ = 1 (the soft band keeps σ0): the band's total stress is σ0 − α^f p, so the fluid loads
  the faces by the whole p on a stress state that is already balanced; the fault opens at the
  *unstressed* LEFM pressure whatever the compression (§6.2: 0.5 MPa instead of 4.64 MPa);
* ζ = ρ (the soft band sheds σ0): the rock pushes the band shut with σ_n even at p = 0, and
  the topological derivative, quadratic and hence symmetric in K_I, nucleates all round it.

A closed crack transmits the normal compression (and, with friction, shear) through its
faces. This module therefore makes a damaged cell an **active-set contact**:

* **closed**: the cell is mechanically rock again, ρ = 1, ζ = 1 and α = α_m (it carries σ0
  and the stress the rock around puts on it; the fluid in a closed, zero-volume crack pushes
  nothing apart), with the damaged permeability k_f (a closed fault still conducts). The
  contact stress across it is the Terzaghi effective normal stress of a fluid-filled crack,
  s_c = σ_t,nn + p = n·(Ce + σ0)·n + (1 − α_m)p, where σ_t = Ce + σ0 − α_m p is the cell's
  total stress and n the band normal;
* **open**: the faces have separated, ρ = ρ0, ζ = ρ0 (the band sheds σ0 with its stiffness)
  and α = α^f; the faces carry the fluid pressure only.
* closed → open when s_c ≥ 0 (the fluid pressure exceeds the total normal stress on the
  band); open → closed when the band's normal strain n·e·n < 0 (the faces would
  interpenetrate).

The open set changes the mechanics, so it is iterated with the mechanics **at frozen
pressure** (seed §4: the pressure does not react to the topology sub-steps) until no cell
switches; ``max_iterations`` bounds it and :class:`ContactDidNotSettle` is raised if the set
still changes. The two criteria are not complementary at the stiffness jump (a dry cell just
ahead of an open tip is pulled open while stiff and pushed shut while soft), so a cell that has
switched twice within one update is left **closed** — the contact keeps carrying compression,
the conservative state — until the next update (the next coupling step or nucleation); each
cell then switches at most three times.

Because the stress across the band includes the poroelastic stress of the pressurised matrix
around it, the opening pressure is −σ_t,nn, not −σ0,nn: a confined pressurised region is more
compressed than σ0, by up to α(1−2ν)/(1−ν)·p (oedometric). An open fault is loaded by the net
pressure p + σ_t,nn, so LEFM gives p_c ≈ −σ_t,nn + p_c(σ0 = 0).

What the topological derivative sees (physics.md §1.3/§1.3b): D_T is evaluated in intact
cells only. Its quadratic form does not know whether the inclusion could open, so a unilateral
gate is applied: an inclusion whose crack would stay closed releases no energy and is excluded
(D_T F = +∞). The crack that would form in an intact cell is normal to the largest principal
effective stress, so it is closed where λ_max(Ce + σ0) + (1 − α_m)p < 0 (the same s_c with the
cell's own α_m and pressure). Every inclusion the gate admits is therefore an *open* crack, and
an open damaged cell is, in the mechanics, ρ0 with ζ = ρ0 and α^f: it sheds σ0. D_T is taken
for that inclusion (``inclusion_sheds_insitu``, default True: ζ = ρ0 in D_T, eigenstress jump
ΔS = (ρ0 − 1)σ0 + (α_m − α^f)p I). Seed eq. (39) keeps σ0 in the inclusion (ζ = 1, ΔS =
(α_m − α^f)p I): under the gate that is the energy of a *closed* crack admitted as an open one;
it sees the poroelastic expansion of the pressurised matrix (its tensile Ce) as stored energy
that σ0 in fact holds shut, and in the §6.2 scenes nucleates in the step in which the fault
opens, at about zero net pressure (docs/paper-reproduction.md). With ζ = ρ0 the σ0 that the
new crack sheds enters ΔS and offsets that expansion; the uniform part −ΔS_m²/(2μ(1+aγ)) that
would damage a block under |σ0| ≳ √(2μκ_δ) everywhere is excluded by the gate, where σ0
dominates the new crack is closed. Damaged cells, closed or open, act on D_T only through the
strain they leave in the rock: none beyond the poroelastic field for a closed fault, the
net-pressure tip field for an open one.

The band normal is the eigenvector of the smallest eigenvalue of the area-weighted covariance
of the damaged centroids within ``radius`` of the cell (default 1.5 δ).

**The gap law** (``law = "gap"``, scene key ``topology.contact_law``) replaces the two states
above, whose criteria are not complementary, by one convex problem: a damaged cell is rock with
α^f = 1 and a smeared crack of fixed normal n whose opening w = r·[s]₊/(λ + 2μ), r = 1 − ρ0,
releases the normal effective stress s = n·(Ce + σ0)·n (:mod:`components.mechanics.release`).
The same s decides open (s > 0) and closed, the open set is found by a primal–dual active-set
iteration with no held cells, and a toggle is a rank-1 change of the stiffness. A cell's normal
is set when it is first damaged (its band normal then) and kept (``controller.crack_normals``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

__all__ = [
    "CONTACT_LAWS",
    "ContactDidNotSettle",
    "ContactRule",
    "band_normals",
    "effective_stress",
    "max_principal",
    "normal_component",
]

Array = NDArray[np.float64]

#: the open/closed laws of :class:`ContactRule` (scene key ``topology.contact_law``)
CONTACT_LAWS = ("binary", "gap")


class ContactDidNotSettle(RuntimeError):
    """The open set of the damaged cells still changed after ``max_iterations`` re-solves."""


def _insitu(controller: Any) -> Array:
    """The controller's in-situ stress per cell (xx, yy, xy, zz), zero without one."""
    s0 = controller._insitu
    return s0 if s0 is not None else np.zeros((controller.simulation.domain.n_cells, 4))


def band_normals(centroids: ArrayLike, areas: ArrayLike, damage: NDArray[np.bool_], radius: float, *,
                 previous: tuple[NDArray[np.bool_], Array] | None = None,
                 only: NDArray[np.bool_] | None = None) -> Array:
    """Unit normal of the damaged band at every damaged cell (zero rows for intact cells).

    The normal of a damaged cell is the least-spread direction of the area-weighted damaged
    centroids within ``radius`` of it (itself included). ``previous`` = (damage, normals) of an
    earlier call on the same mesh: only the cells whose neighbourhood changed (damaged cells
    within ``radius`` of a cell that changed) are recomputed. ``only``: the normals of these
    damaged cells alone (zero rows elsewhere). Each neighbourhood is summed in ascending cell
    order in every case, so the result is bit for bit that of a full pass.

    Examples
    --------
    >>> x = np.linspace(0.0, 1.0, 21)
    >>> c = np.stack([x, 0.5 * x], axis=1)          # a band along (2, 1)/√5
    >>> n = band_normals(c, np.ones(21), np.ones(21, bool), radius=0.2)
    >>> bool(np.allclose(np.abs(n[10]), np.array([1.0, 2.0]) / np.sqrt(5.0)))
    True
    """
    c = np.asarray(centroids, dtype=float)
    w = np.asarray(areas, dtype=float)
    damage = np.asarray(damage, dtype=bool)
    idx = np.flatnonzero(damage)
    if idx.size == 0:
        return np.zeros((c.shape[0], 2))
    pts = c[idx]
    tree = cKDTree(pts)
    if only is not None:
        out = np.zeros((c.shape[0], 2))
        rows = np.flatnonzero(np.asarray(only, bool)[idx])
        if rows.size == 0:
            return out
        i, j = _pairs_within(cKDTree(pts[rows]), tree, radius)
    elif previous is None:
        out = np.zeros((c.shape[0], 2))
        rows, i, j = _all_neighbourhoods(tree, idx.size, radius)
    else:
        out = np.array(previous[1], dtype=float, copy=True)
        out[~damage] = 0.0
        changed = np.flatnonzero(np.asarray(previous[0], bool) != damage)
        rows = np.unique(_pairs_within(cKDTree(c[changed]), tree, radius)[1])  # damaged cells near a change
        if rows.size == 0:
            return out
        i, j = _pairs_within(cKDTree(pts[rows]), tree, radius)
    # each neighbourhood in ascending cell order, so the sums are the same either way (a sort
    # of the unique keys i·m + j, several times cheaper than a lexsort of the pairs)
    m = idx.size
    key = np.sort(i.astype(np.int64) * m + j)
    i, j = np.divmod(key, m)
    out[idx[rows]] = _covariance_normals(pts, w[idx], rows, i, j)
    return out


def _all_neighbourhoods(tree: cKDTree, m: int, radius: float) -> tuple[NDArray[np.intp], ...]:
    """(rows, i, j) for every point: the directed pairs within ``radius``, each point with itself."""
    pairs = tree.query_pairs(r=radius, output_type="ndarray")
    own = np.arange(m)
    return own, np.concatenate([pairs[:, 0], pairs[:, 1], own]), np.concatenate([pairs[:, 1], pairs[:, 0], own])


def _pairs_within(a: cKDTree, b: cKDTree, radius: float) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """(i, j): every point i of ``a`` with every point j of ``b`` within ``radius`` of it."""
    d = a.sparse_distance_matrix(b, radius, output_type="ndarray")
    return d["i"].astype(np.intp), d["j"].astype(np.intp)


def _covariance_normals(pts: Array, wts: Array, rows: NDArray[np.intp], i: NDArray[np.intp],
                        j: NDArray[np.intp]) -> Array:
    """Least-spread unit direction of each neighbourhood: entry k adds point ``j[k]`` to row
    ``i[k]``, the neighbourhood of point ``rows[i[k]]``.

    The weighted covariance about the neighbourhood's mean is formed from the offsets
    q_j − q_row, which keeps it free of cancellation far from the origin.
    """
    m = rows.size
    d = pts[j] - pts[rows[i]]
    wj = wts[j]

    def total(v: Array) -> Array:
        return np.bincount(i, weights=v, minlength=m)

    s0 = total(wj)
    s1 = np.stack([total(wj * d[:, 0]), total(wj * d[:, 1])], axis=1) / s0[:, None]
    cov = np.empty((m, 2, 2))
    cov[:, 0, 0] = total(wj * d[:, 0] ** 2) - s0 * s1[:, 0] ** 2
    cov[:, 1, 1] = total(wj * d[:, 1] ** 2) - s0 * s1[:, 1] ** 2
    cov[:, 0, 1] = cov[:, 1, 0] = total(wj * d[:, 0] * d[:, 1]) - s0 * s1[:, 0] * s1[:, 1]
    return np.linalg.eigh(cov)[1][:, :, 0]


def effective_stress(strain: ArrayLike, *, lam: ArrayLike, mu: ArrayLike, insitu_stress: ArrayLike) -> Array:
    """In-plane Ce + σ0 per cell, (σxx, σyy, σxy) [Pa], from the tensor strain (exx, eyy, exy).

    >>> effective_stress([[1e-3, 0.0, 0.0]], lam=1e9, mu=1e9, insitu_stress=[[-1e6, 0.0, 0.0, 0.0]])
    array([[2000000., 1000000.,       0.]])
    """
    e = np.asarray(strain, dtype=float)
    lam, mu = np.asarray(lam, dtype=float), np.asarray(mu, dtype=float)
    s0 = np.broadcast_to(np.asarray(insitu_stress, dtype=float), (e.shape[0], 4))
    tr = e[:, 0] + e[:, 1]
    return np.stack([lam * tr + 2 * mu * e[:, 0] + s0[:, 0], lam * tr + 2 * mu * e[:, 1] + s0[:, 1],
                     2 * mu * e[:, 2] + s0[:, 2]], axis=1)


def normal_component(tensor: ArrayLike, normals: ArrayLike) -> Array:
    """n·T·n per cell for a symmetric in-plane tensor (Txx, Tyy, Txy) and unit normals (n, 2).

    >>> float(normal_component([[-3.0, -1.0, 0.0]], [[0.0, 1.0]])[0])
    -1.0
    """
    t, n = np.asarray(tensor, dtype=float), np.asarray(normals, dtype=float)
    return t[:, 0] * n[:, 0] ** 2 + t[:, 1] * n[:, 1] ** 2 + 2.0 * t[:, 2] * n[:, 0] * n[:, 1]


def max_principal(tensor: ArrayLike) -> Array:
    """Largest eigenvalue of a symmetric in-plane tensor (Txx, Tyy, Txy) per cell.

    >>> float(max_principal([[1.0, 1.0, 1.0]])[0])
    2.0
    """
    t = np.asarray(tensor, dtype=float)
    return 0.5 * (t[:, 0] + t[:, 1]) + np.hypot(0.5 * (t[:, 0] - t[:, 1]), t[:, 2])


@dataclass(frozen=True, kw_only=True)
class ContactRule:
    """The active-set rule above, for a :class:`topology.TopologyController`.

    The open set is the mechanics' own inputs (damaged cells with stiffness_factor < 1 and
    prestress_factor < 1), so it rolls back with the component state and needs no state of
    its own.
    """

    #: neighbourhood of the band normal [m]; None: 1.5 δ (a few cells across the band at the
    #: calibration's δ/4 resolution, less than a fault length)
    radius: float | None = None
    #: bound on the frozen-pressure re-solves per update [-]; an opening (or closing) front runs
    #: along the band by about one cell layer per re-solve, and a 1 m fault at δ/4 = 1.6 cm has
    #: 64 layers, so the bound is a few times that (each cell switches at most three times)
    max_iterations: int = 200
    #: D_T for an inclusion that sheds σ0 (ζ = ρ0), as the open cells it would become; False:
    #: seed eq. (39), the inclusion keeps σ0 (ζ = 1)
    inclusion_sheds_insitu: bool = True
    #: switch per re-solve only the cells whose drive (:meth:`violations`) is at least this
    #: fraction of the largest one [-]; 0: every cell the criteria ask to switch at once
    relative_violation: float = 0.0
    #: ``"binary"``: an open cell is ρ0·C and sheds σ0 (the table of the module docstring);
    #: ``"gap"``: a damaged cell is rock with α^f whose normal opens, w = [s]₊/(λ+2μ) with
    #: s = n·(Ce + σ0)·n (:mod:`components.mechanics.release`), one quantity deciding both ways
    law: str = "binary"
    #: caches, not parameters: the last band normals ``"last"`` (domain, damage, normals, radius)
    #: and crack angles ``"angle"`` (normals, damage, angle)
    _normals: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.radius is not None and not (np.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"topology.contact.radius = {self.radius!r}: must be finite and > 0")
        if self.max_iterations < 1:
            raise ValueError(f"topology.contact.max_iterations = {self.max_iterations!r}: must be >= 1")
        if self.law not in CONTACT_LAWS:
            raise ValueError(f"topology.contact_law = {self.law!r}: must be one of "
                             f"{', '.join(map(repr, CONTACT_LAWS))}")
        if self.law == "gap" and self.relative_violation != 0.0:
            raise ValueError("topology.contact.relative_violation: only for contact_law = 'binary'")
        if not 0.0 <= self.relative_violation < 1.0:
            raise ValueError(f"topology.contact.relative_violation = {self.relative_violation!r}: "
                             "must be in [0, 1)")

    # -- what the controller writes --------------------------------------------------------
    def open_set(self, damage: NDArray[np.bool_], sim: Any) -> NDArray[np.bool_]:
        """Damaged cells that are open now: the rule's own signature, ρ < 1 and ζ < 1 (binary; a
        fault set by the scene builder, ρ0 with ζ = 1, counts as closed) or a crack release > 0
        (gap); no mechanics, e.g. during a rebuild: none."""
        mech = getattr(sim, "mechanics", None)
        if mech is None:
            return np.zeros_like(np.asarray(damage, bool))
        if self.law == "gap":
            return np.asarray(damage, bool) & (mech.get("crack_release") > 0.0)
        return np.asarray(damage, bool) & (mech.get("stiffness_factor") < 1.0) & (mech.get("prestress_factor") < 1.0)

    def inputs(self, open_cells: NDArray[np.bool_], *, rho0: float, alpha_f: float, alpha_m: ArrayLike,
               damage: NDArray[np.bool_] | None = None, normals: Array | None = None) -> dict[str, Array]:
        """The mechanics' cell inputs of an open set.

        Binary: ρ, ζ and α are ρ0, ρ0, α^f for open cells and the rock's 1, 1, α_m otherwise.
        Gap: ρ = ζ = 1 everywhere, α^f in every damaged cell (open or closed: the fluid fills the
        fractured rock), crack release 1 − ρ0 in the open cells along the band ``normals``.
        """
        if self.law == "gap":
            if damage is None or normals is None:
                raise ValueError("ContactRule.inputs: the gap law needs the damage and the band normals")
            if alpha_f != 1.0:
                raise ValueError(f"topology.alpha_f = {alpha_f!r}: must be 1 with contact_law = 'gap'")
            dmg = np.asarray(damage, bool)
            one = np.ones(dmg.size)
            angle = self._crack_angle(dmg, normals)
            return {"stiffness_factor": one, "prestress_factor": one.copy(),
                    "biot_alpha": np.where(dmg, alpha_f, alpha_m),
                    "crack_release": np.where(open_cells & dmg, 1.0 - rho0, 0.0),
                    "crack_angle": angle}
        v = np.where(open_cells, rho0, 1.0)
        return {"stiffness_factor": v, "prestress_factor": v.copy(),
                "biot_alpha": np.where(open_cells, alpha_f, alpha_m)}

    def _crack_angle(self, damage: NDArray[np.bool_], normals: Array) -> Array:
        """The crack angle of the damaged cells (0 elsewhere), as a fresh array. The normals are
        fixed once a cell is damaged and replaced, never changed in place, when cells are added
        (:meth:`crack_normals`), so the arctan2 (about 40 ns per cell, 2–3 % of a §6.2 capped
        step when taken at every contact re-solve) is taken once per normals and damage."""
        hit = self._normals.get("angle")
        if hit is None or hit[0] is not normals or not np.array_equal(hit[1], damage):
            angle = np.zeros(damage.size)
            angle[damage] = np.arctan2(normals[damage, 1], normals[damage, 0])
            self._normals["angle"] = hit = (normals, damage.copy(), angle)
        return hit[2].copy()

    def cell_inputs(self, controller: Any, open_cells: NDArray[np.bool_], sim: Any | None = None,
                    damage: NDArray[np.bool_] | None = None) -> dict[str, Array]:
        """:meth:`inputs` for the controller's settings, damage and band normals."""
        s = controller.settings
        sim = sim or controller.simulation
        dmg = controller._damage if damage is None else damage
        parent = getattr(sim, "parent", None)
        if self.law == "gap" and parent is not None and getattr(controller.simulation, "mechanics", None) is not None:
            # a rebuild keeps the open set of the parent cells: its factorisation then holds the
            # settled state and the update after it switches only what the new mesh changes
            open_cells = np.asarray(dmg, bool) & (controller.simulation.mechanics.get("crack_release")[parent] > 0.0)
        normals = self.crack_normals(controller, sim=sim, damage=dmg) if self.law == "gap" else None
        return self.inputs(open_cells, rho0=s.rho0, alpha_f=s.alpha_f, alpha_m=sim.material.alpha,
                           damage=dmg, normals=normals)

    # -- the switching criteria ------------------------------------------------------------
    def _state(self, controller: Any) -> tuple[Any, Array, Array, Array]:
        sim = controller.simulation
        mech = sim.mechanics
        return sim, mech.get("strain"), controller._cell_pressure(mech.get("pressure")), _insitu(controller)

    def wanted_open(self, controller: Any) -> NDArray[np.bool_]:
        """The open set the current (frozen-pressure) state asks for."""
        now, opening, closing = self.violations(controller)
        return (now | (opening >= 0.0)) & ~(closing > 0.0)

    def violations(self, controller: Any) -> tuple[NDArray[np.bool_], Array, Array]:
        """(open now, opening drive, closing drive) per cell [Pa].

        The opening drive is s_c for the closed damaged cells and −∞ elsewhere: a cell opens
        where it is ≥ 0. The closing drive is −(λ + 2μ) n·e·n for the open cells (the normal
        stress the interpenetration would carry in rock) and −∞ elsewhere: a cell closes where
        it is > 0.
        """
        sim, e, p, s0 = self._state(controller)
        dmg = controller._damage
        now = self.open_set(dmg, sim)
        mat = sim.material
        n = self.normals(controller)
        s_c = normal_component(effective_stress(e, lam=mat.lam, mu=mat.mu, insitu_stress=s0), n) \
            + (1.0 - mat.alpha) * p
        opening = np.where(dmg & ~now, s_c, -np.inf)
        closing = np.where(now, -(mat.lam + 2.0 * mat.mu) * normal_component(e, n), -np.inf)
        return now, opening, closing

    def _radius(self, controller: Any) -> float:
        """The band normals' neighbourhood [m]: ``radius``, else 1.5 δ."""
        return self.radius if self.radius is not None else 1.5 * controller.settings.delta

    def normals(self, controller: Any) -> Array:
        """:func:`band_normals` of the controller's damage, computed once per damage mask and
        mesh (the contact iterations of one update re-read them with the damage unchanged), and
        after a nucleation on the same mesh only around the new cells (the binary law's)."""
        dom, dmg = controller.simulation.domain, controller._damage
        radius = self._radius(controller)
        cached = self._normals.get("last")
        previous = None
        if cached is not None and cached[0] is dom and cached[3] == radius:
            if np.array_equal(cached[1], dmg):
                return cached[2]
            previous = cached[1:3]  # the same mesh: recompute only around the cells that changed
        n = band_normals(dom.centroids, controller._areas(), dmg, radius, previous=previous)
        self._normals["last"] = (dom, dmg.copy(), n, radius)
        return n

    def stays_closed(self, controller: Any, strain: Array, p_cell: Array) -> NDArray[np.bool_]:
        """Intact cells where a new crack would be closed: λ_max(Ce + σ0) + (1 − α_m)p < 0."""
        sim = controller.simulation
        mat = sim.material
        sig = effective_stress(strain, lam=mat.lam, mu=mat.mu, insitu_stress=_insitu(controller))
        return max_principal(sig) + (1.0 - mat.alpha) * p_cell < 0.0

    # -- the iteration ---------------------------------------------------------------------
    def _next_open_set(self, controller: Any, free: NDArray[np.bool_]) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        """(open now, open set of the next re-solve): cells not ``free`` are closed; of the
        others those the criteria ask to switch, or with ``relative_violation`` only the most
        violated of them."""
        now, opening, closing = self.violations(controller)
        drive = np.where(now, closing, opening)
        switch = np.where(now, closing > 0.0, opening >= 0.0) & free
        if self.relative_violation > 0.0 and switch.any():
            switch &= drive >= self.relative_violation * drive[switch].max()
        return now, np.where(switch, ~now, now) & free

    def gap_drive(self, controller: Any) -> Array:
        """s = n·(Ce + σ0)·n + (1 − α)p per cell [Pa] (the gap law's one quantity; α = α^f = 1 in
        the damaged cells, so s is the effective normal stress on the band before the release):
        a damaged cell is open where s > 0."""
        sim, e, p, s0 = self._state(controller)
        mat = sim.material
        alpha = sim.mechanics.get("biot_alpha")
        dmg = controller._damage
        n = self.crack_normals(controller)
        s = np.full(dmg.size, -np.inf)
        sig = effective_stress(e[dmg], lam=mat.lam[dmg], mu=mat.mu[dmg], insitu_stress=s0[dmg])
        s[dmg] = normal_component(sig, n[dmg]) + (1.0 - alpha[dmg]) * p[dmg]
        return s

    def crack_normals(self, controller: Any, *, sim: Any | None = None,
                      damage: NDArray[np.bool_] | None = None) -> Array:
        """The gap law's crack normal per cell: fixed when the cell is first damaged, the band
        normal (:func:`band_normals`) of the damage at that moment; NaN in intact cells.

        A fixed smeared crack: a cell's normal does not turn as damage accumulates around it, so
        a nucleation changes the mechanics only in the cells it damages and those that switch.
        The normals live in the controller (``controller.crack_normals``, in its state and carried
        through refinements); ``sim`` may be the view of a simulation being rebuilt (its ``parent``
        maps the new cells to the old).
        """
        dom = (sim or controller.simulation).domain
        dmg = controller._damage if damage is None else np.asarray(damage, bool)
        stored = getattr(controller, "crack_normals", None)  # None: a controller pickled before them
        parent = getattr(sim, "parent", None)
        if stored is not None and parent is not None:
            stored = stored[parent]
        if stored is None or stored.shape != (dom.n_cells, 2):
            stored = np.full((dom.n_cells, 2), np.nan)
        need = dmg & np.isnan(stored[:, 0])
        if need.any():
            stored = stored.copy()
            radius = self._radius(controller)
            stored[need] = band_normals(dom.centroids, dom.areas, dmg, radius, only=need)[need]
            if parent is None and dom is controller.simulation.domain:
                controller.crack_normals = stored
        return stored

    def update(self, controller: Any) -> int:
        """Switch cells and re-solve at frozen pressure until the open set is stable.

        Returns the number of re-solves (0: nothing switched). Raises
        :class:`ContactDidNotSettle` after ``max_iterations`` re-solves that still switch cells.
        """
        if self.law == "gap":
            return self._update_gap(controller)
        rho0 = controller.settings.rho0
        switches = np.zeros(controller.simulation.domain.n_cells, dtype=np.int64)
        counts: list[int] = []
        for it in range(self.max_iterations + 1):
            sim = controller.simulation
            now, want = self._next_open_set(controller, switches < 2)
            switches += want != now
            counts.append(int(np.count_nonzero(want != now)))
            if np.array_equal(want, now):
                if it:
                    controller._update_flow_reference()
                return it
            if it == self.max_iterations:
                break
            sim.set_cell_inputs(**self.inputs(want, rho0=rho0, alpha_f=controller.settings.alpha_f,
                                              alpha_m=sim.material.alpha))
            controller._resolve_mechanics()
        n_switch = int(np.count_nonzero(want != now))
        raise ContactDidNotSettle(f"topology.contact: {n_switch} damaged cells still switch between open "
                                  f"and closed after {self.max_iterations} frozen-pressure re-solves "
                                  f"(t = {controller.simulation.time!r} s; cells switched per re-solve: "
                                  f"{counts})")

    def _update_gap(self, controller: Any) -> int:
        """Primal–dual active set for the gap law: open = {damaged, s(u) > 0}, re-solve, repeat.

        The cell energy min_{w ≥ 0} is convex in the strain, so the open set is the solution of a
        convex piecewise-quadratic problem and the iteration (a semi-smooth Newton method) ends
        when the set repeats; no cell is held. The inputs are also rewritten when the open set
        is unchanged but other inputs differ (a new damaged cell's α^f and crack normal).
        """
        counts: list[int] = []
        seen: set[bytes] = set()
        dmg = controller._damage
        for it in range(self.max_iterations + 1):
            sim = controller.simulation
            now = self.open_set(dmg, sim)
            want = dmg & (self.gap_drive(controller) > 0.0)
            inputs = self.cell_inputs(controller, want)
            n_switch = int(np.count_nonzero(want != now))
            counts.append(n_switch)
            mech = sim.mechanics
            same = n_switch == 0 and all(np.array_equal(mech.get(k), v) for k, v in inputs.items())
            if same:
                if it:
                    controller._update_flow_reference()
                return it
            key = np.packbits(want).tobytes()
            if it == self.max_iterations or (n_switch and key in seen):
                break
            seen.add(key)
            sim.set_cell_inputs(**inputs)
            controller._resolve_mechanics()
        what = "returned to an earlier open set" if it < self.max_iterations else \
            f"still switch after {self.max_iterations} frozen-pressure re-solves"
        raise ContactDidNotSettle(f"topology.contact (gap): {n_switch} damaged cells {what} "
                                  f"(t = {controller.simulation.time!r} s; cells switched per re-solve: "
                                  f"{counts})")

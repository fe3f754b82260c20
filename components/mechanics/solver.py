r"""Quasi-static plane-strain poroelastic mechanics (P1 or P2 vector triangles).

Weak form (seed eq. 27), with damage factor ρ(x), Biot α(x) and in-situ stress σ0:

.. math::

    \int_\Omega \rho\,\mathbb C\nabla^s u : \nabla^s\eta
      = \int_\Omega \alpha p\,\operatorname{div}\eta - \int_\Omega \zeta\sigma_0:\nabla^s\eta
        + \int_{\Gamma_N} t\cdot\eta .

Outputs per cell are cell means. The **mean total stress** in plane strain includes σ_zz:
with ε_zz = 0, σ_zz = ρλ ε_v + ζσ0_zz − αp, so

.. math::

    \bar\sigma_t = \tfrac13(\sigma_{xx}+\sigma_{yy}+\sigma_{zz})
      = \zeta\bar\sigma_0 + \rho K_b\,\varepsilon_v - \alpha \bar p,
    \qquad K_b = \lambda + \tfrac23\mu ,

exactly seed eq. (19); p̄ is the cell mean of the nodal pressure.

In a cell with a normal release (inputs ``crack_release``, ``crack_angle``; a smeared crack,
:mod:`components.mechanics.release`) the output keeps this form, ζσ̄0 + ρK_b ε_v − αp̄ with the
total ε_v, which includes the opening: it is the fixed-stress exchange quantity, for which the
flow's source −(α/K_b)∂σ̄_t/∂t is −α ∂ε_v/∂t, the fluid content of the monolithic Biot block.
The mean of the released stress itself is lower by r K_b n·(ρCe + ζσ0)·n/(λ + 2μ).

An optional *undrained-split* term ``∫ L_m (div u − ε_v^k) div η`` (input
``undrained_stabilisation`` = α²M per cell) lets the coupler run the undrained split.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from types import SimpleNamespace

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from skfem import Basis, ElementTriP1, ElementTriP2, ElementVector, FacetBasis
from skfem.assembly import Dofs

from .. import p1_assembly
from ..fem import (
    CellwiseMatrix,
    Factorization,
    FixedPattern,
    cell_average_operator,
    congruent_cellwise,
    matvec_add,
    refactor,
)
from ..interface import Causality, ComponentBase, ComponentState, InputError, Location, Variable, all_finite
from ..materials import PoroMaterial
from ..mesh import Domain
from ..timing import PhaseTimer
from . import forms
from .params import Fixed, MechanicsParams, RigidPlate, Roller, Traction
from .release import NormalRelease

__all__ = ["MechanicsSolver", "MechanicsSystem"]

I, O, P = Causality.INPUT, Causality.OUTPUT, Causality.PARAMETER
N, C, G = Location.NODE, Location.CELL, Location.GLOBAL


@dataclass(frozen=True)
class MechanicsSystem:
    """The assembled linear system, for the monolithic reference solve.

    Full displacement ``u = T ũ + u_D``; the reduced equations are
    ``Tᵀ K T ũ − Tᵀ B p = Tᵀ (f − K u_D)``.
    """

    K: sp.csr_matrix
    B: sp.csr_matrix
    T: sp.csr_matrix
    f: NDArray[np.float64]
    u_D: NDArray[np.float64]


def _check_unit_interval(component: str, name: str, values: object) -> None:
    """Raise :class:`InputError` naming the first finite value outside [0, 1]."""
    arr = np.asarray(values, dtype=float).reshape(-1)
    bad = np.flatnonzero(np.isfinite(arr) & ((arr < 0.0) | (arr > 1.0)))
    if bad.size:
        i = int(bad[0])
        raise InputError(f"{component}.{name}: value {float(arr[i])!r} at index {i} is outside "
                         "the allowed range [0, 1]")


def _axis_normal(domain: Domain, name: str) -> tuple[int, float]:
    """Axis (0 for x, 1 for y) and outward sign of an axis-aligned named boundary."""
    m = domain.mesh
    f = domain._boundary(name)
    if f.size == 0:
        raise ValueError(f"boundary '{name}' has no facets")
    e = m.p[:, m.facets[1, f]] - m.p[:, m.facets[0, f]]
    tang = e / np.linalg.norm(e, axis=0)
    if np.all(np.abs(tang[1]) < 1e-8):
        axis = 1
    elif np.all(np.abs(tang[0]) < 1e-8):
        axis = 0
    else:
        raise ValueError(f"boundary '{name}' is not axis-aligned: roller/plate need an axis normal")
    mid = m.p[axis, m.facets[:, f]].mean()
    centre = m.p[axis].mean()
    return axis, (1.0 if mid > centre else -1.0)


def _vertex_operators(basis: Basis, n_nodes: int) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """(D_v, P_v): div u and a P1 nodal field at the three vertices of every cell.

    Row 3j + a is vertex ``mesh.t[a, j]`` of cell j (skfem maps the reference vertices (0, 0),
    (1, 0), (0, 1) to ``t[0]``, ``t[1]``, ``t[2]``); div u there is the cell's own (one-sided) value.
    """
    mesh = basis.mesh
    nt = mesh.t.shape[1]
    vb = Basis(mesh, basis.elem, quadrature=(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]), np.full(3, 1 / 6)))
    rows = np.arange(3 * nt)
    vals, cols = [], []
    for i in range(vb.Nbfun):
        g = vb.basis[i][0].grad  # (2, 2, cells, vertices)
        vals.append((g[0, 0] + g[1, 1]).reshape(-1))
        cols.append(np.repeat(vb.element_dofs[i], 3))
    D = sp.csr_matrix((np.concatenate(vals), (np.tile(rows, vb.Nbfun), np.concatenate(cols))),
                      shape=(3 * nt, basis.N))
    P = sp.csr_matrix((np.ones(3 * nt), (rows, mesh.t.T.reshape(-1))), shape=(3 * nt, n_nodes))
    return D, P


class MechanicsSolver(ComponentBase):
    """Mechanics component behind the :class:`components.interface.Component` interface.

    Examples
    --------
    >>> from components.mesh import rectangle
    >>> from components.materials import PoroMaterial
    >>> from components.mechanics.params import Fixed, Traction, MechanicsParams
    >>> d = rectangle(1.0, 1.0, 0.5)
    >>> mat = PoroMaterial.uniform(d.n_cells, E=1e9, nu=0.25, alpha=1.0, biot_modulus=1e10,
    ...                            permeability=1e-15, viscosity=1e-3)
    >>> bcs = (Fixed(boundary="bottom"), Traction(boundary="top", traction=(0.0, -1e6)))
    >>> m = MechanicsSolver(d, mat, MechanicsParams(boundary_conditions=bcs))
    >>> m.setup(0.0); m.do_step(0.0, 1.0)
    >>> bool(m.get("displacement")[:, 1].min() < 0)
    True
    """

    name = "mechanics"
    #: quasi-static: a step depends only on the inputs, so the coupler need not roll it back
    memoryless = True
    _matrix_inputs = frozenset({"stiffness_factor", "undrained_stabilisation", "crack_release", "crack_angle"})
    _tracked_inputs = frozenset({"biot_alpha", "volumetric_strain_iterate", "prestress_factor"})
    _fresh_outputs = frozenset({"mean_total_stress", "volumetric_strain", "strain", "displacement",
                                "mean_total_stress_vertices", "crack_opening"})

    def __init__(self, domain: Domain, material: PoroMaterial, params: MechanicsParams) -> None:
        if material.n_cells != domain.n_cells:
            raise ValueError(f"material has {material.n_cells} cells, mesh has {domain.n_cells}")
        self.domain, self.material, self.params = domain, material, params
        self._plates = [bc for bc in params.boundary_conditions if isinstance(bc, RigidPlate)]
        super().__init__(domain.n_nodes, domain.n_cells)
        self.timer = PhaseTimer()
        with self.timer("assembly"):
            self._assemble_operators()

    def _assemble_operators(self) -> None:
        domain, material, params = self.domain, self.material, self.params
        mesh = domain.mesh
        self._elem = ElementVector(ElementTriP1() if params.element == "P1" else ElementTriP2())
        # the dof numbering scikit-fem's Basis would take (Basis(mesh, elem).dofs), without its
        # quadrature data: vector P1 needs no basis (closed forms), it is built when asked for
        self._dof_map = Dofs(mesh, self._elem)
        self.ndof = self._dof_map.N
        self._areas = domain.areas
        p1 = self._closed_form_p1()
        if not p1:  # quadrature of the forms; every operator at once
            ops = forms.skfem_cellwise_operators(self.basis, self.p_basis)
            self._op_lam, self._op_mu, self._op_B = ops.lam, ops.mu, ops.biot
            strain = ops.strain
        else:  # closed form; the full λ, μ and Biot operators only when asked for (_full_operators)
            strain = p1_assembly.strain_operators(mesh)
        self._Dxx, self._Dyy, self._Dxy = strain
        self._Dvol = (self._Dxx + self._Dyy).tocsr()
        self._Pbar = cell_average_operator(mesh)
        s0 = np.asarray(params.insitu_stress, dtype=float)
        self._s0 = np.broadcast_to(s0, (domain.n_cells, 4)).copy()
        self._build_constraints()
        # the reduced stiffness TᵀKT as one cell-wise operator of ρ on a pattern fixed by the
        # mesh: a damage or contact change is one mat-vec, and refactorisations keep the analysis
        nc, n_red = domain.n_cells, self._T.shape[1]
        lam, mu = material.lam * np.ones(nc), material.mu * np.ones(nc)
        n_p = domain.n_nodes
        self._op_Kred = p1_assembly.reduced_elasticity_operator(mesh, lam, mu, self._reduce, n_red) if p1 else None
        if self._op_Kred is None:
            self._op_Kred = congruent_cellwise([(self._op_lam, lam), (self._op_mu, mu)], self._reduce, n_red)
        self._op_TtB = p1_assembly.reduced_biot_operator(mesh, self._reduce, n_red) if p1 else None
        if self._op_TtB is None:
            self._op_TtB = congruent_cellwise([(self._op_B, np.ones(nc))], self._reduce, n_red,
                                              col_reduce=np.arange(n_p), n_red_cols=n_p)
        self._f_traction = self._traction_vector()
        # σ̄ per exchange form: (div u operator, p operator) on the full dofs, and (D T, D u_D) for ũ
        self._stress_forms = {"cell": (self._Dvol, self._Pbar)}
        if params.element == "P2":
            self._stress_forms["vertices"] = _vertex_operators(self.basis, domain.n_nodes)
        self._stress_cache: dict[tuple[str, bool], tuple] = {}
        self._stress_red = {k: ((D @ self._T).tocsr(), D @ self._u_D) for k, (D, _) in self._stress_forms.items()}
        self._set_u(np.zeros(self.ndof))
        self._factor: Factorization | None = None
        self.n_factorizations = 0
        self._inputs.update(
            pressure=np.zeros(self.n_nodes),
            stiffness_factor=np.ones(self.n_cells),
            biot_alpha=material.alpha.copy(),
            undrained_stabilisation=np.zeros(self.n_cells),
            volumetric_strain_iterate=np.zeros(self.n_cells),
            prestress_factor=np.ones(self.n_cells),
            crack_release=np.zeros(self.n_cells),
            crack_angle=np.zeros(self.n_cells),
        )

    def _closed_form_p1(self) -> bool:
        """True for vector P1 with scikit-fem's standard dof numbering (the closed forms apply)."""
        if self.params.element != "P1":
            return False
        view = SimpleNamespace(elem=self._elem, mesh=self.domain.mesh, element_dofs=self._dof_map.element_dofs)
        return p1_assembly.p1_components(view) == 2

    @cached_property
    def basis(self) -> Basis:
        """scikit-fem's basis of the displacement (built on first use for P1)."""
        order = 0 if self.params.element == "P1" else 2
        return Basis(self.domain.mesh, self._elem, intorder=max(order, 1), dofs=self._dof_map)

    @cached_property
    def p_basis(self) -> Basis:
        """scikit-fem's P1 pressure basis on the displacement's quadrature (built on first use for P1)."""
        return Basis(self.domain.mesh, ElementTriP1(), quadrature=self.basis.quadrature)

    @cached_property
    def _full_operators(self) -> tuple[CellwiseMatrix, CellwiseMatrix, CellwiseMatrix]:
        """(λ, μ, Biot) cell-wise operators on the full dofs (closed-form P1, built when first used:
        the full stiffness and the monolithic coupler need them, the mechanics solves do not)."""
        lam, mu = p1_assembly.elasticity_operators(self.domain.mesh)
        return lam, mu, p1_assembly.biot_operator(self.domain.mesh)

    @cached_property
    def _op_lam(self) -> CellwiseMatrix:
        return self._full_operators[0]

    @cached_property
    def _op_mu(self) -> CellwiseMatrix:
        return self._full_operators[1]

    @cached_property
    def _op_B(self) -> CellwiseMatrix:
        return self._full_operators[2]

    @cached_property
    def _Kpattern(self) -> FixedPattern:
        """The reduced stiffness pattern, for embedding the undrained-split term (built on first use)."""
        return FixedPattern(self._op_Kred.pattern)

    # -- declarations ---------------------------------------------------------------
    def _declare(self) -> list[Variable]:
        v = [
            Variable(name="pressure", causality=I, location=N, unit="Pa",
                     description="pore pressure acting through the Biot term"),
            Variable(name="stiffness_factor", causality=I, location=C, unit="1",
                     description="damage factor ρ: 1 intact, ρ0 damaged", lower=0.0,
                     strict_lower=True),
            Variable(name="biot_alpha", causality=I, location=C, unit="1",
                     description="Biot–Willis coefficient α", lower=0.0),
            Variable(name="undrained_stabilisation", causality=I, location=C, unit="Pa",
                     description="α²M per cell for the undrained split (0: off)", lower=0.0),
            Variable(name="volumetric_strain_iterate", causality=I, location=C, unit="1",
                     description="previous-iterate ε_v for the undrained split"),
            Variable(name="displacement", causality=O, location=N, unit="m", ncomp=2,
                     description="displacement at mesh vertices"),
            Variable(name="mean_total_stress", causality=O, location=C, unit="Pa",
                     description="σ̄_t = tr(σ_t)/3 with σ_zz (plane strain), cell mean"),
            Variable(name="volumetric_strain", causality=O, location=C, unit="1",
                     description="div u, cell mean"),
            Variable(name="strain", causality=O, location=C, unit="1", ncomp=3,
                     description="(ε_xx, ε_yy, ε_xy), cell mean, tensor shear"),
        ]
        v += [Variable(name=f"plate_displacement_{pl.boundary}", causality=O, location=G, unit="m",
                       description=f"normal displacement of the rigid plate on '{pl.boundary}'")
              for pl in self._plates]
        # declared last so that the FMI names and value references of the others stay as they were
        v.append(Variable(name="prestress_factor", causality=I, location=C, unit="1",
                          description="ζ_in in [0, 1]: scales the in-situ prestress of a cell "
                                      "(times ρ when prestress_follows_damage is true)", lower=0.0))
        if self.params.element == "P2":  # div u is linear in a P2 cell: the exact exchange
            v.append(Variable(name="mean_total_stress_vertices", causality=O, location=C, unit="Pa", ncomp=3,
                              description="σ̄_t at the three vertices of each cell, in the cell's vertex "
                                          "order (linear in the cell: with P2 the exact fixed-stress input)"))
        v += [  # the normal release of a smeared crack (components/mechanics/release.py)
            Variable(name="crack_release", causality=I, location=C, unit="1", lower=0.0,
                     description="r in [0, 1): fraction of the normal effective stress an open crack "
                                 "in the cell releases (0: none; P1 only)"),
            Variable(name="crack_angle", causality=I, location=C, unit="rad",
                     description="angle of the crack normal n = (cos θ, sin θ) of a released cell"),
            Variable(name="crack_opening", causality=O, location=C, unit="1",
                     description="opening strain w of a released cell (0 elsewhere); aperture ≈ w × cell width"),
        ]
        return v

    # -- data exchange -------------------------------------------------------------------
    def set(self, name: str, values: object) -> None:
        """Set an input (see :meth:`ComponentBase.set`); ``prestress_factor`` must lie in [0, 1]."""
        if name == "prestress_factor":
            _check_unit_interval(self.name, name, values)
        if name == "crack_release":
            arr = np.asarray(values, dtype=float).reshape(-1)
            bad = np.flatnonzero(np.isfinite(arr) & ((arr < 0.0) | (arr >= 1.0)))
            if bad.size:
                i = int(bad[0])
                raise InputError(f"{self.name}.crack_release: value {float(arr[i])!r} at index {i} is "
                                 "outside the allowed range [0, 1)")
            if self.params.element != "P1" and np.any(arr > 0.0):
                raise InputError(f"{self.name}.crack_release: needs element 'P1' (the release acts on "
                                 f"the cell-constant strain), got {self.params.element!r}")
        super().set(name, values)

    # -- constraints and loads -----------------------------------------------------
    def _dofs(self, boundary: str, comp: int) -> NDArray[np.int64]:
        # what Basis.get_dofs(facets) returns, from the dof numbering alone
        return self._dof_map.get_facet_dofs(self.domain._boundary(boundary)).all(f"u^{comp + 1}")

    def _build_constraints(self) -> None:
        u_D = np.zeros(self.ndof)
        fixed = np.zeros(self.ndof, dtype=bool)
        for bc in self.params.boundary_conditions:
            if isinstance(bc, Fixed):
                for c in bc.components:
                    k = 0 if c == "x" else 1
                    d = self._dofs(bc.boundary, k)
                    fixed[d] = True
                    u_D[d] = bc.value[k]
            elif isinstance(bc, Roller):
                axis, _ = _axis_normal(self.domain, bc.boundary)
                fixed[self._dofs(bc.boundary, axis)] = True
        plate_of = -np.ones(self.ndof, dtype=np.int64)
        self._plate_load = []
        self._plate_dofs = []
        for i, pl in enumerate(self._plates):
            axis, sign = _axis_normal(self.domain, pl.boundary)
            d = self._dofs(pl.boundary, axis)
            d = d[~fixed[d]]
            plate_of[d] = i
            self._plate_load.append(-pl.force * sign)
            self._plate_dofs.append(d)
        free = np.flatnonzero(~fixed & (plate_of < 0))
        n_red = free.size + len(self._plates)
        rows = np.concatenate([free, *self._plate_dofs])
        cols = np.concatenate(
            [np.arange(free.size)] + [np.full(d.size, free.size + i) for i, d in enumerate(self._plate_dofs)]
        )
        self._T = sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(self.ndof, n_red))
        self._reduce = np.full(self.ndof, -1, dtype=np.int64)  # reduced dof of each full dof (T's column)
        self._reduce[rows] = cols
        self._Tt = self._T.T.tocsr()
        self._u_D = u_D
        self._n_free = free.size
        if n_red == 0:
            raise ValueError("mechanics: every displacement dof is constrained")
        # one full dof per reduced dof (-1: a plate without dofs); u = T ũ + u_D holds ũ there exactly
        has = np.diff(self._Tt.indptr) > 0
        self._rep = np.full(n_red, -1, dtype=np.int64)
        self._rep[has] = self._Tt.indices[self._Tt.indptr[:-1][has]]

    def _traction_vector(self) -> NDArray[np.float64]:
        f = np.zeros(self.ndof)
        for bc in self.params.boundary_conditions:
            if isinstance(bc, Traction):
                fb = FacetBasis(self.domain.mesh, self._elem, facets=self.domain._boundary(bc.boundary))
                t = np.asarray(bc.traction, dtype=float)
                tt = np.broadcast_to(t[:, None, None], (2, fb.nelems, fb.X.shape[-1]))
                f += forms.traction_load.assemble(fb, t=tt)
        return f

    # -- assembly --------------------------------------------------------------------
    def _stiffness(self) -> sp.csr_matrix:
        rho = self._inputs["stiffness_factor"]
        K = self._op_lam.matrix(rho * self.material.lam) + self._op_mu.matrix(rho * self.material.mu)
        Lm = self._inputs["undrained_stabilisation"]
        if np.any(Lm > 0):
            K = K + self._Dvol.T @ sp.diags(Lm * self._areas) @ self._Dvol
        rel = self._release
        if not rel.empty:
            K = K - rel.stiffness(rho, self._areas)
        return K.tocsr()

    def _full_stiffness(self) -> sp.csr_matrix:
        """K at the current inputs, assembled once per factorisation and only if needed."""
        if getattr(self, "_K", None) is None:
            self._K = self._stiffness()
        return self._K

    def _reduced_stiffness(self) -> sp.csc_matrix:
        """TᵀKT on the fixed pattern (symmetric, so the CSR arrays are also its CSC arrays)."""
        rho = self._inputs["stiffness_factor"]
        Kr = self._base_reduced_stiffness()
        Lm = self._inputs["undrained_stabilisation"]
        rel = self._release
        if np.any(Lm > 0) or not (rel.empty or self._op_Kred.pattern.has_sorted_indices):
            if np.any(Lm > 0):
                Kr = Kr + self._Tt @ (self._Dvol.T @ sp.diags(Lm * self._areas) @ self._Dvol) @ self._T
            if not rel.empty:
                Kr = Kr - rel.stiffness(rho, self._areas, self._T)
            return self._Kpattern.embed(Kr)
        if not rel.empty:  # on the released cells' entries only: no pass over the whole matrix
            R = rel.stiffness(rho, self._areas, self._T).tocoo()
            np.subtract.at(Kr.data, self._Kslots(R.row, R.col), R.data)
        return sp.csc_matrix((Kr.data, Kr.indices, Kr.indptr), shape=Kr.shape)

    #: at most this fraction of the cells changed: the reduced stiffness is updated on their entries
    #: only (:meth:`_changed_stiffness`); above it, assembled afresh
    INCREMENTAL_CELLS = 0.05

    def _stiffness_inputs(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        return (self._inputs["stiffness_factor"], self._inputs["crack_release"], self._inputs["crack_angle"])

    def _changed_stiffness(self) -> sp.coo_matrix | None:
        """Update the kept reduced stiffness in place on the entries of the cells whose ρ, release
        or crack angle changed since it was built, and return the change (new − old, non-zero
        entries in the order of the data vector); None where it must be assembled afresh.

        Bit for bit the matrix :meth:`_reduced_stiffness` assembles: an entry's base value is its
        row of the cell-wise operator times ρ (the same sum as the whole mat-vec), and its release
        part is the release stiffness of the open cells sharing a reduced dof with a changed cell,
        which holds every cell that contributes to it, summed in the same order. A nucleation or a
        contact toggle then costs O(changed cells), not a pass over the matrix (the assembly and
        the data-vector diff were 24 ms of each §6.2 re-solve at 1e5 cells, docs/paper-reproduction.md)."""
        K, built = getattr(self, "_Kred", None), getattr(self, "_Kred_inputs", None)
        P = self._op_Kred.pattern
        if K is None or built is None or np.any(self._inputs["undrained_stabilisation"] > 0) \
                or not P.has_sorted_indices or K.shape != P.shape:
            return None
        rho, rel, ang = self._stiffness_inputs()
        rho0, rel0, ang0 = built
        opened = (rel > 0) | (rel0 > 0)
        cells = np.flatnonzero((rho != rho0) | (rel != rel0) | ((ang != ang0) & opened))
        if cells.size > self.INCREMENTAL_CELLS * self.n_cells:
            return None
        edofs = self._dof_map.element_dofs
        d = self._reduce[edofs[:, cells]]
        i, j = np.repeat(d, d.shape[0], axis=0), np.tile(d, (d.shape[0], 1))
        keep = (i >= 0) & (j >= 0)
        pos = np.unique(self._Kslots(i[keep], j[keep]))
        vals = self._op_Kred.weights[pos] @ rho
        open_cells = np.flatnonzero(rel > 0)
        if open_cells.size and cells.size:
            # open cells sharing a reduced dof with a changed cell (a rigid plate's dof is shared
            # by every cell along it); unknowns eliminated (−1) share nothing
            touched = np.zeros(self._T.shape[1] + 1, dtype=bool)
            touched[d.ravel()] = True
            touched[-1] = False
            near = open_cells[touched[self._reduce[edofs[:, open_cells]]].any(axis=0)]
            if near.size:
                sub = np.zeros_like(rel)
                sub[near] = rel[near]
                near_release = NormalRelease.of(sub, ang, lam=self.material.lam, mu=self.material.mu,
                                                strain=(self._Dxx, self._Dyy, self._Dxy))
                R = near_release.stiffness(rho, self._areas, self._T).tocoo()
                slots = self._Kslots(R.row, R.col)
                k = np.minimum(np.searchsorted(pos, slots), max(pos.size - 1, 0))
                hit = pos[k] == slots if pos.size else np.zeros(slots.size, dtype=bool)
                np.subtract.at(vals, k[hit], R.data[hit])
        dd = vals - K.data[pos]
        nz = np.flatnonzero(dd)
        at = pos[nz]
        cols = np.searchsorted(K.indptr, at, side="right") - 1
        delta = sp.coo_matrix((dd[nz], (K.indices[at], cols)), shape=K.shape)
        K.data[pos] = vals
        return delta

    def _base_reduced_stiffness(self) -> sp.csr_matrix:
        """TᵀKT of ρ alone as a fresh matrix (copies of a kept one while ρ does not change: the gap
        contact iterations change the release only)."""
        key = self._versions("stiffness_factor")
        cached = getattr(self, "_Kbase", None)
        if cached is None or cached[0] != key:
            self._Kbase = cached = (key, self._op_Kred.matrix(self._inputs["stiffness_factor"]))
        K = cached[1]
        out = sp.csr_matrix((K.data.copy(), K.indices.copy(), K.indptr.copy()), shape=K.shape)
        out.has_sorted_indices = K.has_sorted_indices
        return out

    def _Kslots(self, rows: NDArray[np.int64], cols: NDArray[np.int64]) -> NDArray[np.int64]:
        """Positions of entries (rows, cols) in the data of the reduced stiffness' fixed pattern
        (its CSR arrays: row-major keys, sorted within each row)."""
        keys = getattr(self, "_Kkeys", None)
        P = self._op_Kred.pattern
        if keys is None:  # the caller checked that the pattern's indices are sorted
            r = np.repeat(np.arange(P.shape[0], dtype=np.int64), np.diff(P.indptr))
            self._Kkeys = keys = r * P.shape[1] + P.indices
        k = np.asarray(rows, dtype=np.int64) * P.shape[1] + np.asarray(cols, dtype=np.int64)
        pos = np.searchsorted(keys, k)
        if np.any(pos >= keys.size) or np.any(keys[np.minimum(pos, keys.size - 1)] != k):
            raise ValueError("mechanics: a released cell's entries lie outside the stiffness pattern")
        return pos

    @property
    def _release(self) -> NormalRelease:
        """The released cells of the current ``crack_release`` and ``crack_angle`` (cached)."""
        key = self._versions("crack_release", "crack_angle")
        cached = getattr(self, "_release_cache", None)
        if cached is None or cached[0] != key:
            rel = NormalRelease.of(self._inputs["crack_release"], self._inputs["crack_angle"],
                                   lam=self.material.lam, mu=self.material.mu,
                                   strain=(self._Dxx, self._Dyy, self._Dxy))
            self._release_cache = cached = (key, rel)
        return cached[1]

    def _coupling(self) -> sp.csr_matrix:
        return self._op_B.matrix(self._inputs["biot_alpha"])

    def _raw_prestress(self, cells: NDArray[np.intp] | None = None) -> NDArray[np.float64]:
        """ζσ0 per cell (of ``cells`` only, if given), ζ = ζ_in·ρ^[follows] (see :class:`MechanicsParams`)."""
        at = slice(None) if cells is None else cells
        zeta = self._inputs["prestress_factor"][at]
        if self.params.prestress_follows_damage is True:
            zeta = zeta * self._inputs["stiffness_factor"][at]
        return self._s0[at] * zeta[:, None]

    def _prestress(self) -> NDArray[np.float64]:
        """The prestress of the weak form: ζσ0, less the normal part released cells shed."""
        s = self._raw_prestress()
        rel = self._release
        return s if rel.empty else rel.released_prestress(s)

    def _external_load(self) -> NDArray[np.float64]:
        """f = ∫ t·η − ∫ ζσ0:∇ˢη (+ undrained-split memory term)."""
        s = self._prestress() * self._areas[:, None]
        f = self._f_traction - (self._Dxx.T @ s[:, 0] + self._Dyy.T @ s[:, 1] + 2 * self._Dxy.T @ s[:, 2])
        Lm = self._inputs["undrained_stabilisation"]
        if np.any(Lm > 0):
            f = f + self._Dvol.T @ (Lm * self._areas * self._inputs["volumetric_strain_iterate"])
        return f

    def _plate_rhs(self) -> NDArray[np.float64]:
        r = np.zeros(self._T.shape[1])
        for i, load in enumerate(self._plate_load):
            r[self._n_free + i] = load
        return r

    def system(self) -> MechanicsSystem:
        """Assembled operators at the current inputs (for the monolithic reference)."""
        return MechanicsSystem(K=self._stiffness(), B=self._coupling(), T=self._T,
                               f=self._external_load(), u_D=self._u_D)

    def external_load(self) -> NDArray[np.float64]:
        """Full load vector f (tractions, in-situ stress, undrained term) at the current inputs."""
        return self._external_load()

    @property
    def plate_rhs(self) -> NDArray[np.float64]:
        """Reduced right-hand side of the plate resultants."""
        return self._plate_rhs()

    # -- solving ---------------------------------------------------------------------
    def _ensure_factor(self) -> None:
        if self._factor is None or self._dirty:
            with self.timer("assembly"):
                delta = self._changed_stiffness() if self._factor is not None else None
                if delta is None:
                    self._Kred = self._reduced_stiffness()
                self._Kred_inputs = tuple(a.copy() for a in self._stiffness_inputs())
                self._K = None  # the full stiffness, assembled when asked for (:meth:`_full_stiffness`)
            with self.timer("factorization"):
                # a low-rank update if it can (``delta``: the change of a matrix updated in place)
                try:
                    self._factor = refactor(self._factor, self._Kred, spd=True, delta=delta)
                except BaseException:
                    # the kept matrix was changed in place and may no longer match the factor or
                    # the recorded inputs: forget both, so that the next solve starts afresh
                    self.discard_factorizations()
                    raise
            self.n_factorizations += 1
            self._dirty = False

    def discard_factorizations(self) -> None:
        """Forget the factor and the kept stiffness: the next solve assembles and factorises afresh
        (an updated factor solves to rounding only; see :meth:`coupler.api.Simulation.discard_factorizations`)."""
        self._factor = None
        self._Kred = self._Kred_inputs = None
        self._rhs_key = self._rhs_prestress = None  # the load vector too (it is updated by differences)

    _PRESTRESS_INPUTS = ("stiffness_factor", "prestress_factor", "crack_release", "crack_angle")

    def _rhs_parts(self) -> None:
        """Reduced load vector and Biot operator, rebuilt only when their inputs change; a change of
        the prestress in few cells (a nucleation, contact toggles) updates the load vector by the
        difference of those cells' terms (:meth:`_updated_load`)."""
        key = (self.n_factorizations, *self._versions(
            "biot_alpha", "stiffness_factor", "undrained_stabilisation", "volumetric_strain_iterate",
            "prestress_factor", "crack_release", "crack_angle"))
        if key != getattr(self, "_rhs_key", None):
            alpha_key = self._versions("biot_alpha")
            if alpha_key != getattr(self, "_TtB_key", None):  # TᵀB of α: on the changed cells' entries
                alpha, kept = self._inputs["biot_alpha"], getattr(self, "_TtB_alpha", None)
                self._TtB = (self._op_TtB.matrix(alpha) if kept is None else
                             self._op_TtB.rematrix(self._TtB, kept, alpha, max_fraction=self.INCREMENTAL_CELLS))
                self._TtB_key, self._TtB_alpha = alpha_key, alpha.copy()
            if not self._updated_load():
                f = self._external_load()
                if np.any(self._u_D != 0.0):
                    f = f - self._full_stiffness() @ self._u_D
                self._rhs0 = self._Tt @ f + self._plate_rhs()
                simple = not (np.any(self._u_D != 0.0) or np.any(self._inputs["undrained_stabilisation"] > 0))
                kept = tuple(self._inputs[k].copy() for k in self._PRESTRESS_INPUTS)
                self._rhs_prestress = (self._prestress(), kept) if simple else None
            self._rhs_key = key

    def _updated_load(self) -> bool:
        """Update the reduced load vector by −Tᵀ Σ_c |T_c| Δs_c : ∇ˢη over the cells c whose prestress
        inputs changed; False where it must be assembled afresh (no kept load, the undrained term,
        a prescribed displacement, or more than :attr:`INCREMENTAL_CELLS` of the cells changed).

        Equal to the fresh load to rounding, not bit for bit (the sums run in another order):
        :meth:`discard_factorizations` drops it with the factor at a checkpoint."""
        kept = getattr(self, "_rhs_prestress", None)
        if kept is None or np.any(self._inputs["undrained_stabilisation"] > 0) or np.any(self._u_D != 0.0):
            return False
        s_old, inputs_old = kept
        changed = np.zeros(self.n_cells, dtype=bool)
        for k, old in zip(self._PRESTRESS_INPUTS, inputs_old, strict=True):
            changed |= self._inputs[k] != old
        cells = np.flatnonzero(changed)
        if cells.size > self.INCREMENTAL_CELLS * self.n_cells:
            return False
        if cells.size:
            s_new = self._prestress_of(cells)
            ds = (s_new - s_old[cells]) * self._areas[cells, None]
            df = -(self._Dxx[cells].T @ ds[:, 0] + self._Dyy[cells].T @ ds[:, 1] + 2 * (self._Dxy[cells].T @ ds[:, 2]))
            self._rhs0 = self._rhs0 + self._Tt @ df
            s_old[cells] = s_new
        self._rhs_prestress = (s_old, tuple(self._inputs[k].copy() for k in self._PRESTRESS_INPUTS))
        return True

    def _prestress_of(self, cells: NDArray[np.intp]) -> NDArray[np.float64]:
        """:meth:`_prestress` of the given cells only (the same per-cell arithmetic)."""
        n = self.n_cells
        rel = NormalRelease.of(self._inputs["crack_release"][cells], self._inputs["crack_angle"][cells],
                               lam=np.broadcast_to(np.asarray(self.material.lam, dtype=float), (n,))[cells],
                               mu=np.broadcast_to(np.asarray(self.material.mu, dtype=float), (n,))[cells])
        return rel.released_prestress(self._raw_prestress(cells))

    def _solve(self) -> None:
        self._ensure_factor()
        with self.timer("rhs"):
            self._rhs_parts()
            rhs = matvec_add(self._TtB, self._inputs["pressure"], self._rhs0.copy())
        with self.timer("solve"):
            x = self._factor.solve(rhs)
        if not all_finite(x):
            raise FloatingPointError("mechanics: non-finite displacement (singular system?)")
        self._x, self._u_full = x, None  # the full displacement is recovered when asked for
        self._reduced = True

    def _set_u(self, u: NDArray[np.float64]) -> None:
        """Take a full displacement u (no longer owned by the caller) and its ũ.

        Outputs come from ũ if u = T ũ + u_D exactly (a solution, or a state of one), else from u.
        """
        self._u_full = u
        self._x = np.where(self._rep >= 0, u[np.maximum(self._rep, 0)], 0.0)
        self._reduced = bool(np.array_equal(self._T @ self._x + self._u_D, u))

    @property
    def _u(self) -> NDArray[np.float64]:
        """Full displacement u = T ũ + u_D, recovered from the reduced solution once per solve."""
        if self._u_full is None:
            self._u_full = self._T @ self._x + self._u_D
        return self._u_full

    def setup(self, start_time: float = 0.0) -> None:
        super().setup(start_time)
        if self.params.equilibrate_at_start:
            self._solve()

    def do_step(self, t: float, dt: float) -> None:
        self._check_step(t, dt)
        self._solve()
        self._time = t + dt

    def load_solution(self, t: float, u: NDArray[np.float64]) -> None:
        """Accept a displacement computed elsewhere (monolithic reference) at time ``t``."""
        u = np.asarray(u, dtype=float)
        if u.shape != (self.ndof,):
            raise InputError(f"mechanics.load_solution: expected {self.ndof} dofs, got {u.shape}")
        self._set_u(u.copy())
        self._time = float(t)

    # -- outputs -------------------------------------------------------------------------
    def _output(self, name: str) -> NDArray[np.float64]:
        if name == "mean_total_stress":  # from the reduced solution: needs no full displacement
            return self._mean_total_stress("cell")
        if name == "mean_total_stress_vertices":
            return self._mean_total_stress("vertices").reshape(self.n_cells, 3)
        if name == "crack_opening":
            return self._crack_opening()
        u = self._u
        if name == "displacement":
            nd = self.basis.nodal_dofs
            return np.stack([u[nd[0]], u[nd[1]]], axis=1)
        if name == "volumetric_strain":
            return self._Dvol @ u
        if name == "strain":
            return np.stack([self._Dxx @ u, self._Dyy @ u, self._Dxy @ u], axis=1)
        if name.startswith("plate_displacement_"):
            i = [f"plate_displacement_{p.boundary}" for p in self._plates].index(name)
            return np.asarray(u[self._plate_dofs[i][0]]) if self._plate_dofs[i].size else np.asarray(0.0)
        raise InputError(f"mechanics: no output '{name}'")  # pragma: no cover

    def _stress_operators(self, form: str, reduced: bool = True
                          ) -> tuple[NDArray[np.float64], sp.csr_matrix, sp.csr_matrix]:
        """(c, S_u, S_p) with σ̄_t = c + S_u ũ + S_p p, rebuilt only when an input other than p changes.

        From σ̄_t = ζσ̄0 + ρK_b ε_v − α p with ε_v = D (T ũ + u_D): c = ζσ̄0 + ρK_b D u_D,
        S_u = diag(ρK_b) D T, S_p = −diag(α) P; row scalings of fixed patterns. ``form`` "cell":
        D, P give cell means (one row per cell); "vertices": div u and p at the three vertices of
        each cell (rows 3j + a), where a P2 σ̄_t, linear in the cell, is known exactly. With
        ``reduced`` False, S_u acts on the full u instead (c = ζσ̄0, S_u = diag(ρK_b) D).
        """
        # the release does not enter the exchanged σ̄ (module docstring): a contact toggle keeps these
        key = (form, reduced, *self._versions(*(k for k in self._inputs
                                                if k not in ("pressure", "crack_release", "crack_angle"))))
        cache = self._stress_cache
        if cache.get((form, reduced), (None,))[0] != key:
            s0 = self._raw_prestress()  # released cells: the exchange keeps α ε_v (module docstring)
            kd = self._inputs["stiffness_factor"] * self.material.K_b
            alpha = self._inputs["biot_alpha"]
            D, P = self._stress_forms[form]
            DT, D_uD = self._stress_red[form] if reduced else (D, np.zeros(D.shape[0]))
            per_cell = DT.shape[0] // self.n_cells
            if per_cell > 1:
                kd, alpha = np.repeat(kd, per_cell), np.repeat(alpha, per_cell)
            S_u, S_p = DT.copy(), P.copy()
            S_u.data *= np.repeat(kd, np.diff(S_u.indptr))
            S_p.data *= np.repeat(-alpha, np.diff(S_p.indptr))
            c = np.repeat((s0[:, 0] + s0[:, 1] + s0[:, 3]) / 3.0, per_cell) + kd * D_uD
            cache[form, reduced] = (key, (c, S_u, S_p))
        return cache[form, reduced][1]

    def _crack_opening(self) -> NDArray[np.float64]:
        """w = r n·(ρCe + ζσ0)·n / (ρ(λ + 2μ)) in the released cells, 0 elsewhere."""
        out = np.zeros(self.n_cells)
        rel = self._release
        if not rel.empty:
            rho = self._inputs["stiffness_factor"][rel.cells]
            out[rel.cells] = rel.factor * (rel.A @ self._u + rel.normal_prestress(self._raw_prestress()) / rho)
        return out

    def _mean_total_stress(self, form: str) -> NDArray[np.float64]:
        """σ̄_t = ζσ̄0 + ρK_b ε_v − α p (module docstring) as a fresh vector: two accumulating passes."""
        c, S_u, S_p = self._stress_operators(form, self._reduced)
        out = matvec_add(S_u, self._x if self._reduced else self._u, c.copy())
        return matvec_add(S_p, self._inputs["pressure"], out)

    def p_cell_mean(self, p: NDArray[np.float64]) -> NDArray[np.float64]:
        """Cell mean of a nodal P1 field."""
        return self._Pbar @ np.asarray(p, dtype=float)

    @property
    def volumetric_strain_operator(self) -> sp.csr_matrix:
        """(n_cells × n_dofs) cell-mean div operator."""
        return self._Dvol

    # -- state -----------------------------------------------------------------------
    def get_state(self) -> ComponentState:
        # ComponentState holds the only references to these fresh copies
        return ComponentState(
            component=self.name,
            time=self._time,
            fields={"u": self._u.copy(), **{f"in:{k}": v.copy() for k, v in self._inputs.items()}},
        )

    def set_state(self, state: ComponentState) -> None:
        if state.component != self.name:
            raise InputError(f"mechanics.set_state: state belongs to '{state.component}'")
        if state.fields["u"].shape != (self.ndof,):
            raise InputError("mechanics.set_state: state is for another mesh")
        self._set_u(state.fields["u"].copy())
        self._restore_inputs(state.fields)
        self._time = float(state.time)

r"""Transient Darcy flow with the mean-total-stress source, P1 triangles, backward Euler.

Seed eq. (28), ``β* ∂p/∂t − div(k/μ_f ∇p) = −(α/K_b) ∂σ̄_t/∂t`` with β* = 1/M + α²/K_b,
K_b = ρ(λ + 2μ/3). Discretely the fixed-stress iterate k → k+1 inside step n → n+1 solves

.. math::

    (M_S + M_L + \Delta t A)\,p^{k+1} = M_S p^n + M_L p^k - M_K (p^k - p^n)
        - C_K(\bar\sigma^k - \bar\sigma^n) + \text{BC},

* ``M_S``: consistent mass of 1/M; ``A``: Darcy stiffness of k/μ_f;
* ``M_K``, ``M_L``: cell-mean mass matrices of α²/K_b and of the stabilisation L(x);
* ``C_K``: (node × cell) matrix of α|T|/(3K_b) — it turns σ̄ into α ε_v, because
  α ε_v = (α/K_b)(σ̄ − σ̄0 + α p̄), exactly for P1 mechanics.

With L = α²/K_b the p^k terms cancel and this is seed eq. (28) as written; for any other L
the previous iterate ``pressure_iterate`` is needed (a master that rolls the flow back
cannot keep it inside the component). At convergence p^{k+1} = p^k and the L term vanishes,
so every L gives the same discrete solution as the monolithic solve.

With ``FlowParams(stress_exchange="vertices")`` the σ̄ inputs are the values at the three
vertices of every cell (``mean_total_stress_vertices``, shape (cells, 3)), linear in the cell as
a P2 mechanics' σ̄ is: ``C_K`` becomes the (node × 3·cell) matrix of ∫_T (α/K_b) φ_i φ_a and
``M_K``, ``M_L`` the consistent masses of α²/K_b and L, so that
``C_K Δσ̄ + M_K Δp = ∫ α Δ(div u) ψ`` holds exactly for P2 displacements too.

``reference_mean_total_stress`` is σ̄^n. The component updates it itself at the end of
every ``do_step`` (with the σ̄ input it used); a topology controller that changes the
damage at frozen pressure re-solves the mechanics and sets it again, so that the opening of
new damage is instantaneous at frozen pressure (seed §4).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from skfem import Basis, ElementTriP1

from .. import p1_assembly
from ..fem import CellwiseMatrix, Factorization, matvec_add
from ..interface import (
    Causality,
    ComponentBase,
    ComponentState,
    InputError,
    Location,
    Variable,
    all_finite,
    copy_once,
)
from ..materials import PoroMaterial
from ..mesh import Domain
from ..timing import PhaseTimer
from .params import FlowParams

__all__ = ["FlowSolver", "FlowSystem"]

I, O, P = Causality.INPUT, Causality.OUTPUT, Causality.PARAMETER
N, C, G = Location.NODE, Location.CELL, Location.GLOBAL


@dataclass(frozen=True)
class FlowSystem:
    """Flow operators at the current inputs (for the monolithic reference)."""

    M_S: sp.csr_matrix
    A: sp.csr_matrix
    A_beta: sp.csr_matrix
    dirichlet: NDArray[np.int64]
    values: NDArray[np.float64]


def _abs_max(a: NDArray[np.float64]) -> float:
    """max |a| without a temporary array."""
    return float(max(a.max(), -a.min())) if a.size else 0.0


def _without_zeros(data: NDArray[np.float64], pattern: sp.csr_matrix) -> sp.csr_matrix:
    """CSR matrix with ``pattern``'s structure and ``data``, zeros dropped.

    Without zeros it shares ``data`` and the pattern's index arrays (nobody writes them);
    dropping zeros works in place, so then it works on copies of all three.
    """
    if np.all(data):
        return sp.csr_matrix((data, pattern.indices, pattern.indptr), shape=pattern.shape)
    m = sp.csr_matrix((data.copy(), pattern.indices.copy(), pattern.indptr.copy()), shape=pattern.shape)
    m.eliminate_zeros()
    return m


def _vertex_source_operator(mesh, areas: NDArray[np.float64]) -> sp.csr_matrix:
    """(node × 3·cell) matrix of ∫_T φ_i φ_a = |T|(1 + δ_ia)/12: ∫ s ψ_i for s linear in each cell,
    given by its values at the vertices (column 3j + a: vertex ``mesh.t[a, j]`` of cell j)."""
    nt = mesh.t.shape[1]
    rows, cols, vals = [], [], []
    for i in range(3):
        for a in range(3):
            rows.append(mesh.t[i])
            cols.append(3 * np.arange(nt) + a)
            vals.append(areas * ((2.0 if i == a else 1.0) / 12.0))
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(mesh.p.shape[1], 3 * nt))


class FlowSolver(ComponentBase):
    """Flow component behind the :class:`components.interface.Component` interface.

    Examples
    --------
    >>> from components.mesh import rectangle
    >>> from components.materials import PoroMaterial
    >>> d = rectangle(1.0, 1.0, 0.25)
    >>> mat = PoroMaterial.uniform(d.n_cells, E=1e9, nu=0.25, alpha=0.0, biot_modulus=1e9,
    ...                            permeability=1e-12, viscosity=1e-3)
    >>> f = FlowSolver(d, mat, FlowParams(well="left", drained=("right",)))
    >>> f.set("well_pressure", 1e6); f.setup(0.0)
    >>> for i in range(50): f.do_step(i * 10.0, 10.0)
    >>> p = f.get("pressure"); bool(abs(p.max() - 1e6) < 1 and p.min() > -1e-6)
    True
    """

    name = "flow"
    _matrix_inputs = frozenset({"permeability", "biot_alpha", "stiffness_factor", "stabilisation_scale"})

    def __init__(self, domain: Domain, material: PoroMaterial, params: FlowParams) -> None:
        if material.n_cells != domain.n_cells:
            raise ValueError(f"material has {material.n_cells} cells, mesh has {domain.n_cells}")
        self.domain, self.material, self.params = domain, material, params
        self._vertices = params.stress_exchange == "vertices"
        suffix = "_vertices" if self._vertices else ""
        #: names of the σ̄ input and of σ̄ⁿ (cell means, or values at the cells' vertices)
        self._sig_in, self._sig_ref = f"mean_total_stress{suffix}", f"reference_mean_total_stress{suffix}"
        super().__init__(domain.n_nodes, domain.n_cells)
        self.timer = PhaseTimer()
        with self.timer("assembly"):
            self._assemble_operators()

    def _assemble_operators(self) -> None:
        domain, material, params = self.domain, self.material, self.params
        mesh = domain.mesh
        self._areas = domain.areas
        # bit for bit CellwiseMatrix.from_form(forms.darcy / forms.mass, self.basis), without the basis
        self._op_A = p1_assembly.darcy_operator(mesh)
        self._op_M = p1_assembly.mass_operator(mesh)
        self._op_avg = CellwiseMatrix.cell_mean_mass(mesh)
        nt = domain.n_cells
        self._Csum = sp.csr_matrix(
            (np.tile(self._areas / 3.0, 3), (mesh.t.reshape(-1), np.tile(np.arange(nt), 3))),
            shape=(domain.n_nodes, nt),
        )
        self._Pbar = sp.csr_matrix(
            (np.full(3 * nt, 1 / 3), (np.repeat(np.arange(nt), 3), mesh.t.T.reshape(-1))),
            shape=(nt, domain.n_nodes),
        )
        self._Gx, self._Gy = p1_assembly.gradient_operators(mesh)
        self._h2 = domain.h_cells() ** 2
        self._well_nodes = domain.nodes(params.well) if params.well else np.zeros(0, dtype=np.int64)
        dr = [domain.nodes(n) for n in params.drained]
        drained = np.unique(np.concatenate(dr)) if dr else np.zeros(0, dtype=np.int64)
        self._drained_nodes = np.setdiff1d(drained, self._well_nodes)
        self._D = np.concatenate([self._well_nodes, self._drained_nodes]).astype(np.int64)
        self._free = np.setdiff1d(np.arange(domain.n_nodes), self._D)
        self._check_shared_pattern()
        self._build_block_templates()
        # C_K = Csum·diag(α/K_b) keeps the entry order of this product, for any coefficient
        self._C0 = (self._Csum @ sp.diags(np.ones(nt))).tocsr()
        self._C0_cells = self._C0.indices  # the cell of every entry, for the coefficient α/K_b
        sig_shape = (nt, 3) if self._vertices else (nt,)
        if self._vertices:
            self._C0 = _vertex_source_operator(mesh, self._areas)
            self._C0_cells = self._C0.indices // 3
        self._p = np.zeros(domain.n_nodes)
        self._sigma_ref = np.zeros(sig_shape)
        #: identifies the values of (pⁿ, σ̄ⁿ): a fresh object whenever either is replaced, or the
        #: snapshot they were restored from (restoring it again leaves the step constants valid)
        self._start_token: object = object()
        #: snapshot arrays held as live fields since set_state, made read-only (by id)
        self._borrowed: dict[int, NDArray[np.float64]] = {}
        self._factor: Factorization | None = None
        self._factor_dt: float | None = None
        self.n_factorizations = 0
        self._last_residual = np.zeros(self._D.size)  # at Dirichlet nodes: [well, drained]
        self._last_dt = 1.0
        self._inputs.update({
            self._sig_in: np.zeros(sig_shape),
            "pressure_iterate": np.zeros(domain.n_nodes),
            "permeability": material.permeability.copy(),
            "biot_alpha": material.alpha.copy(),
            "stiffness_factor": np.ones(nt),
            "well_pressure": np.asarray(0.0),
            "initial_pressure": np.zeros(domain.n_nodes),
            self._sig_ref: np.zeros(sig_shape),
        })
        self._inputs.update(
            stabilisation_scale=np.asarray(params.stabilisation_scale),
        )

    @cached_property
    def basis(self) -> Basis:
        """scikit-fem P1 basis of the pressure, the one of :mod:`.forms` (built on demand)."""
        return Basis(self.domain.mesh, ElementTriP1(), intorder=2)

    def _check_shared_pattern(self) -> None:
        P = self._op_A.pattern
        for op in (self._op_M, self._op_avg):
            Q = op.pattern
            if not (np.array_equal(P.indptr, Q.indptr) and np.array_equal(P.indices, Q.indices)):
                raise RuntimeError("flow: mass, Darcy and cell-mean operators must share one P1 pattern")

    def _declare(self) -> list[Variable]:
        v = self._declare_fields()
        if self.params.stress_exchange == "vertices":  # σ̄ at the cells' vertices instead of cell means
            new = {"mean_total_stress": Variable(
                       name="mean_total_stress_vertices", causality=I, location=C, unit="Pa", ncomp=3,
                       description="σ̄_t from the mechanics (iterate k) at the three vertices of each cell"),
                   "reference_mean_total_stress": Variable(
                       name="reference_mean_total_stress_vertices", causality=P, location=C, unit="Pa",
                       ncomp=3, description="σ̄_t at the start of the step (σ̄ⁿ) at the vertices of each cell")}
            v = [new.get(x.name, x) for x in v]
        return v

    def _declare_fields(self) -> list[Variable]:
        return [
            Variable(name="mean_total_stress", causality=I, location=C, unit="Pa",
                     description="σ̄_t from the mechanics (iterate k)"),
            Variable(name="pressure_iterate", causality=I, location=N, unit="Pa",
                     description="pressure that produced mean_total_stress (iterate k)"),
            Variable(name="permeability", causality=I, location=C, unit="m^2",
                     description="intrinsic permeability k", lower=0.0, strict_lower=True),
            Variable(name="biot_alpha", causality=I, location=C, unit="1",
                     description="Biot–Willis coefficient α", lower=0.0),
            Variable(name="stiffness_factor", causality=I, location=C, unit="1",
                     description="damage factor ρ (K_b = ρK)", lower=0.0, strict_lower=True),
            Variable(name="well_pressure", causality=I, location=G, unit="Pa",
                     description="prescribed well pressure p̄(t) at the end of the step"),
            Variable(name="initial_pressure", causality=P, location=N, unit="Pa",
                     description="pressure at setup"),
            Variable(name="reference_mean_total_stress", causality=P, location=C, unit="Pa",
                     description="σ̄_t at the start of the step (σ̄^n)"),
            Variable(name="stabilisation_scale", causality=P, location=G, unit="1",
                     description="scale of the fixed-stress L(x) (0: fixed-strain)", lower=0.0),
            Variable(name="pressure", causality=O, location=N, unit="Pa",
                     description="pore pressure"),
            Variable(name="darcy_velocity", causality=O, location=C, unit="m/s", ncomp=2,
                     description="−(k/μ_f)∇p, cell value"),
            Variable(name="well_inflow", causality=O, location=G, unit="m^2/s",
                     description="fluid volume rate per unit thickness entering at the well"),
            Variable(name="drained_outflow", causality=O, location=G, unit="m^2/s",
                     description="fluid volume rate per unit thickness leaving at drained boundaries"),
        ]

    # -- coefficients -----------------------------------------------------------------
    def _kb(self) -> NDArray[np.float64]:
        return self._inputs["stiffness_factor"] * self.material.K_b

    def _stab(self) -> NDArray[np.float64]:
        s = float(self._inputs["stabilisation_scale"])
        alpha, rho = self._inputs["biot_alpha"], self._inputs["stiffness_factor"]
        kdr = self.material.bulk_modulus(self.params.bulk_modulus)
        if self.params.stabilisation == "global":
            return np.full(self.n_cells, s * np.mean(self.material.alpha**2 / kdr))
        return s * alpha**2 / (rho * kdr)

    def _beta(self) -> NDArray[np.float64]:
        f = self.params.pressure_stabilisation
        if f == 0.0:
            return np.zeros(self.n_cells)
        kv = self._inputs["stiffness_factor"] * (self.material.lam + 2 * self.material.mu)
        return f * self._h2 / (4.0 * kv)

    def set(self, name: str, values) -> None:
        super().set(name, values)
        if name == self._sig_ref:
            # shared, not copied: live arrays are replaced, never written in place (snapshots
            # then copy the two fields once)
            self._sigma_ref = self._inputs[name]
            self._start_token = object()

    def system(self) -> FlowSystem:
        """Storage, Darcy and Aguilar operators with Dirichlet data at the current inputs."""
        inv_m = 1.0 / self.material.biot_modulus
        return FlowSystem(
            M_S=self._op_M.matrix(inv_m),
            A=self._op_A.matrix(self._inputs["permeability"] / self.material.viscosity),
            A_beta=self._op_A.matrix(self._beta()),
            dirichlet=self._D,
            values=self._dirichlet_values(),
        )

    def dirichlet_values(self) -> NDArray[np.float64]:
        """Prescribed pressures at the Dirichlet nodes, ordered [well, drained]."""
        return self._dirichlet_values()

    def _dirichlet_values(self) -> NDArray[np.float64]:
        return np.concatenate([np.full(self._well_nodes.size, float(self._inputs["well_pressure"])),
                               np.zeros(self._drained_nodes.size)])

    # -- solve ------------------------------------------------------------------------
    def _coefficient_data(self) -> dict[str, NDArray[np.float64]]:
        """CSR data of M_S, A, A_β, M_K, M_L on the shared P1 pattern, rebuilt when inputs change.

        Keyed on the versions of the matrix inputs, so a new Δt alone costs no mat-vec here.
        """
        key = self._versions(*sorted(self._matrix_inputs))
        if key != getattr(self, "_coeff_key", None):
            alpha, kb = self._inputs["biot_alpha"], self._kb()
            w = self._op_A.weights
            # σ̄ at the vertices is linear in a cell: its α²/K_b and L terms take the consistent mass
            mass = self._op_M if self._vertices else self._op_avg
            beta = self._beta()
            k_coef, l_coef = alpha**2 / kb, self._stab()
            m_k = mass.weights @ k_coef
            self._coeff = {
                "M_S": self._op_M.weights @ (1.0 / self.material.biot_modulus),
                "A": w @ (self._inputs["permeability"] / self.material.viscosity),
                "A_b": w @ beta if np.any(beta) else None,
                "M_K": m_k,
                # L = α²/K_b cell by cell (cell-wise L, K_dr = K_b, scale 1): the same product
                "M_L": m_k if np.array_equal(l_coef, k_coef) else mass.weights @ l_coef,
                "C_K": self._C0.data * (alpha / kb)[self._C0_cells],
            }
            self._coeff_key = key
        return self._coeff

    def _pattern_matrix(self, data: NDArray[np.float64]) -> sp.csr_matrix:
        """CSR matrix on the flow pattern with the zeros dropped, as scipy's sums drop them."""
        return _without_zeros(data, self._op_A.pattern)

    def _blocks(self, S: sp.csr_matrix) -> tuple[sp.csr_matrix, sp.csc_matrix, sp.csr_matrix]:
        """S[D], S[free][:, free] (CSC) and S[free][:, D]; gathers from S.data when S is on the full pattern."""
        if S.nnz != self._op_A.pattern.nnz:  # zeros dropped: slice the changed pattern
            return S[self._D].tocsr(), S[self._free][:, self._free].tocsc(), S[self._free][:, self._D].tocsr()
        return tuple(type(t)((S.data[g], t.indices, t.indptr), shape=t.shape)
                     for t, g in self._block_templates)

    def _build_block_templates(self) -> None:
        """Where each entry of S[D], S_ff and S_fd sits in the data of a full-pattern S."""
        P = self._op_A.pattern
        pos = sp.csr_matrix((np.arange(1.0, P.nnz + 1.0), P.indices, P.indptr), shape=P.shape)
        blocks = (pos[self._D].tocsr(), pos[self._free][:, self._free].tocsc(), pos[self._free][:, self._D].tocsr())
        self._block_templates = [(b, b.data.astype(np.int64) - 1) for b in blocks]

    def _ensure_factor(self, dt: float) -> None:
        if self._factor is not None and not self._dirty and self._factor_dt == dt:
            return
        with self.timer("assembly"):
            self._assemble_step_matrices(dt)
        with self.timer("factorization"):
            self._factor = Factorization(self._S_ff, spd=True)
        self._factor_dt = dt
        self.n_factorizations += 1
        self._dirty = False

    def _assemble_step_matrices(self, dt: float) -> None:
        """S = M_S + M_L + Δt A + A_β and the right-hand-side operators, on the fixed pattern.

        Entry by entry the same sums, in the same order, as adding the CSR matrices (which
        is what this did before), so the factorised matrix is bit-for-bit the same.
        """
        c = self._coefficient_data()
        S_data = c["M_S"] + c["M_L"]
        S_data += dt * c["A"]
        Rn_data = c["M_S"] + c["M_K"]
        if c["A_b"] is not None:
            S_data += c["A_b"]
            Rn_data += c["A_b"]
        self._S = S = self._pattern_matrix(S_data)
        # right-hand side operators: rhs = R_n p^n + R_k p^k − C_K (σ̄^k − σ̄^n)
        self._R_n = self._pattern_matrix(Rn_data)
        C_K = _without_zeros(c["C_K"], self._C0)
        self._C_K, self._C_K_free, self._C_K_D = C_K, C_K[self._free], C_K[self._D]
        self._neg_C_K_free = -self._C_K_free  # b = q − C_K σ̄^k as one accumulating mat-vec
        self._R_k = self._iterate_operator(c)
        self._S_D, self._S_ff, self._S_fd = self._blocks(S)
        self._step_rhs: tuple | None = None

    def _iterate_operator(self, c: dict[str, NDArray[np.float64]]) -> sp.csr_matrix | None:
        """R_k = M_L − M_K, or None where L = α²/K_b makes it vanish (to rounding)."""
        if c["M_L"] is c["M_K"]:  # the same coefficients: exactly zero, no pass needed
            return None
        diff = c["M_L"] - c["M_K"]
        scale = max(_abs_max(c["M_K"]), _abs_max(c["M_L"]), 1e-300)
        return self._pattern_matrix(diff) if _abs_max(diff) > 1e-13 * scale else None

    def _step_constants(self) -> tuple:
        """(q_f, q_D, p_D), fixed within a step: rhs[free] = q_f − C_K σ̄^k (+ R_k p^k), likewise on D.

        q = R_n pⁿ + C_K σ̄ⁿ, minus S_fd p_D on the free nodes. Cached on the identity of the
        values (pⁿ, σ̄ⁿ) (:attr:`_start_token`) and on p_D, so the iterations of a step (each
        restarting from the same rolled-back snapshot) compute them once.
        """
        pD = self._dirichlet_values()
        c = self._step_rhs
        if c is None or c[0] is not self._start_token or not np.array_equal(c[3], pD):
            q = self._R_n @ self._p
            matvec_add(self._C_K, self._sigma_ref.reshape(-1), q)
            q_f = q[self._free]
            q_f -= self._S_fd @ pD
            c = (self._start_token, q_f, q[self._D], pD)
            self._step_rhs = c
        return c[1:]

    def do_step(self, t: float, dt: float) -> None:
        self._check_step(t, dt)
        self._ensure_factor(dt)
        pk = self._inputs["pressure_iterate"]
        sig = self._inputs[self._sig_in]
        with self.timer("rhs"):
            q_f, q_d, pD = self._step_constants()
            b = matvec_add(self._neg_C_K_free, sig.reshape(-1), q_f.copy())  # = rhs[free]
            if self._R_k is not None:
                rk = self._R_k @ pk
                b += rk[self._free]
            p = np.empty_like(self._p)
            p[self._D] = pD
        with self.timer("solve"):
            p[self._free] = self._factor.solve(b)
        if not all_finite(p):
            raise FloatingPointError("flow: non-finite pressure (singular system?)")
        rhs_d = q_d - self._C_K_D @ sig.reshape(-1)
        if self._R_k is not None:
            rhs_d += rk[self._D]
        self._last_residual = self._S_D @ p - rhs_d
        self._last_dt = dt
        self._p = p
        # live arrays are replaced, never written in place, so σ̄^k can be shared as σ̄^n
        self._sigma_ref = sig
        self._inputs[self._sig_ref] = sig
        self._start_token = object()
        self._time = t + dt

    def setup(self, start_time: float = 0.0) -> None:
        super().setup(start_time)
        self._p = self._inputs["initial_pressure"].copy()
        self._sigma_ref = self._inputs[self._sig_ref].copy()
        self._start_token = object()

    def load_solution(self, t: float, p: NDArray[np.float64], sigma: NDArray[np.float64],
                      residual: NDArray[np.float64] | None = None, dt: float = 1.0) -> None:
        """Accept a pressure and σ̄ computed elsewhere (monolithic reference) at time ``t``."""
        sigma = np.asarray(sigma, dtype=float)
        if sigma.shape != self._sigma_ref.shape:
            raise InputError(f"flow.load_solution: σ̄ of shape {sigma.shape}, '{self._sig_ref}' needs "
                             f"{self._sigma_ref.shape}")
        self._p = np.asarray(p, dtype=float).copy()
        self._sigma_ref = sigma.copy()
        self._inputs[self._sig_ref] = self._sigma_ref.copy()
        if residual is not None:
            self._last_residual, self._last_dt = np.asarray(residual, float)[self._D].copy(), dt
        self._start_token = object()
        self._time = float(t)

    # -- outputs ------------------------------------------------------------------------
    def _output(self, name: str) -> NDArray[np.float64]:
        if name == "pressure":
            return self._p
        if name == "darcy_velocity":
            kmu = self._inputs["permeability"] / self.material.viscosity
            return -np.stack([kmu * (self._Gx @ self._p), kmu * (self._Gy @ self._p)], axis=1)
        nw = self._well_nodes.size
        if name == "well_inflow":
            return np.asarray(self._last_residual[:nw].sum() / self._last_dt)
        if name == "drained_outflow":
            return np.asarray(-self._last_residual[nw:].sum() / self._last_dt)
        raise InputError(f"flow: no output '{name}'")  # pragma: no cover

    @property
    def cell_mean_operator(self) -> sp.csr_matrix:
        return self._Pbar

    @property
    def nodal_volume_operator(self) -> sp.csr_matrix:
        """(node × cell) matrix of |T|/3: ∫ c ψ_i for a cell-constant c."""
        return self._Csum

    # -- state -----------------------------------------------------------------------------
    def _borrow(self, a: NDArray[np.float64]) -> None:
        """Hold a snapshot's array as a live field: read-only until :meth:`_return_borrowed`."""
        if a.flags.writeable:  # else read-only already (borrowed before, or by its owner)
            a.flags.writeable = False
            self._borrowed[id(a)] = a

    def _return_borrowed(self) -> None:
        """Replace every live field still holding a borrowed array by a copy; make them writeable."""
        borrowed = getattr(self, "_borrowed", None)
        if not borrowed:
            self._borrowed = {}
            return
        copies: dict = {}  # fields that share one borrowed array share one copy

        def own(a):
            return copy_once(a, copies) if borrowed.get(id(a)) is a else a

        self._p, self._sigma_ref, self._last_residual = own(self._p), own(self._sigma_ref), own(self._last_residual)
        for name, v in self._inputs.items():
            self._inputs[name] = own(v)
        for a in borrowed.values():
            a.flags.writeable = True
        borrowed.clear()

    def _live_fields(self) -> dict[str, NDArray[np.float64]]:
        return {"p": self._p, "sigma_ref": self._sigma_ref, "residual": self._last_residual,
                **{f"in:{k}": v for k, v in self._inputs.items()}}

    def get_state(self) -> ComponentState:
        self._return_borrowed()
        return self._snapshot(extra={"last_dt": self._last_dt})

    def set_state(self, state: ComponentState) -> None:
        """Restore a snapshot by borrowing its arrays: no copy until the next :meth:`get_state`.

        Only the fields replaced since the snapshot was taken or restored are restored. The
        component never writes a live array in place, so it may hold the snapshot's own
        arrays; they are made read-only meanwhile (a write into the snapshot raises instead
        of changing the restored values), and :meth:`get_state` hands them back — copying
        those still live — writeable again. A coupling pass replaces every borrowed field
        it reads (σ̄^k, p^k, pⁿ⁺¹ …) before a snapshot is taken, so a rollback copies nothing.
        """
        if state.component != self.name:
            raise InputError(f"flow.set_state: state belongs to '{state.component}'")
        f = state.fields
        if f["p"].shape != self._p.shape:
            raise InputError("flow.set_state: state is for another mesh")
        keys = self._changed_keys(state)
        for k in keys:
            self._borrow(f[k])
        for k in keys:
            if k.startswith("in:"):
                name = k[3:]
                if name not in self._vars:
                    raise InputError(f"flow.set_state: unknown input '{name}' in state")
                self._store(name, f[k], owned=True)
        if "p" in keys:
            self._p = f["p"]
        if "sigma_ref" in keys:
            self._sigma_ref = f["sigma_ref"]
        if "residual" in keys:
            self._last_residual = f["residual"]
        self._last_dt = float(state.extra["last_dt"])
        self._time = float(state.time)
        self._start_token = state  # (pⁿ, σ̄ⁿ) now hold this snapshot's values
        self._mark_synced(state)

r"""Monolithic reference: the same discretisation as the split, solved as one block system.

Unknowns are the reduced displacement ũ (u = Tũ + u_D, rigid plates condensed) and the free
pressures. Backward Euler, written symmetric:

.. math::

    \begin{bmatrix} \tilde K & -\tilde B \\ -\tilde B^T & -(M_S + \Delta t A + A_\beta)\end{bmatrix}
    \begin{bmatrix}\tilde u \\ p\end{bmatrix}
    = \begin{bmatrix}\tilde f \\ B^T(u_D - u^n) - (M_S + A_\beta) p^n\end{bmatrix}.

It needs the assembled operators, so it runs on the in-process solvers only; a block
factorisation is kept while the coefficients and Δt do not change. The matrix is scaled
symmetrically (unit diagonal magnitudes) and factorised by SuperLU with a symmetric ordering
and no pivoting, which performance.md §4 found essential for accuracy and speed on this
saddle-point system. With ``block_solver = "cholmod"`` (or the default ``"auto"`` when
scikit-sparse is installed) the scaled block, quasi-definite (K and
the flow block SPD), is factorised by CHOLMOD's simplicial LDLᵀ, which such a matrix has for every
symmetric ordering, and a change of few rows (a contact toggle, a few damaged cells) is a
low-rank update of that factor (:meth:`components.fem.Factorization.refreshed`, residual-checked)
instead of a refactorisation. The scaling is then kept from the first factorisation and the
block is embedded in a kept pattern, so that a local change of the block stays a local change of
the scaled matrix and a refactorisation is numeric only. An updated factor solves to
rounding, not bit for bit like a fresh one: checkpoints discard it
(:meth:`MonolithicCoupler.discard_factorizations`), so a resumed run continues bit for bit.
"""

from __future__ import annotations

import hashlib

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from components.fem import Factorization, FixedPattern, _cholmod
from components.flow import FlowSolver
from components.interface import mean_stress_names
from components.mechanics import MechanicsSolver
from components.threads import single_blas_thread

from .settings import CouplingSettings, StepReport

__all__ = ["MonolithicCoupler"]

#: block_solver = "cholmod": a change of the block touching at most this many rows is a low-rank
#: update of its LDLᵀ (set above what a §6.2 contact update changes in a step on 2e5 cells)
BLOCK_UPDATE_ROWS = 4000


def _digest(*arrays) -> str:
    h = hashlib.sha1()
    for a in arrays:
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    return h.hexdigest()


class MonolithicCoupler:
    """One block solve per step; same interface as :class:`coupler.SplitCoupler`."""

    def __init__(self, mechanics: MechanicsSolver, flow: FlowSolver,
                 settings: CouplingSettings | None = None) -> None:
        if not (isinstance(mechanics, MechanicsSolver) and isinstance(flow, FlowSolver)):
            raise TypeError("the monolithic reference needs the in-process solvers (not FMUs)")
        self.mechanics, self.flow = mechanics, flow
        # the σ̄ form the flow records as its reference (cell means, or vertex values for P2)
        self._sig_in, self._sig_ref = mean_stress_names(flow)
        self.settings = settings or CouplingSettings(scheme="monolithic")
        self.reports: list[StepReport] = []
        self._key: str | None = None
        #: block assemblies: each is a factorisation with SuperLU; with block_solver = "cholmod" an
        #: update or a factorisation (``self._factor.n_updates``, ``.n_factorizations`` tell which)
        self.n_factorizations = 0
        self._factor: Factorization | None = None  # block_solver = "cholmod"
        self._factor_dt: float | None = None  # the Δt of its block (its scaling is kept while Δt is)
        self._pattern: FixedPattern | None = None  # its block's pattern, explicit zeros included
        if self.settings.block_solver == "cholmod" and _cholmod() is None:
            raise ImportError("coupling.block_solver = 'cholmod' needs scikit-sparse (pip install "
                              "'tdfrac[cholmod]'); allowed without it: 'superlu', 'auto'")

    @property
    def block_solver(self) -> str:
        """The block factorisation in use: the setting, with "auto" resolved."""
        b = self.settings.block_solver
        return b if b != "auto" else "cholmod" if _cholmod() is not None else "superlu"

    def discard_factorizations(self) -> None:
        """Forget the block, its scaling, kept pattern and factor: the next step assembles and
        factorises afresh, as a run resumed from a checkpoint here does (an updated factor solves
        to rounding only, so a resumed run is bit for bit the uninterrupted one only from a fresh
        factor on both sides; :mod:`coupler.run` calls this at every checkpoint)."""
        self._key = None
        self._factor = self._factor_dt = self._pattern = None
        self._lu = None

    def initialize(self, start_time: float = 0.0) -> None:
        p0 = self.flow.get("initial_pressure")
        self.mechanics.set("pressure", p0)
        self.mechanics.setup(start_time)
        sigma0 = self.mechanics.get(self._sig_in)
        self.flow.set(self._sig_ref, sigma0)
        self.flow.set(self._sig_in, sigma0)
        self.flow.set("pressure_iterate", p0)
        self.flow.setup(start_time)

    def _assemble(self, dt: float) -> None:
        m, f = self.mechanics, self.flow
        key = _digest(m.get("stiffness_factor"), m.get("biot_alpha"), f.get("permeability"),
                      f.get("stiffness_factor"), m.get("crack_release"), m.get("crack_angle"), [dt])
        if key == self._key:
            return
        ms, fs = m.system(), f.system()
        T = ms.T
        Kr = (T.T @ ms.K @ T).tocsr()
        Br = (T.T @ ms.B).tocsr()
        S = (fs.M_S + dt * fs.A + fs.A_beta).tocsr()
        free = np.setdiff1d(np.arange(f.n_nodes), fs.dirichlet)
        self._free, self._D = free, fs.dirichlet
        self._ms, self._fs, self._S = ms, fs, S
        J = sp.bmat([[Kr, -Br[:, free]], [-Br[:, free].T, -S[free][:, free]]]).tocsc()
        ldl = self.block_solver == "cholmod"
        if ldl and (self._factor is None or self._factor.shape != J.shape or self._factor_dt != dt):
            self._factor = None  # a new Δt changes every row of the flow block: scale and factorise afresh
            self._factor_dt = dt
        if not (ldl and self._factor is not None):
            d = np.sqrt(np.maximum(np.abs(J.diagonal()), 1e-300))
            self._scale = 1.0 / d
        Ds = sp.diags(self._scale)
        A = (Ds @ J @ Ds).tocsc()
        if ldl:  # a low-rank update of the kept LDLᵀ when few rows changed, else a refactorisation
            A = self._on_fixed_pattern(A)
            self._factor = (Factorization(A, backend="cholmod", ldl=True) if self._factor is None
                            else self._factor.refreshed(A, max_rank=BLOCK_UPDATE_ROWS))
        else:
            # symmetric ordering without pivoting: the scaled block is quasi-definite (K and S SPD),
            # which has an LDLᵀ-type factorisation for every symmetric ordering; 1.8× faster than
            # COLAMD with partial pivoting at 5.7e4 unknowns, same residual (≈ 1e-11; performance.md §4)
            self._lu = spla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                 options={"SymmetricMode": True})
        self._Br, self._Kr = Br, Kr
        self._key = key
        self.n_factorizations += 1

    def _on_fixed_pattern(self, A: sp.csc_matrix) -> sp.csc_matrix:
        """``A`` on the kept pattern of the block (the union of the patterns seen), so that a
        changed block has the factorised pattern: a refactorisation is then numeric only (the
        sparse products drop entries that cancel, so the assembled pattern depends on values)."""
        fp = self._pattern
        if fp is None or fp.pattern.shape != A.shape:
            self._pattern = fp = FixedPattern(A)
        try:
            return fp.embed(A)
        except ValueError:  # an entry outside the kept pattern (it had cancelled before)
            ones = sp.csc_matrix((np.ones(A.nnz), A.indices.copy(), A.indptr.copy()), shape=A.shape)
            self._pattern = fp = FixedPattern(fp.pattern + ones)
            return fp.embed(A)

    def step(self, t: float, dt: float, well_pressure: float | None = None,
             rel_tol: float | None = None) -> StepReport:
        """Advance from ``t`` to ``t + dt`` with one block solve (``rel_tol`` is unused; one
        BLAS thread, :mod:`components.threads`)."""
        with single_blas_thread():
            return self._step(t, dt, well_pressure)

    def _step(self, t: float, dt: float, well_pressure: float | None) -> StepReport:
        m, f = self.mechanics, self.flow
        if well_pressure is not None:
            f.set("well_pressure", well_pressure)
        self._assemble(dt)
        ms, fs, free, D = self._ms, self._fs, self._free, self._D
        f_ext = m.external_load()  # may change without the matrix (prestress follows damage)
        un, pn = m._u.copy(), f.get("pressure")
        pD = f.dirichlet_values()
        nr = self._Kr.shape[0]
        rhs_u = ms.T.T @ (f_ext - ms.K @ ms.u_D) + m.plate_rhs + self._Br[:, D] @ pD
        rhs_p_full = ms.B.T @ (ms.u_D - un) - (fs.M_S + fs.A_beta) @ pn
        rhs_p = rhs_p_full[free] + self._S[free][:, D] @ pD
        rhs = np.concatenate([rhs_u, rhs_p]) * self._scale
        solver = self._factor if self.block_solver == "cholmod" else self._lu
        sol = solver.solve(rhs) * self._scale
        p = np.empty(f.n_nodes)
        p[free], p[D] = sol[nr:], pD
        u = ms.T @ sol[:nr] + ms.u_D
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(p))):
            raise FloatingPointError("monolithic: non-finite solution")
        m.set("pressure", p)
        m.load_solution(t + dt, u)
        resid = self._S @ p - (fs.M_S + fs.A_beta) @ pn + ms.B.T @ (u - un)
        f.load_solution(t + dt, p, m.get(self._sig_in), residual=resid, dt=dt)
        report = StepReport(time=t + dt, dt=dt, iterations=1, converged=True)
        self.reports.append(report)
        return report

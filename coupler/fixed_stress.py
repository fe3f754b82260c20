r"""Iterative splits of Biot's problem over two components with rollback.

Every time step iterates until the pressure and the mean total stress stop changing:

* ``fixed_stress`` (default): flow with σ̄ frozen and the cell-wise stabilisation
  L(x) = s·α²/K_dr(x), then mechanics with the new pressure;
* ``fixed_strain``: the same order with L = 0 (ε_v frozen);
* ``drained``: mechanics with the pressure frozen, then flow with ε_v frozen (L = 0);
* ``undrained``: mechanics with the fluid mass frozen — the stiffness gains α²M (div, div)
  (mechanics input ``undrained_stabilisation``) — then flow with ε_v frozen.

Before every pass both components are rolled back to the start-of-step state with
``set_state``, so the loop works unchanged over FMUs; a component that declares itself
``memoryless`` (quasi-static mechanics: its step depends on its inputs alone) is not
rolled back between passes, only when the step fails.

The iterate (``CouplingSettings.iterate``) is by default x = (p, σ̄), the flow input,
stacked; the acceleration (none, Aitken, Anderson/IQN-ILS) maps H(x^k) to x^{k+1}. With
``"pressure"`` it is the pressure y the mechanics receives: a pass runs the mechanics
with y, then the flow with the σ̄(y) it returned and p^k = y, so H(y) is the flow's new
pressure — the fixed-stress split cut between flow and mechanics instead of after the
mechanics, the same iterates without acceleration. σ̄ follows from y, so the acceleration
works on the node vector alone (the σ̄ block has about twice as many entries for P1, six
times for the P2 vertex form); the convergence measures still take both p (H(y) − y)
and σ̄ (the change of the mechanics output since the last pass). It is not the default:
the fit then sees the p residual alone and the σ̄ measure is one pass behind, so Anderson
needs more iterations (Mandel +9 %, the damaged band +20-50 %), which costs more than the
shorter vectors save. The ``undrained`` split always iterates on the stack, with ε_v
appended.

A step that does not converge raises :class:`CouplingDidNotConverge` with its residual
history; it never returns unconverged.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from components.interface import Causality, Component, ComponentState, mean_stress_names
from components.threads import single_blas_thread
from components.timing import PhaseTimer

from .acceleration import BlockWeights, make_acceleration
from .settings import CouplingDidNotConverge, CouplingSettings, IterationResidual, StepReport

__all__ = ["SplitCoupler"]


Vec = NDArray[np.float64]


class SplitCoupler:
    """Iterative coupling of a flow and a mechanics component.

    Parameters
    ----------
    mechanics, flow
        Components exposing the variables of :mod:`components.mechanics` and
        :mod:`components.flow` (in-process solvers or FMU adapters).
    settings
        Scheme, tolerances and acceleration.
    undrained_modulus
        Per-cell α²M, needed only by the ``undrained`` scheme.
    """

    def __init__(self, mechanics: Component, flow: Component, settings: CouplingSettings,
                 *, undrained_modulus: Vec | None = None) -> None:
        if settings.scheme == "monolithic":
            raise ValueError("SplitCoupler: use MonolithicCoupler for scheme 'monolithic'")
        if settings.scheme == "undrained" and undrained_modulus is None:
            raise ValueError("coupling.scheme = 'undrained' needs a finite Biot modulus (α²M per cell)")
        self.mechanics, self.flow, self.settings = mechanics, flow, settings
        self.acc = make_acceleration(settings.acceleration, depth=settings.anderson_depth,
                                     reuse=settings.reuse, relaxation=settings.relaxation)
        self._n_p = flow.n_nodes
        self._stress_names(mechanics, flow)
        # the undrained split's mechanics remembers ε_v^k: it is part of the iterate so that
        # the fixed-point map depends on x alone (otherwise Anderson breaks)
        self._with_eps = settings.scheme == "undrained"
        self._undrained = undrained_modulus
        self.reports: list[StepReport] = []
        #: wall time of the coupler's own work: "exchange" (get/set/state), "acceleration"
        self.timer = PhaseTimer()
        self._flow_first = settings.scheme in ("fixed_stress", "fixed_strain")
        self._on_pressure = settings.iterate == "pressure" and not self._with_eps

    def _stress_names(self, mechanics: Component, flow: Component) -> None:
        """The σ̄ variables exchanged: cell means, or the values at the cells' vertices (P2).

        The flow declares which form it integrates (``FlowParams.stress_exchange``); the
        mechanics must output that form, else this raises before any compute.
        """
        self._sig_in, self._sig_ref = mean_stress_names(flow)
        self._sig_out = self._sig_in
        if self._sig_in.endswith("_vertices"):
            out = mechanics.variables.get(self._sig_in)
            if out is None or out.causality is not Causality.OUTPUT:
                raise ValueError(f"the flow takes '{self._sig_in}' (FlowParams(stress_exchange='vertices')) but "
                                 "the mechanics has no such output (P2 mechanics provides it; P1 needs 'cell_mean')")
        ncomp = flow.variables[self._sig_in].ncomp  # the shape the flow declares, not a second copy of it
        self._sig_shape: tuple[int, ...] = (flow.n_cells, ncomp) if ncomp > 1 else (flow.n_cells,)
        self._n_s = int(np.prod(self._sig_shape))

    # -- set-up ---------------------------------------------------------------------
    def initialize(self, start_time: float = 0.0) -> None:
        """Set up both components and hand the initial σ̄ and p over consistently."""
        p0 = self.flow.get("initial_pressure")
        self.mechanics.set("pressure", p0)
        if self.settings.scheme in ("fixed_strain", "drained", "undrained"):
            self.flow.set("stabilisation_scale", 0.0)
        self.mechanics.setup(start_time)
        if self.settings.scheme == "undrained":
            # after the initial equilibrium: the α²M term acts only inside the iteration
            self.mechanics.set("undrained_stabilisation", self._undrained)
        sigma0 = self.mechanics.get(self._sig_out)
        self.flow.set(self._sig_ref, sigma0)
        self.flow.set(self._sig_in, sigma0)
        self.flow.set("pressure_iterate", p0)
        self.flow.setup(start_time)

    # -- one step ---------------------------------------------------------------------
    def step(self, t: float, dt: float, well_pressure: float | None = None,
             rel_tol: float | None = None) -> StepReport:
        """Advance both components from ``t`` to ``t + dt``; raise if not converged.

        ``rel_tol`` overrides the settings' relative tolerance for this step (the adaptive
        stepper ties it to the time error).
        """
        # BLAS threads inside the loop only add latency to the many small vector operations
        # (performance.md §4: 3× slower back-substitutions with 2 threads; norms 7-300×)
        with single_blas_thread():
            return self._step(t, dt, well_pressure, rel_tol)

    def _step(self, t: float, dt: float, well_pressure: float | None, rel_tol: float | None) -> StepReport:
        s = self.settings
        self._rel_tol = s.rel_tol if rel_tol is None else float(rel_tol)
        saved = (self.flow.get_state(), self.mechanics.get_state())
        x = self._start_pressure() if self._on_pressure else self._start_vector()
        self.acc.start_step()
        history: list[IterationResidual] = []
        for k in range(1, s.max_iterations + 1):
            self._restart(saved)
            if self._on_pressure:
                hx, sig = self._pressure_pass(x, t, dt, well_pressure)
                r = hx - x
                history.append(self._pressure_residual(k, r, hx, sig))
            else:
                hx = self._pass(x, t, dt, well_pressure)
                r = hx - x
                history.append(self._residual(k, r, hx))
            if self._converged(history[-1]):
                self._finish()
                report = StepReport(time=t + dt, dt=dt, iterations=k, converged=True,
                                    history=tuple(history))
                self.reports.append(report)
                return report
            try:
                self._check_divergence(history, t, dt)
            except CouplingDidNotConverge:
                self._rollback(saved)
                raise
            with self.timer("acceleration"):
                x = self._accelerate(x, hx, r)
        self._rollback(saved)
        raise CouplingDidNotConverge(
            f"{s.scheme} coupling did not converge in {s.max_iterations} iterations",
            time=t, dt=dt, history=tuple(history))

    def _start_vector(self) -> Vec:
        """x⁰ = (pⁿ, σ̄ⁿ[, ε_vⁿ]), and the per-entry scale that makes the blocks count alike."""
        p = self.flow.get("pressure")
        sig = self.flow.get(self._sig_ref).reshape(-1)
        scales = [max(float(np.max(np.abs(p))), 1.0), max(float(np.max(np.abs(sig))), 1.0)]
        parts = [p, sig]
        if self._with_eps:
            eps = self.mechanics.get("volumetric_strain")
            scales.append(max(float(np.max(np.abs(eps))), 1e-12))
            parts.append(eps)
        self._scales = np.concatenate([np.full(v.size, sc) for v, sc in zip(parts, scales, strict=True)])
        # 1/scale per block: the same products as 1.0 / self._scales entry by entry
        self._weights = BlockWeights(stops=tuple(np.cumsum([v.size for v in parts]).tolist()),
                                     values=tuple(1.0 / sc for sc in scales))
        return np.concatenate(parts)

    def _start_pressure(self) -> Vec:
        """y⁰ = pⁿ with its scale; σ̄ⁿ is the reference of the first σ̄ change."""
        p = self.flow.get("pressure")
        self._sig_prev = self.flow.get(self._sig_ref).reshape(-1)
        scale = max(float(np.max(np.abs(p))), 1.0)
        self._scales = scale  # one block: a scalar makes the same products as a vector
        self._weights = BlockWeights(stops=(p.size,), values=(1.0 / scale,))
        return p

    def _restart(self, saved: tuple[ComponentState, ComponentState]) -> None:
        """Roll back before a pass; a memoryless mechanics needs no rollback between passes."""
        with self.timer("exchange"):
            self.flow.set_state(saved[0])
            if not getattr(self.mechanics, "memoryless", False):
                self.mechanics.set_state(saved[1])

    def _rollback(self, saved: tuple[ComponentState, ComponentState]) -> None:
        with self.timer("exchange"):
            self.flow.set_state(saved[0])
            self.mechanics.set_state(saved[1])

    def _pass(self, x: Vec, t: float, dt: float, well_pressure: float | None) -> Vec:
        """One flow+mechanics pass in the scheme's order; returns H(x) = (p, σ̄)."""
        n, c = self._n_p, self._n_s
        p_in, sig_in = x[:n], x[n:n + c]
        eps_in = x[n + c:] if self._with_eps else None
        if well_pressure is not None:
            self.flow.set("well_pressure", well_pressure)
        if self._flow_first:
            p = self._flow(sig_in, p_in, t, dt)
            sig, _ = self._mech(p, t, dt, None)
        else:
            sig, eps = self._mech(p_in, t, dt, eps_in)
            p = self._flow(sig, p_in, t, dt)
            if self._with_eps:
                return np.concatenate([p, sig, eps])
        return np.concatenate([p, sig])

    def _pressure_pass(self, y: Vec, t: float, dt: float, well_pressure: float | None) -> tuple[Vec, Vec]:
        """Mechanics with y, then flow with σ̄(y) and p^k = y; returns (H(y), σ̄(y))."""
        if well_pressure is not None:
            self.flow.set("well_pressure", well_pressure)
        sig, _ = self._mech(y, t, dt, None)
        return self._flow(sig, y, t, dt), sig

    def _flow(self, sig: Vec, p_iter: Vec, t: float, dt: float) -> Vec:
        with self.timer("exchange"):
            self.flow.set(self._sig_in, sig.reshape(self._sig_shape))
            self.flow.set("pressure_iterate", p_iter)
        self.flow.do_step(t, dt)
        with self.timer("exchange"):
            return self.flow.get("pressure")

    def _mech(self, p: Vec, t: float, dt: float, eps_iter: Vec | None) -> tuple[Vec, Vec | None]:
        with self.timer("exchange"):
            self.mechanics.set("pressure", p)
            if eps_iter is not None:
                self.mechanics.set("volumetric_strain_iterate", eps_iter)
        self.mechanics.do_step(t, dt)
        with self.timer("exchange"):
            eps = self.mechanics.get("volumetric_strain") if eps_iter is not None else None
            self._last_sigma = self.mechanics.get(self._sig_out).reshape(-1)
            return self._last_sigma, eps

    def _finish(self) -> None:
        """Close the step: σ̄^{n+1} is the mechanics output of the last pass, consistent with p^{n+1}."""
        if self._flow_first and not self._on_pressure:  # else the flow's own step set σ̄(y) as σ̄ⁿ⁺¹
            self.flow.set(self._sig_ref, self._last_sigma.reshape(self._sig_shape))
        self.acc.end_step()

    # -- measures -----------------------------------------------------------------------
    def _accelerate(self, x: Vec, hx: Vec, r: Vec) -> Vec:
        """x^{k+1}: on the scaled vectors, or weighted in place of scaling where the scheme allows it."""
        if getattr(self.acc, "takes_weights", False):
            return self.acc.update(x, hx, weights=self._weights, r=r)
        return self._unscale(self.acc.update(self._scale(x), self._scale(hx)))

    def _scale(self, x: Vec) -> Vec:
        """A fresh x / scale, entry by entry (one pass)."""
        return x / self._scales

    def _unscale(self, y: Vec) -> Vec:
        return y * self._scales

    def _residual(self, k: int, r: Vec, hx: Vec) -> IterationResidual:
        """Convergence measures of r = H(x) − x for p and σ̄."""
        n, c = self._n_p, self._n_s
        return _measures(k, r[:n], r[n:n + c], hx[:n], hx[n:n + c], hx[n + c:], hx)

    def _pressure_residual(self, k: int, r: Vec, hy: Vec, sig: Vec) -> IterationResidual:
        """Measures of r = H(y) − y and of the σ̄ change since the last pass (σ̄ⁿ at the first)."""
        ds = sig - self._sig_prev
        self._sig_prev = sig
        return _measures(k, r, ds, hy, sig, _EMPTY, None)

    def _converged(self, r: IterationResidual) -> bool:
        s = self.settings
        rel = getattr(self, "_rel_tol", s.rel_tol)
        ok_p = r.pressure_rel <= rel or r.pressure_rms <= s.abs_tol_pressure
        ok_s = r.stress_rel <= rel or r.stress_rms <= s.abs_tol_stress
        return ok_p and ok_s

    def _check_divergence(self, history: list[IterationResidual], t: float, dt: float) -> None:
        last = history[-1]
        ref_p = max(h.pressure_rms for h in history[:2])
        ref_s = max(h.stress_rms for h in history[:2])
        grow = max(last.pressure_rms / max(ref_p, 1e-300) if ref_p > 0 else 0.0,
                   last.stress_rms / max(ref_s, 1e-300) if ref_s > 0 else 0.0)
        if not np.isfinite(last.pressure_rms) or grow > self.settings.divergence_factor:
            raise CouplingDidNotConverge(
                f"{self.settings.scheme} coupling diverged (residual grew ×{grow:.3g})",
                time=t, dt=dt, history=tuple(history))


_EMPTY = np.zeros(0)


def _measures(k: int, dp: Vec, ds: Vec, hp: Vec, hs: Vec, rest: Vec, whole: Vec | None) -> IterationResidual:
    """RMS and relative norms of the changes dp, ds against the new values hp, hs.

    ‖v‖ = √(v·v) as numpy computes it, each norm once; finite squares of p and σ̄ imply
    finite p and σ̄, so the full finiteness scan of ``whole`` (if any) is rarely needed.
    """
    sq = (dp.dot(dp), ds.dot(ds), hp.dot(hp), hs.dot(hs))
    finite = np.all(np.isfinite(sq)) and np.all(np.isfinite(rest))
    if not finite and (whole is None or not np.all(np.isfinite(whole))):
        return IterationResidual(k, np.inf, np.inf, np.inf, np.inf)
    ndp, nds, nhp, nhs = (float(np.sqrt(v)) for v in sq)
    return IterationResidual(
        iteration=k,
        pressure_rms=ndp / np.sqrt(dp.size),
        pressure_rel=ndp / max(nhp, 1e-300),
        stress_rms=nds / np.sqrt(ds.size),
        stress_rel=nds / max(nhs, 1e-300),
    )

"""Fixed-point accelerations for the coupling iteration x ↦ H(x).

All work on the scaled interface vector (pressure and mean total stress stacked, each
divided by a scale so both count alike) and return the next input x^{k+1}:

* :class:`NoAcceleration`: x^{k+1} = H(x^k) (optionally under-relaxed);
* :class:`Aitken`: dynamic relaxation ω_k = −ω_{k−1} r_{k−1}·(r_k − r_{k−1}) / ‖r_k − r_{k−1}‖²;
* :class:`Anderson`: IQN-ILS (Degroote et al.; preCICE), i.e. Anderson type II: with
  V = [Δr], W = [ΔH] from the last ``depth`` iterations (plus, with ``reuse`` > 0, the
  columns of that many earlier time steps), x^{k+1} = H(x^k) + W c, c = argmin ‖V c + r_k‖.
  Linearly dependent columns are filtered by a QR with a relative threshold.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numpy.typing import NDArray

__all__ = ["Aitken", "Anderson", "NoAcceleration", "make_acceleration"]

Vec = NDArray[np.float64]


class NoAcceleration:
    """Plain (optionally relaxed) fixed-point iteration."""

    def __init__(self, relaxation: float = 1.0) -> None:
        self.omega = relaxation

    def start_step(self) -> None:
        pass

    def end_step(self) -> None:
        pass

    def update(self, x: Vec, hx: Vec) -> Vec:
        return x + self.omega * (hx - x)


class Aitken:
    """Aitken Δ² dynamic under-relaxation."""

    def __init__(self, initial_relaxation: float = 0.5) -> None:
        self.omega0 = initial_relaxation
        self.start_step()

    def start_step(self) -> None:
        self.omega = self.omega0
        self._r_prev: Vec | None = None

    def end_step(self) -> None:
        pass

    def update(self, x: Vec, hx: Vec) -> Vec:
        r = hx - x
        if self._r_prev is not None:
            dr = r - self._r_prev
            den = float(dr @ dr)
            if den > 0:
                self.omega = -self.omega * float(self._r_prev @ dr) / den
        self._r_prev = r
        return x + self.omega * r


class Anderson:
    """IQN-ILS / Anderson type-II acceleration with optional reuse of earlier steps."""

    def __init__(self, depth: int = 5, reuse: int = 0, initial_relaxation: float = 1.0,
                 filter_eps: float = 1e-10) -> None:
        if depth < 1:
            raise ValueError(f"coupling.anderson_depth = {depth}: must be >= 1")
        if reuse < 0:
            raise ValueError(f"coupling.reuse = {reuse}: must be >= 0")
        self.depth, self.reuse, self.omega0, self.eps = depth, reuse, initial_relaxation, filter_eps
        self._old: deque[tuple[list[Vec], list[Vec]]] = deque(maxlen=max(reuse, 1))
        self.start_step()

    def start_step(self) -> None:
        self._V: list[Vec] = []
        self._W: list[Vec] = []
        self._r_prev: Vec | None = None
        self._h_prev: Vec | None = None

    def end_step(self) -> None:
        if self.reuse > 0 and self._V:
            self._old.append((self._V[-self.depth:], self._W[-self.depth:]))

    def _columns(self) -> tuple[list[Vec], list[Vec]]:
        V, W = list(reversed(self._V[-self.depth:])), list(reversed(self._W[-self.depth:]))
        if self.reuse > 0:
            for Vo, Wo in reversed(self._old):
                V += list(reversed(Vo))
                W += list(reversed(Wo))
        return V, W

    def update(self, x: Vec, hx: Vec) -> Vec:
        r = hx - x
        if self._r_prev is not None:
            self._V.append(r - self._r_prev)
            self._W.append(hx - self._h_prev)
        self._r_prev, self._h_prev = r, hx
        V, W = self._columns()
        if not V or (V and V[0].shape != r.shape):
            return x + self.omega0 * r
        Vm, Wm = np.column_stack(V), np.column_stack(W)
        # QR filter: drop columns that are (nearly) linearly dependent on newer ones
        keep = list(range(Vm.shape[1]))
        while keep:
            q, rr = np.linalg.qr(Vm[:, keep])
            d = np.abs(np.diag(rr))
            bad = np.flatnonzero(d < self.eps * max(d.max(), 1e-300))
            if bad.size == 0:
                break
            keep.pop(int(bad[-1]))
        if not keep:
            return x + self.omega0 * r
        c = np.linalg.solve(rr, -(q.T @ r))
        return hx + Wm[:, keep] @ c


def make_acceleration(kind: str, *, depth: int = 5, reuse: int = 0, relaxation: float = 1.0):
    """Factory by name: ``none``, ``aitken`` or ``anderson``."""
    if kind == "none":
        return NoAcceleration(relaxation)
    if kind == "aitken":
        return Aitken(relaxation if relaxation != 1.0 else 0.5)
    if kind == "anderson":
        return Anderson(depth=depth, reuse=reuse, initial_relaxation=relaxation)
    raise ValueError(f"coupling.acceleration = {kind!r}: allowed 'none', 'aitken', 'anderson'")

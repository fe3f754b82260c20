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
    """IQN-ILS / Anderson type-II acceleration with optional reuse of earlier steps.

    The least-squares problem min ‖V c + r‖ is solved through the small Gram matrix VᵀV
    (one BLAS product per iteration instead of a QR of the tall matrix); columns whose
    normalised Gram eigenvalue falls below ``filter_eps`` are filtered out, which is the
    QR filter of preCICE with threshold √filter_eps on the R diagonal.
    """

    def __init__(self, depth: int = 5, reuse: int = 0, initial_relaxation: float = 1.0,
                 filter_eps: float = 1e-14) -> None:
        if depth < 1:
            raise ValueError(f"coupling.anderson_depth = {depth}: must be >= 1")
        if reuse < 0:
            raise ValueError(f"coupling.reuse = {reuse}: must be >= 0")
        self.depth, self.reuse, self.omega0, self.eps = depth, reuse, initial_relaxation, filter_eps
        self._old: deque[tuple[Vec, Vec]] = deque(maxlen=max(reuse, 1))
        self._Vb: Vec | None = None
        self.start_step()

    def start_step(self) -> None:
        self._count = 0  # columns filled in the ring buffers of this step
        self._next = 0
        self._r_prev: Vec | None = None
        self._h_prev: Vec | None = None

    def _buffers(self, n: int) -> None:
        if self._Vb is None or self._Vb.shape[1] != n:
            # rows, not columns: V[:k] stays contiguous, so V @ V.T is one BLAS call
            self._Vb = np.empty((self.depth, n))
            self._Wb = np.empty((self.depth, n))

    def end_step(self) -> None:
        if self.reuse > 0 and self._count:
            k = self._count
            self._old.append((self._Vb[:k].copy(), self._Wb[:k].copy()))

    def _matrices(self, n: int) -> tuple[Vec, Vec] | None:
        k = self._count
        Vs = [self._Vb[:k]] if k else []
        Ws = [self._Wb[:k]] if k else []
        if self.reuse > 0:
            for Vo, Wo in reversed(self._old):
                if Vo.shape[1] == n:
                    Vs.append(Vo)
                    Ws.append(Wo)
        if not Vs:
            return None
        if len(Vs) == 1:
            return Vs[0], Ws[0]
        return np.vstack(Vs), np.vstack(Ws)

    def update(self, x: Vec, hx: Vec) -> Vec:
        r = hx - x
        self._buffers(r.size)
        if self._r_prev is not None:
            j = self._next
            np.subtract(r, self._r_prev, out=self._Vb[j])
            np.subtract(hx, self._h_prev, out=self._Wb[j])
            self._next = (j + 1) % self.depth
            self._count = min(self._count + 1, self.depth)
        self._r_prev, self._h_prev = r, hx
        mats = self._matrices(r.size)
        if mats is None:
            return x + self.omega0 * r
        V, W = mats  # rows are the difference vectors
        G = V @ V.T
        nz = np.diag(G) > 0
        if not np.all(nz):
            V, W, G = V[nz], W[nz], G[np.ix_(nz, nz)]
        if not (V.shape[0] and np.all(np.isfinite(G))):
            return x + self.omega0 * r
        d = np.sqrt(np.diag(G))
        Gn = G / np.outer(d, d)
        lam, Q = np.linalg.eigh(Gn)
        keep = lam > self.eps * lam.max()
        if not np.any(keep):
            return x + self.omega0 * r
        b = -(V @ r) / d
        c = (Q[:, keep] @ ((Q[:, keep].T @ b) / lam[keep])) / d
        return hx + c @ W


def make_acceleration(kind: str, *, depth: int = 5, reuse: int = 0, relaxation: float = 1.0):
    """Factory by name: ``none``, ``aitken`` or ``anderson``."""
    if kind == "none":
        return NoAcceleration(relaxation)
    if kind == "aitken":
        return Aitken(relaxation if relaxation != 1.0 else 0.5)
    if kind == "anderson":
        return Anderson(depth=depth, reuse=reuse, initial_relaxation=relaxation)
    raise ValueError(f"coupling.acceleration = {kind!r}: allowed 'none', 'aitken', 'anderson'")

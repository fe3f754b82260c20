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
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["Aitken", "Anderson", "BlockWeights", "NoAcceleration", "make_acceleration"]

Vec = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class BlockWeights:
    """Weights constant on consecutive blocks: ``values[i]`` on the entries ``stops[i-1]:stops[i]``.

    The same products as multiplying by the expanded weight vector, without reading one; the
    weighted inner products of :meth:`dots` are those of the expanded vector summed block by block.

    >>> BlockWeights(stops=(2, 3), values=(0.5, 2.0)).multiply(np.ones(3))
    array([0.5, 0.5, 2. ])
    """

    stops: tuple[int, ...]
    values: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.stops) != len(self.values) or list(self.stops) != sorted(self.stops):
            raise ValueError(f"BlockWeights: stops {self.stops} must increase, one per value {self.values}")

    def dots(self, M: Vec, r: Vec) -> Vec:
        """M (w∘w∘r) for the rows of M, block by block (one pass over M, no weighted copy)."""
        out = np.zeros(M.shape[0])
        start = 0
        for stop, w in zip(self.stops, self.values, strict=True):
            out += (w * w) * (M[:, start:stop] @ r[start:stop])
            start = stop
        return out

    def multiply(self, r: Vec) -> Vec:
        """w∘r as a fresh array."""
        if r.shape != (self.stops[-1],):
            raise ValueError(f"BlockWeights: vector of shape {r.shape}, blocks end at {self.stops[-1]}")
        out = np.empty_like(r)
        start = 0
        for stop, w in zip(self.stops, self.values, strict=True):
            np.multiply(r[start:stop], w, out=out[start:stop])
            start = stop
        return out


def _weighted_dots(M: Vec, r: Vec, weights: Vec | BlockWeights | None) -> Vec:
    """The weighted inner products (w∘M_i)·(w∘r) of the rows M_i of M with r."""
    if weights is None:
        return M @ r
    if isinstance(weights, BlockWeights):
        return weights.dots(M, r)
    return M @ (weights * weights * r)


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

    The least-squares problem min ‖V c + r‖ is solved through the small Gram matrix VᵀV;
    columns whose normalised Gram eigenvalue falls below ``filter_eps`` are filtered out,
    which is the QR filter of preCICE with threshold √filter_eps on the R diagonal. V and W
    live in ring buffers allocated once per problem size.

    Without reuse, one pass over V per iteration gives both b = V r_k and the new row of the
    Gram matrix (V_i·Δr = V_i·r_k − V_i·r_{k−1}, the second term from the previous pass), and
    the fit may be weighted (:meth:`update` with ``weights``) instead of the caller scaling x
    and H(x): V then holds the unweighted Δr and the weights enter the inner products, block
    by block for :class:`BlockWeights`, so no weighted copy of r is made. With reuse the Gram
    matrix is formed from the stacked columns of all kept steps, whose scaled vectors carry
    the scales of their own step.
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

    @property
    def takes_weights(self) -> bool:
        """True if :meth:`update` accepts ``weights`` (no columns of earlier steps)."""
        return self.reuse == 0

    def start_step(self) -> None:
        self._count = 0  # columns filled in the ring buffers of this step
        self._next = 0
        self._r_prev: Vec | None = None
        self._h_prev: Vec | None = None
        self._b_prev: Vec | None = None

    def _buffers(self, n: int) -> None:
        if self._Vb is None or self._Vb.shape[1] != n:
            # rows, not columns: V[:k] stays contiguous, so V @ V.T is one BLAS call
            self._Vb = np.empty((self.depth, n))
            self._Wb = np.empty((self.depth, n))
            self._G = np.zeros((self.depth, self.depth))

    def end_step(self) -> None:
        if self.reuse > 0 and self._count:
            k = self._count
            self._old.append((self._Vb[:k].copy(), self._Wb[:k].copy()))

    def _push(self, r: Vec, hx: Vec) -> int:
        """Store Δr, ΔH of this iteration in the rings; return the row written."""
        j = self._next
        np.subtract(r, self._r_prev, out=self._Vb[j])
        np.subtract(hx, self._h_prev, out=self._Wb[j])
        self._next = (j + 1) % self.depth
        self._count = min(self._count + 1, self.depth)
        return j

    def _ring_gram(self, j: int | None, r: Vec, weights=None) -> tuple[Vec, Vec, Vec, Vec] | None:
        """(V, W, V Vᵀ, V r) of this step's rings, Gram row j updated from one pass over V.

        Inner products weighted by ``weights`` (see :func:`_weighted_dots`).
        """
        k = self._count
        if not k:
            return None
        V = self._Vb[:k]
        b = _weighted_dots(V, r, weights)
        if j is not None:
            v = V[j]
            g = np.empty(k)
            kp = 0 if self._b_prev is None else self._b_prev.size  # rows of the last pass
            g[:kp] = b[:kp] - self._b_prev
            g[j] = _weighted_dots(v[None, :], v, weights)[0]  # row j is new or was overwritten
            self._G[j, :k] = g
            self._G[:k, j] = g
        self._b_prev = b
        return V, self._Wb[:k], self._G[:k, :k].copy(), b

    def _stacked_gram(self, n: int, r: Vec) -> tuple[Vec, Vec, Vec, Vec] | None:
        """(V, W, V Vᵀ, V r) over this step's rings and the kept columns of earlier steps."""
        k = self._count
        Vs = [self._Vb[:k]] if k else []
        Ws = [self._Wb[:k]] if k else []
        for Vo, Wo in reversed(self._old):
            if Vo.shape[1] == n:
                Vs.append(Vo)
                Ws.append(Wo)
        if not Vs:
            return None
        V, W = (Vs[0], Ws[0]) if len(Vs) == 1 else (np.vstack(Vs), np.vstack(Ws))
        return V, W, V @ V.T, V @ r

    def update(self, x: Vec, hx: Vec, *, weights: Vec | BlockWeights | None = None,
               r: Vec | None = None) -> Vec:
        """x^{k+1} from x^k and H(x^k); ``r`` = H(x^k) − x^k if already at hand.

        With ``weights`` w (only if :attr:`takes_weights`), x and H(x) are the caller's
        unscaled vectors and the fit is taken on w∘r — the same iteration as passing w∘x and
        w∘H(x) and unscaling the result, in fewer passes over memory. ``weights`` is a vector
        or :class:`BlockWeights` (the same products, without reading a weight vector).
        """
        if weights is not None and not self.takes_weights:
            raise ValueError("Anderson: weights need reuse = 0 (reused columns keep their own scaling)")
        r = hx - x if r is None else r
        self._buffers(r.size)
        j = self._push(r, hx) if self._r_prev is not None else None
        self._r_prev, self._h_prev = r, hx  # the caller hands over fresh arrays
        mats = self._ring_gram(j, r, weights) if self.reuse == 0 else self._stacked_gram(r.size, r)
        if mats is None:
            return x + self.omega0 * r
        V, W, G, b = mats  # rows are the difference vectors
        nz = np.diag(G) > 0
        if not np.all(nz):  # zero columns (a repeated iterate) carry no information
            V, W, G, b = V[nz], W[nz], G[np.ix_(nz, nz)], b[nz]
        c = self._coefficients(G, b)
        if c is None:
            return x + self.omega0 * r
        return hx + c @ W

    def _coefficients(self, G: Vec, Vr: Vec) -> Vec | None:
        """c of min ‖Vᵀc + r‖ by the filtered Gram system G = V Vᵀ (Vr = V r), or None."""
        if not (G.shape[0] and np.all(np.isfinite(G))):
            return None
        d = np.sqrt(np.diag(G))
        Gn = G / np.outer(d, d)
        lam, Q = np.linalg.eigh(Gn)
        keep = lam > self.eps * lam.max()
        if not np.any(keep):
            return None
        b = -Vr / d
        return (Q[:, keep] @ ((Q[:, keep].T @ b) / lam[keep])) / d


def make_acceleration(kind: str, *, depth: int = 5, reuse: int = 0, relaxation: float = 1.0):
    """Factory by name: ``none``, ``aitken`` or ``anderson``."""
    if kind == "none":
        return NoAcceleration(relaxation)
    if kind == "aitken":
        return Aitken(relaxation if relaxation != 1.0 else 0.5)
    if kind == "anderson":
        return Anderson(depth=depth, reuse=reuse, initial_relaxation=relaxation)
    raise ValueError(f"coupling.acceleration = {kind!r}: allowed 'none', 'aitken', 'anderson'")

"""One BLAS thread for the loops of a run.

The solvers' BLAS calls are small (dot products of a mesh vector, 2×2 eigenproblems, the
supernodes of a 2D sparse factorisation): a second BLAS thread saves nothing on them, and on a
machine whose other core is busy each call waits for it (measured: a dot product of 2e4 entries
6 µs idle, 4 ms with the other core loaded, in the profile of the §6.2 contact iterations).
The coupler's step and the topology controller's nucleation loop therefore run under
:func:`single_blas_thread`.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

from threadpoolctl import ThreadpoolController

__all__ = ["single_blas_thread"]


@lru_cache(maxsize=1)
def _controller() -> ThreadpoolController:
    return ThreadpoolController()  # scanning the loaded libraries costs ~10 ms: do it once


def single_blas_thread() -> Any:
    """Context manager limiting every loaded BLAS to one thread while it is open."""
    return _controller().limit(limits=1, user_api="blas")

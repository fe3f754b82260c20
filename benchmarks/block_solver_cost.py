"""Cost of one fresh factorisation of the monolithic Biot block: SuperLU against CHOLMOD's LDLᵀ.

Usage::

    python benchmarks/profile_scene.py --scene insitu_uniaxial --steps 81 --from-step 80 --save-state S.pkl
    python benchmarks/block_solver_cost.py --load-state S.pkl [--repeat 2]

Loads a state saved by ``benchmarks/profile_scene.py`` (scene, controller and simulation) and
times, for each ``coupling.block_solver``, the block assembly and factorisation
(``MonolithicCoupler._assemble``: the scaled block, then SuperLU's LU or CHOLMOD's simplicial LDLᵀ)
and one solve, in CPU time (``time.process_time``, one BLAS thread), and prints the size and the
fill of the factor. A topology step on a refined mesh needs such a factorisation once (the first
coupled step after the mesh changed). Numbers are of this machine and of its sparse libraries.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--load-state", type=Path, required=True, help="a state saved by profile_scene.py")
    ap.add_argument("--repeat", type=int, default=2, help="rounds of both solvers")
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error(f"--repeat {args.repeat}: must be >= 1")
    from profile_scene import load_state

    from components.fem import _cholmod
    from components.threads import single_blas_thread
    from coupler.monolithic import MonolithicCoupler
    from coupler.settings import CouplingSettings

    solvers = ["superlu"] + (["cholmod"] if _cholmod() is not None else [])
    scene, ctl = load_state(args.load_state)
    sim = ctl.simulation
    dt = scene.time.dt
    for _ in range(args.repeat):
        for name in solvers:
            c = MonolithicCoupler(sim.mechanics, sim.flow, CouplingSettings(scheme="monolithic", block_solver=name))
            with single_blas_thread():
                t = time.process_time()
                c._assemble(dt)
                t_factor = time.process_time() - t
                n = c._Kr.shape[0] + c._free.size
                rhs = np.random.default_rng(0).standard_normal(n)
                solver = c._factor if name == "cholmod" else c._lu
                t = time.process_time()
                solver.solve(rhs)
                t_solve = time.process_time() - t
            fill = solver._chol.LD().nnz if name == "cholmod" else solver.L.nnz + solver.U.nnz
            print(f"{name}: {n} unknowns, assembly + factorisation {t_factor:.2f} s, solve {t_solve:.3f} s, "
                  f"factor entries {fill:.3e}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

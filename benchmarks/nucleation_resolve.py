"""Cost of one frozen-pressure mechanics re-solve after a nucleation: refactorisation vs low-rank update.

Usage::

    python benchmarks/nucleation_resolve.py [--scene insitu_uniaxial] [--repeats 5] [--out docs/nucleation-resolve.json]

On the scene's initial mesh (the fault damaged), the cells of one nucleation (the ``--cells``
intact cells nearest to the fault tip) are damaged in turn ``--repeats`` times; each time the
reduced stiffness is (a) factorised afresh with SuperLU (``MMD_AT_PLUS_A``, the fallback) and
(b) with CHOLMOD when scikit-sparse is installed, and (c) the CHOLMOD factor of the previous
matrix is updated in place (:meth:`components.fem.Factorization.refreshed`). Reported: medians
of wall and CPU time, and the relative difference of the solutions against the fresh SuperLU
solve. Wall times are of this (shared, 2-core) machine; CPU time is next to them.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _timed(fn, *args, **kwargs):
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - t0, time.process_time() - c0


def measure(scene_name: str, repeats: int, n_cells: int) -> dict:
    import topology
    from components.fem import Factorization, _cholmod
    from coupler.build import build_simulation
    from coupler.scene import load_scene

    scene = load_scene(ROOT / "scenes" / f"{scene_name}.toml", [])
    ctl = topology.build_controller(scene, build_simulation(scene))
    mech = ctl.simulation.mechanics
    damaged = ctl.damage > 0.5
    rho0 = ctl.settings.rho0
    f = scene.fault
    th = np.radians(f.angle)
    tip = np.asarray(f.center) + 0.5 * f.length * np.array([np.cos(th), np.sin(th)])
    c = ctl.simulation.domain.centroids

    def reduced(dmg):
        mech.set("stiffness_factor", np.where(dmg, rho0, 1.0))
        return (mech._Tt @ mech.system().K @ mech._T).tocsc()

    K = reduced(damaged)
    have_cholmod = _cholmod() is not None
    upd = Factorization(K, backend="cholmod") if have_cholmod else None
    rows: dict[str, list[float]] = {k: [] for k in ("superlu_wall", "superlu_cpu", "cholmod_wall", "cholmod_cpu",
                                                    "update_wall", "update_cpu", "update_error", "rank")}
    rng = np.random.default_rng(1)
    for _ in range(repeats):
        d = np.hypot(c[:, 0] - tip[0], c[:, 1] - tip[1])
        d[damaged] = np.inf
        damaged[np.argsort(d)[:n_cells]] = True
        K = reduced(damaged)
        b = rng.standard_normal(K.shape[0])
        ref, w, cpu = _timed(Factorization, K, backend="superlu")
        rows["superlu_wall"].append(w)
        rows["superlu_cpu"].append(cpu)
        x_ref = ref.solve(b)
        if have_cholmod:
            _, w, cpu = _timed(Factorization, K, backend="cholmod")
            rows["cholmod_wall"].append(w)
            rows["cholmod_cpu"].append(cpu)
            r0 = upd.update_rank
            upd, w, cpu = _timed(upd.refreshed, K)
            rows["update_wall"].append(w)
            rows["update_cpu"].append(cpu)
            rows["rank"].append(upd.update_rank - r0)
            rows["update_error"].append(float(np.linalg.norm(upd.solve(b) - x_ref) / np.linalg.norm(x_ref)))
    out = {"scene": scene_name, "dofs": int(K.shape[0]), "cells_per_nucleation": n_cells, "repeats": repeats,
           "cholmod": have_cholmod}
    for k, v in rows.items():
        if v:
            out[k] = max(v) if k == "update_error" else statistics.median(v)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="insitu_uniaxial")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--cells", type=int, default=12, help="cells per nucleation (about A_n/|T| at δ/4)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "nucleation-resolve.json"))
    a = ap.parse_args(argv)
    if a.repeats < 1:
        ap.error(f"--repeats {a.repeats!r}: must be >= 1")
    if a.cells < 1:
        ap.error(f"--cells {a.cells!r}: must be >= 1")
    res = measure(a.scene, a.repeats, a.cells)
    print(json.dumps(res, indent=1))
    Path(a.out).write_text(json.dumps(res, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Time per coupled fixed-stress step, split into assembly, factorisation, solves and the rest.

Problem: Mandel's quarter specimen (physics.md §3.3, Mikelić–Wang–Wheeler set), P1-P1,
fixed-stress with AA(5), rel. tolerance 1e-8, structured meshes from ~1e3 to ~1e6 unknowns.
Each size runs ``--steps`` steps of 25 s from the undrained state; the first step carries the
one-off assembly and factorisation, later steps only solves.

Writes ``docs/step-breakdown.csv`` and ``docs/step-breakdown.md`` (with the machine).

    python benchmarks/step_breakdown.py [--max-unknowns 1.1e6] [--steps 3]
"""

from __future__ import annotations

import argparse
import csv
import platform
import subprocess
import time
from pathlib import Path

import numpy as np

from components import exact
from components.flow import FlowParams
from components.materials import PoroMaterial
from components.mechanics import MechanicsParams, RigidPlate, Roller
from components.mesh import rectangle
from coupler import CouplingSettings, Simulation

DOCS = Path(__file__).resolve().parents[1] / "docs"
A, B, F = 100.0, 10.0, 6e8


def machine() -> str:
    try:
        cpu = next(line.split(":", 1)[1].strip() for line in subprocess.run(
            ["lscpu"], capture_output=True, text=True, check=False).stdout.splitlines()
            if line.startswith("Model name"))
    except StopIteration:
        cpu = platform.processor() or "unknown CPU"
    import os

    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, {platform.system()}"


def run_size(nx: int, steps: int) -> dict:
    ny = max(2, nx // 10)
    t0 = time.perf_counter()
    d = rectangle(A, B, A / nx, nx=nx, ny=ny)
    consts = exact.BiotConstants(lam=1.65e9, mu=2.475e9, alpha=1.0, biot_modulus=1 / 6.0606e-11,
                                 permeability=9.869e-14, viscosity=1e-3)
    mat = PoroMaterial.uniform(d.n_cells, E=consts.E, nu=consts.nu, alpha=1.0, biot_modulus=1 / 6.0606e-11,
                               permeability=9.869e-14, viscosity=1e-3)
    p0 = exact.mandel_initial_pressure(a=A, force=F, consts=consts)
    mech = MechanicsParams(equilibrate_at_start=True, boundary_conditions=(
        Roller(boundary="left"), Roller(boundary="bottom"), RigidPlate(boundary="top", force=F)))
    sim = Simulation.build(d, mat, mech, FlowParams(drained=("right",)), CouplingSettings(rel_tol=1e-8),
                           initial_pressure=p0)
    setup = time.perf_counter() - t0
    timers = (sim.mechanics.timer, sim.flow.timer, sim.coupler.timer)
    for tm in timers:
        tm.reset()
    walls, its = [], []
    for _ in range(steps):
        t1 = time.perf_counter()
        r = sim.step(25.0)
        walls.append(time.perf_counter() - t1)
        its.append(r.iterations)
    m, f, c = (tm.totals for tm in timers)
    total = sum(walls)
    solves = m["solve"] + f["solve"]
    row = {
        "unknowns": sim.mechanics.ndof + d.n_nodes,
        "nodes": d.n_nodes,
        "setup_s": setup,
        "steps": steps,
        "iterations_per_step": float(np.mean(its)),
        "step_s_mean": total / steps,
        "assembly_s": m["assembly"] + f["assembly"],
        "factorization_s": m["factorization"] + f["factorization"],
        "solves_s": solves,
        "rhs_s": m["rhs"] + f["rhs"],
        "exchange_s": c["exchange"],
        "acceleration_s": c["acceleration"],
        "non_solve_fraction": (total - solves) / total,
        "non_linear_solver_fraction": (total - solves - m["factorization"] - f["factorization"]) / total,
    }
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-unknowns", type=float, default=1.1e6)
    ap.add_argument("--steps", type=int, default=3)
    args = ap.parse_args()
    rows = []
    for nx in (20, 60, 200, 600, 1900):
        est = 3 * (nx + 1) * (nx // 10 + 1)
        if est > args.max_unknowns:
            break
        row = run_size(nx, args.steps)
        rows.append(row)
        print({k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()}, flush=True)
    DOCS.mkdir(exist_ok=True)
    keys = list(rows[0])
    with open(DOCS / "step-breakdown.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    lines = [
        "# Time per coupled step: where it goes",
        "",
        "Produced by `python benchmarks/step_breakdown.py`; raw numbers in `step-breakdown.csv`.",
        f"Machine: {machine()}.",
        "",
        "Mandel (P1-P1, fixed-stress + AA(5), rel. tol 1e-8), "
        f"{args.steps} steps of 25 s per size; times summed over those steps except `step (mean)`.",
        "The first step includes the one-off factorisations (the matrices do not change afterwards).",
        "",
        "| unknowns | it./step | step (mean) [s] | factorisation [s] | solves [s] | rhs [s] | exchange [s] "
        "| acceleration [s] | all but back-substitutions | all but factorisation and back-substitutions |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['unknowns']:,} | {r['iterations_per_step']:.1f} | {r['step_s_mean']:.3f} | "
            f"{r['factorization_s']:.3f} | {r['solves_s']:.3f} | {r['rhs_s']:.3f} | {r['exchange_s']:.3f} | "
            f"{r['acceleration_s']:.3f} | {100 * r['non_solve_fraction']:.1f} % | "
            f"{100 * r['non_linear_solver_fraction']:.1f} % |"
        )
    lines += [
        "",
        "Columns: `rhs` = right-hand-side products in both solvers; `exchange` = get/set of fields and the",
        "rollback (set_state) of both components every iteration; `acceleration` = Anderson update.",
        "BLAS runs single-threaded inside the coupling loop (`coupler.fixed_stress`): with two OpenBLAS",
        "threads on this shared machine the vector norms alone took 8 ms each at 1e5 unknowns.",
    ]
    (DOCS / "step-breakdown.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()

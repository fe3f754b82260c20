"""Time per coupled fixed-stress step, split into assembly, factorisation, solves and the rest.

Problem: Mandel's quarter specimen (physics.md §3.3, Mikelić–Wang–Wheeler set), P1-P1,
fixed-stress with AA(5), rel. tolerance 1e-8, structured meshes from ~1e3 to ~1e6 unknowns.
Each size runs ``--steps`` steps of 25 s from the undrained state; the first step carries the
flow's assembly and factorisation for the new Δt, later steps only solves. Every column is the
median of ``--repeats`` fresh runs, in wall time and in process CPU time.

Writes ``docs/step-breakdown.csv`` and ``docs/step-breakdown.md`` (with the machine).

    python benchmarks/step_breakdown.py [--max-unknowns 1.1e6] [--steps 3] [--repeats 3]
"""

from __future__ import annotations

import argparse
import csv
import os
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
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, {platform.system()}"


PHASES = {  # row key: (timer, phase) pairs summed over both components / the coupler
    "assembly": (("m", "assembly"), ("f", "assembly")),
    "factorization": (("m", "factorization"), ("f", "factorization")),
    "solves": (("m", "solve"), ("f", "solve")),
    "rhs": (("m", "rhs"), ("f", "rhs")),
    "exchange": (("c", "exchange"),),
    "acceleration": (("c", "acceleration"),),
}


def build(nx: int, iterate: str = "stacked") -> Simulation:
    """Mandel's quarter specimen on an nx × nx/10 mesh, undrained start (equilibrated).

    ``iterate``: the coupling's fixed-point iterate (``CouplingSettings.iterate``).
    """
    ny = max(2, nx // 10)
    d = rectangle(A, B, A / nx, nx=nx, ny=ny)
    consts = exact.BiotConstants(lam=1.65e9, mu=2.475e9, alpha=1.0, biot_modulus=1 / 6.0606e-11,
                                 permeability=9.869e-14, viscosity=1e-3)
    mat = PoroMaterial.uniform(d.n_cells, E=consts.E, nu=consts.nu, alpha=1.0, biot_modulus=1 / 6.0606e-11,
                               permeability=9.869e-14, viscosity=1e-3)
    p0 = exact.mandel_initial_pressure(a=A, force=F, consts=consts)
    mech = MechanicsParams(equilibrate_at_start=True, boundary_conditions=(
        Roller(boundary="left"), Roller(boundary="bottom"), RigidPlate(boundary="top", force=F)))
    coupling = CouplingSettings(rel_tol=1e-8, iterate=iterate)
    return Simulation.build(d, mat, mech, FlowParams(drained=("right",)), coupling, initial_pressure=p0)


def measure(nx: int, steps: int) -> dict:
    """One fresh run of ``steps`` steps: wall and CPU time per phase, summed over the steps."""
    t0 = time.perf_counter()
    sim = build(nx)
    setup = time.perf_counter() - t0
    timers = {"m": sim.mechanics.timer, "f": sim.flow.timer, "c": sim.coupler.timer}
    for tm in timers.values():
        tm.reset()
    wall = cpu = 0.0
    its = []
    for _ in range(steps):
        w0, c0 = time.perf_counter(), time.process_time()
        its.append(sim.step(25.0).iterations)
        wall += time.perf_counter() - w0
        cpu += time.process_time() - c0
    row = {"unknowns": int(sim.mechanics.ndof + sim.domain.n_nodes), "nodes": int(sim.domain.n_nodes),
           "setup_s": setup, "steps": steps, "iterations_per_step": float(np.mean(its)),
           "step_s_mean": wall / steps, "step_cpu_s_mean": cpu / steps}
    for clock, total, attr in (("", wall, "totals"), ("cpu_", cpu, "cpu_totals")):
        t = {k: sum(getattr(timers[c], attr)[ph] for c, ph in pairs) for k, pairs in PHASES.items()}
        for k, v in t.items():
            row[f"{clock}{k}_s"] = v
        row[f"{clock}non_solve_fraction"] = (total - t["solves"]) / total
        # the target's measure: everything but the linear solves (factorisation + back-substitution)
        row[f"{clock}non_linear_solver_fraction"] = (total - t["solves"] - t["factorization"]) / total
    return row


def run_size(nx: int, steps: int, repeats: int) -> dict:
    """Median over ``repeats`` fresh runs of every timing column (iterations must agree)."""
    load0 = os.getloadavg()[0]
    runs = [measure(nx, steps) for _ in range(repeats)]
    load1 = os.getloadavg()[0]
    if len({r["iterations_per_step"] for r in runs}) != 1:
        raise RuntimeError(f"nx={nx}: iteration counts differ between repeats")
    row = {k: (runs[0][k] if k in ("unknowns", "nodes", "steps", "iterations_per_step")
               else float(np.median([r[k] for r in runs]))) for k in runs[0]}
    row["repeats"] = repeats
    row["load_start"], row["load_end"] = load0, load1  # 1-min load average of the machine
    return row


def table(rows: list[dict], clock: str) -> list[str]:
    """Markdown table of one clock ("" wall, "cpu_" CPU)."""
    lines = [
        "| unknowns | it./step | step (mean) [s] | factorisation [s] | back-substitutions [s] | assembly [s] "
        "| rhs [s] | exchange [s] | acceleration [s] | all but back-substitutions "
        "| **all but linear solves** |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    step = "step_s_mean" if clock == "" else "step_cpu_s_mean"
    for r in rows:
        c = clock
        lines.append(
            f"| {r['unknowns']:,} | {r['iterations_per_step']:.1f} | {r[step]:.3f} | "
            f"{r[c + 'factorization_s']:.3f} | {r[c + 'solves_s']:.3f} | {r[c + 'assembly_s']:.3f} | "
            f"{r[c + 'rhs_s']:.3f} | {r[c + 'exchange_s']:.3f} | {r[c + 'acceleration_s']:.3f} | "
            f"{100 * r[c + 'non_solve_fraction']:.1f} % | **{100 * r[c + 'non_linear_solver_fraction']:.1f} %** |"
        )
    return lines


def verdict(rows: list[dict]) -> list[str]:
    """One line per size ≥ 1e5: is the 10 % target met, on wall and on CPU time, and the
    CPU time per coupling iteration of the linear solves and of everything else."""
    out = []
    for r in rows:
        if r["unknowns"] < 1e5:
            continue
        w, c = r["non_linear_solver_fraction"], r["cpu_non_linear_solver_fraction"]
        met = "met" if max(w, c) < 0.10 else ("met on CPU time only" if c < 0.10 else "**not met**")
        n_it = r["iterations_per_step"] * r["steps"]
        solve = (r["cpu_solves_s"] + r["cpu_factorization_s"]) / n_it
        rest = r["step_cpu_s_mean"] * r["steps"] / n_it - solve
        out.append(f"* {r['unknowns']:,} unknowns: {100 * w:.1f} % (wall), {100 * c:.1f} % (CPU) — {met}. "
                   f"Per coupling iteration (CPU): linear solves {1e3 * solve:.1f} ms (back-substitutions "
                   f"and the amortised first-step factorisation), everything else {1e3 * rest:.1f} ms.")
    return out


def read_csv(path: Path) -> list[dict]:
    """Rows written by :func:`main`, with their numbers parsed."""
    with open(path, newline="") as fh:
        return [{k: (int(v) if k in ("unknowns", "nodes", "steps", "repeats") else float(v))
                 for k, v in r.items() if v != ""} for r in csv.DictReader(fh)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-unknowns", type=float, default=1.1e6)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--render-only", action="store_true",
                    help="rewrite step-breakdown.md from the existing step-breakdown.csv, no runs")
    args = ap.parse_args()
    if args.render_only:
        rows = read_csv(DOCS / "step-breakdown.csv")
        args.steps, args.repeats = rows[0]["steps"], rows[0]["repeats"]
        write_markdown(rows, args.steps, args.repeats)
        return
    rows = []
    for nx in (20, 60, 200, 600, 1900):
        est = 3 * (nx + 1) * (nx // 10 + 1)
        if est > args.max_unknowns:
            break
        row = run_size(nx, args.steps, args.repeats)
        rows.append(row)
        print({k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()}, flush=True)
    DOCS.mkdir(exist_ok=True)
    keys = list(rows[0])
    with open(DOCS / "step-breakdown.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    write_markdown(rows, args.steps, args.repeats)


def write_markdown(rows: list[dict], steps: int, repeats: int) -> None:
    """docs/step-breakdown.md from the rows: both tables, the definitions and the verdict."""
    lines = [
        "# Time per coupled step: where it goes",
        "",
        "Produced by `python benchmarks/step_breakdown.py`; raw numbers in `step-breakdown.csv`.",
        f"Machine: {machine()} (shared with other jobs while measured).",
        "1-min load average of the machine at the start and end of each size (2 cores; above 2, other",
        "jobs competed for the cores and the memory bus): "
        + ", ".join(f"{r['load_start']:.1f}–{r['load_end']:.1f}" for r in rows if "load_start" in r) + ".",
        "",
        "Mandel (P1-P1, fixed-stress + AA(5), rel. tol 1e-8), "
        f"{steps} steps of 25 s per size from the undrained state; times summed over those steps "
        "except `step (mean)`.",
        "The first step includes the flow factorisation for the new Δt and its matrices (the mechanics",
        "is factorised at set-up); the matrices do not change afterwards. Every figure is the median",
        f"of {repeats} fresh runs.",
        "",
        "**Linear solves** = factorisation + back-substitutions of both components (the calls to",
        "`components.fem.Factorization` and its `solve`). **Everything else** is the step time minus",
        "these: assembly of the step matrices, right-hand sides, exchange and rollback, acceleration,",
        "convergence measures, mean total stress and the Python between them.",
        "",
        "Wall time:",
        "",
        *table(rows, ""),
        "",
        "CPU time of the process (`time.process_time`), same runs:",
        "",
        *table(rows, "cpu_"),
        "",
        "Columns: `assembly` = step matrices of the flow for the new Δt (first step only); `rhs` =",
        "right-hand-side products in both solvers; `exchange` = get/set of fields (the mean total",
        "stress is evaluated inside its get) and the rollback (set_state) — of the flow only, since the",
        "quasi-static mechanics declares itself memoryless and is rolled back only if a step fails;",
        "`acceleration` = Anderson update. The rest of a step (convergence measures, the displacement",
        "from the reduced solution, Python) is in neither column but in the step time. BLAS runs",
        "single-threaded inside the coupling loop (`coupler.fixed_stress`).",
        "",
        "Target of issue 2 — everything but the linear solves under 10 % of the coupled step time at",
        "1e5 unknowns and above:",
        "",
        *verdict(rows),
        "",
        "Reading. The linear solves run in CHOLMOD, so they depend on its BLAS: since 3bf473f it is",
        "Debian's OpenBLAS (`libopenblas0-serial`, `.ci/run`); on the reference BLAS this file reported",
        "18.6 % / 17.2 % (CPU) at 1.1e5 / 1.1e6 unknowns (at 6efbb21, load 3–5): the faster solves",
        "leave the rest about where it was and raise its share.",
        "The measure is the one of earlier versions of this file: at commit 1c5a7cc it",
        "reported 24.1 % / 17.1 % (wall) and 23.0 % / 17.1 % (CPU) at 1.1e5 / 1.1e6 unknowns under a",
        "load of 9 on the 2 cores (at 7906784: 20.1 % / 14.9 % CPU with less load). Changed since",
        "1c5a7cc, with the same iteration counts and results equal to rounding: the flow's rollback",
        "borrows the snapshot's arrays read-only instead of copying them; Anderson takes the block",
        "weights inside its inner products (no weighted copy of the residual); the flow's first step",
        "of a Δt reuses M_K as M_L when L = α²/K_b cell by cell. This 3-step measure carries the",
        "first step's flow assembly (column `assembly`) and the other work of the first step of a new",
        "Δt; a warm iteration alone is in `docs/iteration-profile.md`, with the budget the target",
        "leaves and what bounds the rest.",
        "",
        "Machines. The previous version of this file (commit 6f6a9b6) was measured on an Intel Xeon VM",
        "(2 cores): 24.2 % / 26.2 % (CPU) at 1.1e5 / 1.1e6 unknowns, 14.2 / 216.4 ms of linear solves",
        "and 4.5 / 76.4 ms of everything else per iteration. The tables above are from an AMD EPYC VM",
        "(2 cores, 32 MiB L3): slower solves, a faster rest (the first step's flow assembly at 1.1e6",
        "unknowns 0.15 s of CPU against 0.58 s), so a larger share for the solves. The code changed in",
        "between as well (mostly on the topology paths), so not all of the difference is the machine's.",
        "",
        "Why 10 % is not reached: what is left is memory traffic in sparse mat-vecs and vector passes",
        "whose data the back-substitutions have evicted from the caches. Per iteration the mechanics",
        "needs 1.0e6 nonzeros at 1.1e5 unknowns (right-hand side TᵀB p, 0.50e6; σ̄ from ũ and p, 0.50e6),",
        "the flow 0.22e6; Anderson makes about 20 passes over the stacked (p, σ̄) vector. In a warm",
        "iteration (the factorisations of this table amortised away, as in a long run at one Δt) the",
        "bare products and Anderson's two least passes, timed right after the back-substitutions, take",
        "the whole budget at 1.1e5 unknowns (`docs/iteration-profile.md`, floor lines): no code outside",
        "the solves, compiled or not, meets 10 % there. Tried and not the default: Anderson on the",
        "pressure block alone (`coupling.iterate = \"pressure\"`, 3× shorter vectors) needs more",
        "iterations than it saves (`docs/iteration-profile.md`). Tried and reverted: for P1, TᵀB =",
        "(DT)ᵀ diag(α|T|) P̄ exactly, so the right-hand side and σ̄ can share one P̄ p; but (DT)ᵀ and P̄",
        "together have as many nonzeros as TᵀB, and the gather from the cell vector made the",
        "mechanics' step slower by more than σ̄ gained.",
    ]
    (DOCS / "step-breakdown.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()

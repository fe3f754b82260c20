"""CPU time of one fixed-stress coupling iteration, split by the method that spends it.

The problem is that of ``benchmarks/step_breakdown.py`` (Mandel, P1-P1, fixed-stress + AA(5),
rel. tol 1e-8). After ``--warmup`` steps (factorisations done, caches warm) the script wraps
the methods of one coupling iteration with an exclusive CPU-time counter
(``time.process_time``; a nested wrapped call is charged to itself, not to its caller), runs
``--steps`` more steps, and divides by the number of coupling iterations. The wrappers cost
about a microsecond per call, some tens of calls per iteration.

Writes ``docs/iteration-profile.md`` and ``docs/iteration-profile.csv``.

    python benchmarks/iteration_profile.py [--sizes 600 1900] [--steps 3] [--repeats 3]
"""

from __future__ import annotations

import argparse
import csv
import functools
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from step_breakdown import build, machine

from components.fem import Factorization, matvec_add
from components.flow import FlowSolver
from components.mechanics import MechanicsSolver
from coupler.acceleration import Anderson
from coupler.fixed_stress import SplitCoupler

DOCS = Path(__file__).resolve().parents[1] / "docs"

#: (label, class, method): what each row of the table measures, exclusive of nested rows
WRAPPED = (
    ("linear solves (back-substitutions)", Factorization, "solve"),
    ("mechanics do_step: right-hand side, solution", MechanicsSolver, "do_step"),
    ("mechanics get: σ̄ (and other outputs)", MechanicsSolver, "get"),
    ("mechanics set: pressure", MechanicsSolver, "set"),
    ("flow do_step: right-hand side, solution", FlowSolver, "do_step"),
    ("flow set: σ̄, p^k, well pressure", FlowSolver, "set"),
    ("flow get: pressure", FlowSolver, "get"),
    ("flow set_state: rollback", FlowSolver, "set_state"),
    ("snapshots (get_state, once per step)", FlowSolver, "get_state"),
    ("snapshots (get_state, once per step)", MechanicsSolver, "get_state"),
    ("convergence measures", SplitCoupler, "_residual"),
    ("convergence measures", SplitCoupler, "_pressure_residual"),
    ("acceleration (Anderson)", Anderson, "update"),
)
STEP = (SplitCoupler, "_step")
LABELS = list(dict.fromkeys(lab for lab, *_ in WRAPPED))


class ExclusiveTimer:
    """Exclusive CPU seconds per label; nested wrapped calls are subtracted from their caller."""

    def __init__(self) -> None:
        self.totals = dict.fromkeys([*LABELS, "step"], 0.0)
        self._stack: list[list[float]] = []  # [start, time of nested calls]
        self.on = False

    def wrap(self, label: str, fn):
        @functools.wraps(fn)
        def inner(*args, **kwargs):
            if not self.on:
                return fn(*args, **kwargs)
            frame = [time.process_time(), 0.0]
            self._stack.append(frame)
            try:
                return fn(*args, **kwargs)
            finally:
                self._stack.pop()
                spent = time.process_time() - frame[0]
                self.totals[label] += spent - frame[1]
                if self._stack:
                    self._stack[-1][1] += spent
        return inner


def instrument(timer: ExclusiveTimer) -> list[tuple[type, str, object]]:
    """Wrap the methods in :data:`WRAPPED`; return what to restore."""
    saved = []
    for label, cls, name in (*WRAPPED, ("step", *STEP)):
        fn = cls.__dict__.get(name) or getattr(cls, name)
        saved.append((cls, name, cls.__dict__.get(name)))
        setattr(cls, name, timer.wrap(label, fn))
    return saved


def restore(saved) -> None:
    for cls, name, fn in reversed(saved):
        if fn is None:
            delattr(cls, name)
        else:
            setattr(cls, name, fn)


def profile(nx: int, warmup: int, steps: int, iterate: str) -> dict:
    """One fresh run: per-iteration CPU milliseconds per label, and the rest of the step."""
    timer = ExclusiveTimer()
    saved = instrument(timer)
    try:
        sim = build(nx, iterate)
        for _ in range(warmup):
            sim.step(25.0)
        timer.on = True
        its = sum(sim.step(25.0).iterations for _ in range(steps))
        timer.on = False
    finally:
        restore(saved)
    row = {"unknowns": int(sim.mechanics.ndof + sim.domain.n_nodes), "iterations": its,
           **operator_sizes(sim)}
    step = timer.totals["step"]
    for lab in LABELS:
        row[lab] = 1e3 * timer.totals[lab] / its
    row["rest of the step (coupler, Python)"] = 1e3 * step / its
    row["total per iteration"] = 1e3 * (step + sum(timer.totals[lab] for lab in LABELS)) / its
    solves = row[LABELS[0]]
    row["all but linear solves"] = row["total per iteration"] - solves
    row[FLOOR_ROW], row[FLOOR_ACC_ROW] = product_floor(sim)
    return row


#: the bare sparse products of one iteration, timed right after the back-substitutions
FLOOR_ROW = "bare products after the solves (floor)"
#: Anderson's two passes over its stored columns, timed the same way
FLOOR_ACC_ROW = "bare Anderson passes after the solves (floor)"


def product_floor(sim, trials: int = 40, depth: int = 5) -> tuple[float, float]:
    """CPU ms of the sparse products one iteration cannot do without, in the cache state they meet.

    Per trial: the two back-substitutions (mechanics, flow) on the current right-hand sides, as in
    an iteration, so that they evict what they evict; then the four products an iteration needs,
    each a single ``matvec_add`` into a preallocated vector (no copy, no Python between them):
    the mechanics' right-hand side TᵀB p, σ̄ = c + S_u ũ + S_p p, and the flow's right-hand side
    −C_K σ̄. The median over ``trials``. What no code that applies these operators as stored
    sparse matrices can go below, whatever the language.

    Second value: the least an AA(``depth``) update reads, timed the same way: the inner products
    of the new residual with the ``depth`` stored residual differences (V r) and the combination of
    the ``depth`` stored differences of H (Wᵀ c), two BLAS gemv on the stacked (p, σ̄) length.
    """
    m, f = sim.mechanics, sim.flow
    _, S_u, S_p = m._stress_operators("cell")
    p = np.ascontiguousarray(m._inputs["pressure"])
    x = np.ascontiguousarray(m._x)
    rhs_m, sig, rhs_f = np.zeros(m._TtB.shape[0]), np.zeros(S_u.shape[0]), np.zeros(f._neg_C_K_free.shape[0])
    b_m = m._TtB @ p
    b_f = f._neg_C_K_free @ np.asarray(f._inputs[f._sig_in]).reshape(-1)
    n = p.size + sig.size
    rng = np.random.default_rng(0)
    V, W, r, c = rng.random((depth, n)), rng.random((depth, n)), rng.random(n), rng.random(depth)
    times, acc = [], []
    for _ in range(trials):
        m._factor.solve(b_m)
        f._factor.solve(b_f)
        t0 = time.process_time()
        matvec_add(m._TtB, p, rhs_m)
        matvec_add(S_u, x, sig)
        matvec_add(S_p, p, sig)
        matvec_add(f._neg_C_K_free, sig, rhs_f)
        times.append(time.process_time() - t0)
        m._factor.solve(b_m)
        f._factor.solve(b_f)
        t0 = time.process_time()
        V @ r
        W.T @ c
        acc.append(time.process_time() - t0)
    return 1e3 * float(np.median(times)), 1e3 * float(np.median(acc))


def operator_sizes(sim) -> dict:
    """Nonzeros of the sparse operators one iteration applies (the components' own, read-only)."""
    m, f = sim.mechanics, sim.flow
    sizes = {}
    if hasattr(m, "_stress_operators"):  # this version; earlier ones did not keep them
        _, S_u, S_p = m._stress_operators("cell")
        sizes["nonzeros: mechanics right-hand side"] = m._TtB.nnz
        sizes["nonzeros: mechanics σ̄"] = S_u.nnz + S_p.nnz
        sizes["nonzeros: flow right-hand side"] = f._neg_C_K_free.nnz
    return sizes


def median_rows(runs: list[dict]) -> dict:
    if len({r["iterations"] for r in runs}) != 1:
        raise RuntimeError("iteration counts differ between repeats")
    return {k: (runs[0][k] if k in ("unknowns", "iterations") or k.startswith("nonzeros")
                else float(np.median([r[k] for r in runs])))
            for k in runs[0]}


def write(rows: list[dict], args) -> None:
    keys = list(rows[0])
    with open(DOCS / "iteration-profile.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    args.warmup, args.steps, args.repeats = (int(rows[0][k]) for k in ("warmup", "steps", "repeats"))
    head = "| CPU ms per coupling iteration | " + " | ".join(f"{r['unknowns']:,} unknowns" for r in rows) + " |"
    lines = [
        "# One coupling iteration: where the CPU time goes",
        "",
        "Produced by `python benchmarks/iteration_profile.py`; raw numbers in `iteration-profile.csv`.",
        f"Machine: {machine()} (shared with other jobs while measured).",
        "",
        f"Mandel (P1-P1, fixed-stress + AA(5), rel. tol 1e-8), as in `step-breakdown.md`: {args.warmup} "
        f"warm-up steps, then {args.steps} profiled steps of 25 s; medians of {args.repeats} fresh runs. "
        "Every row is the exclusive CPU time (`time.process_time`) of the named methods divided by",
        "the number of coupling iterations: a nested call that has its own row (the back-substitutions",
        "inside `do_step`) is not counted in its caller's row. No factorisation happens in the profiled",
        "steps.",
        "",
        head,
        "|---|" + "---|" * len(rows),
    ]
    for k in keys:
        if k in ("unknowns", "load_start", "load_end", "warmup", "steps", "repeats"):
            continue
        if k in (FLOOR_ROW, FLOOR_ACC_ROW):
            continue  # a bound, not a share of the iteration: rendered in bounds()
        fmt = "{:,d}" if k == "iterations" or k.startswith("nonzeros") else "{:.2f}"
        name = f"**{k}**" if k in ("all but linear solves", "total per iteration") else k
        lines.append(f"| {name} | " + " | ".join(fmt.format(r[k]) for r in rows) + " |")
    lines += [
        "",
        "1-min load average of the machine (2 cores) at the start and end of each size: "
        + ", ".join(f"{r['load_start']:.1f}–{r['load_end']:.1f}" for r in rows) + ".",
        "",
        "Share of everything but the linear solves in a warm iteration: "
        + ", ".join(f"{100 * r['all but linear solves'] / r['total per iteration']:.1f} % at {r['unknowns']:,}"
                    for r in rows) + ".",
        "",
        *bounds(rows),
        "",
        *READING,
    ]
    (DOCS / "iteration-profile.md").write_text("\n".join(lines) + "\n")


def read_csv(path: Path) -> list[dict]:
    """Rows written by :func:`write`, numbers parsed."""
    with open(path, newline="") as fh:
        return [{k: (int(v) if k in ("unknowns", "iterations", "warmup", "steps", "repeats")
                     or k.startswith("nonzeros") else float(v)) for k, v in r.items()}
                for r in csv.DictReader(fh)]


#: rows that are mostly sparse mat-vecs (mechanics right-hand side and σ̄, flow right-hand side)
SPMV_ROWS = ("mechanics do_step: right-hand side, solution", "mechanics get: σ̄ (and other outputs)",
             "flow do_step: right-hand side, solution")
ACC_ROW = "acceleration (Anderson)"


def bounds(rows: list[dict]) -> list[str]:
    """Per size: the budget the 10 % target leaves (solves / 9) against what the rows take."""
    out = ["What the 10 % target leaves: everything but the solves at most solves / 9 per iteration."]
    for r in rows:
        budget = r[LABELS[0]] / 9.0
        spmv = sum(r[k] for k in SPMV_ROWS)
        nnz = sum(v for k, v in r.items() if k.startswith("nonzeros"))
        rest = r["all but linear solves"] - spmv - r[ACC_ROW]
        out.append(f"* {r['unknowns']:,} unknowns: budget {budget:.2f} ms; the three mat-vec rows take "
                   f"{spmv:.2f} ms ({nnz:,} nonzeros, {1e6 * spmv / nnz:.1f} ns each with their vector "
                   f"passes), Anderson {r[ACC_ROW]:.2f} ms, all other rows {rest:.2f} ms — "
                   + ("**met**." if r["all but linear solves"] <= budget else
                      f"**not met**, {r['all but linear solves'] - budget:.2f} ms over."))
        if FLOOR_ROW in r:
            floor, acc = r[FLOOR_ROW], r[FLOOR_ACC_ROW]
            out.append(f"  Floor, each timed right after the two back-substitutions: the four bare products "
                       f"{floor:.2f} ms ({1e6 * floor / nnz:.2f} ns per nonzero) and Anderson's two passes over "
                       f"its columns {acc:.2f} ms, together {floor + acc:.2f} ms, "
                       f"{100 * (floor + acc) / budget:.0f} % of the budget. Left for the exchange, the "
                       f"snapshots, the convergence measures and all the Python: {budget - floor - acc:.2f} ms, "
                       f"against {r['all but linear solves'] - spmv - r[ACC_ROW]:.2f} ms these take now.")
    return out


#: the reading of the measured numbers, rendered below the table (figures from runs of this script)
READING: list[str] = [
    "Reading. The back-substitutions run in CHOLMOD, so they depend on its BLAS: since 3bf473f it is",
    "Debian's OpenBLAS (`libopenblas0-serial`, `.ci/run`); on the reference BLAS before (this page at",
    "6efbb21, load 3.2–3.6) they took 16.0 / 318 ms per iteration at 1.1e5 / 1.1e6 unknowns and",
    "everything else 4.35 / 40.0 ms, a share of 21.4 % / 11.2 %. The faster solves leave the rest",
    "about where it was and raise its share. The share also depends on the load: under less load the",
    "back-substitutions speed up more than the rest (at 1.1e5 unknowns 16.0 ms against 24.5 ms under",
    "a load of 9.8 for commit 1c5a7cc), so compare versions side by side. Run alternately from",
    "1c5a7cc and from this version",
    "(`--sizes 600`, three times each, load 4.7–5.0), everything but the back-substitutions took",
    "4.87, 4.67, 4.84 ms before against 4.36, 4.16, 4.27 ms after (−11 %): the flow's rollback",
    "borrows its snapshot instead of copying it (0.25 → 0.05 ms), Anderson takes the block weights",
    "inside its inner products (1.01–1.04 → 0.93–0.97 ms). Iteration counts and results are",
    "unchanged (to rounding).",
    "",
    "Machines. The previous version of this page (commit 6f6a9b6) was measured on an Intel Xeon VM",
    "(2 cores), where a warm iteration at 1.1e5 / 1.1e6 unknowns took 11.04 / 178.12 ms of",
    "back-substitutions and 4.48 / 38.04 ms of everything else (28.9 % / 17.6 %); the table above",
    "is from an AMD EPYC VM (2 cores, 32 MiB L3), with slower back-substitutions and a faster rest.",
    "The code changed in between as well, so not all of the difference is the machine's.",
    "",
    "Why the target is out of reach at 1.1e5 unknowns, whatever the code outside the solves: the",
    "floor lines above time what an iteration cannot do without, each right after the two",
    "back-substitutions, as in an iteration. The four sparse products (the mechanics' right-hand",
    "side, σ̄ from ũ and p, the flow's right-hand side) read their CSR data once (12 bytes per",
    "nonzero, already about 1 ns per nonzero, i.e. memory-bound), and an AA(5) update must at least",
    "read its five stored residual differences and its five differences of H once each. These two",
    "alone take the whole 10 % budget at 1.1e5 unknowns, before any exchange, snapshot, convergence",
    "measure or Python. A compiled or matrix-free kernel would still read each cell's connectivity,",
    "gradients and coefficients: about 145 bytes per cell for the two mechanics products, against",
    "168 for their CSR data (12 bytes per nonzero, 14 nonzeros per cell), which does not close the",
    "gap. At 1.1e6 the floor leaves a few ms per iteration, less than the exchange (copies of the",
    "cell and node fields), snapshots, convergence measures and the coupler's vector work take now.",
    "The share falls with size (the factor's fill grows faster than the operators), so the target",
    "may hold above the sizes measured here; we have not measured there. Anderson",
    "on the pressure block alone (`--iterate pressure`, `coupling.iterate`) shortens its vectors 3×:",
    "one run at 1.1e5 unknowns (before the two changes above) gave 4.38 ms outside the solves per",
    "iteration against 5.13 ms for the stacked iterate in the same session, but 28 coupling",
    "iterations instead of 26 for these three steps (its fit sees the p residual only and its σ̄",
    "measure lags one pass), so a step costs more; it is not the default.",
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[600, 1900],
                    help="nx of the Mandel meshes (600: 1.1e5 unknowns, 1900: 1.1e6)")
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--iterate", choices=("pressure", "stacked"), default="stacked",
                    help="the coupling's fixed-point iterate (CouplingSettings.iterate)")
    ap.add_argument("--no-write", action="store_true", help="print only, leave docs/ alone")
    ap.add_argument("--render-only", action="store_true",
                    help="rewrite iteration-profile.md from the existing iteration-profile.csv, no runs")
    args = ap.parse_args()
    if args.render_only:
        write(read_csv(DOCS / "iteration-profile.csv"), args)
        return
    rows = []
    for nx in args.sizes:
        load0 = os.getloadavg()[0]
        row = median_rows([profile(nx, args.warmup, args.steps, args.iterate) for _ in range(args.repeats)])
        row["load_start"], row["load_end"] = load0, os.getloadavg()[0]  # 1-min load average
        row["warmup"], row["steps"], row["repeats"] = args.warmup, args.steps, args.repeats
        rows.append(row)
        print({k: (round(v, 3) if isinstance(v, float) else v) for k, v in row.items()}, flush=True)
    if not args.no_write:
        DOCS.mkdir(exist_ok=True)
        write(rows, args)


if __name__ == "__main__":
    main()

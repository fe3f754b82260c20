"""Pressure error against wall time on Mandel and Terzaghi, with the Pareto front.

Varied axes (issue 6):

* mesh size h and time step Δt (uniform steps);
* element pair: P1-P1, stabilised P1-P1 (``pressure_stabilisation=1``), P2-P1;
* coupling: monolithic; fixed-stress plain, Aitken, Anderson AA(5) at coupling tolerances
  1e-4 … 1e-10 (``rel_tol``, and absolute tolerances at the same fraction of p0 and load).

P2-P1 runs only with the monolithic scheme: in-process the P2 mechanics hands the flow the
cell-mean volumetric strain, so the P2-P1 *split* converges to a slightly different (less
consistent) solution than the monolithic P2-P1 with the exact ∫αp div v coupling.

Errors, each the largest over the check times:

* pressure (the primary axis, whose Pareto front is marked): the relative RMS error
  ``‖p_h − p_exact‖_L2(Ω) / (p0 |Ω|^½)``, by a 4th-order quadrature of the P1 pressure;
* displacement (second panel): Mandel's plate displacement |u_h − u|/|u|, Terzaghi's top
  settlement |w_h − w|/w(∞) (w(0⁺) = 0 for incompressible constituents).
Cost: wall time of build (assembly, factorisation) + run, the minimum over ``--repeats``
runs (the machine is shared; the minimum is the least disturbed run). Error evaluation is
not timed.

Problems:

* **Mandel** (physics.md §3.3, Mikelić–Wang–Wheeler set), undrained start, quarter
  100 m × 10 m, checks at t = 50, 100, 250, 500 (Mandel–Cryer peak), 1000 s;
* **Terzaghi** (the column of ``tests/conftest.py``: E = 1e8 Pa, ν = 0.25, 1/M = 0, α = 1,
  H = 1 m), undrained start, checks at T_v = 0.02, 0.05, 0.1, 0.2, 0.5.

Writes ``docs/accuracy-vs-cost.csv``, ``docs/accuracy-vs-cost-mandel.png`` and
``docs/accuracy-vs-cost-terzaghi.png``.

    python benchmarks/accuracy_vs_cost.py [--repeats 2] [--quick]
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import platform
import subprocess
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from skfem import Basis, ElementTriP1

from components import exact
from components.flow import FlowParams
from components.materials import PoroMaterial
from components.mechanics import Fixed, MechanicsParams, RigidPlate, Roller, Traction
from components.mesh import rectangle
from coupler import CouplingSettings, Simulation

DOCS = Path(__file__).resolve().parents[1] / "docs"

MANDEL = dict(a=100.0, b=10.0, force=6e8, lam=1.65e9, mu=2.475e9, alpha=1.0,
              biot_modulus=1 / 6.0606e-11, permeability=9.869e-14, viscosity=1e-3)
MANDEL_CHECKS = (50.0, 100.0, 250.0, 500.0, 1000.0)
TERZAGHI = dict(E=1e8, nu=0.25, alpha=1.0, biot_modulus=math.inf, permeability=1e-13, viscosity=1e-3,
                height=1.0, load=1e5)
TERZAGHI_CHECKS_TV = (0.02, 0.05, 0.1, 0.2, 0.5)

#: element label → (mechanics element, pressure_stabilisation factor)
ELEMENTS = {"P1-P1": ("P1", 0.0), "P1-P1 stab.": ("P1", 1.0), "P2-P1": ("P2", 0.0)}


@dataclass(frozen=True)
class Case:
    """One point of the sweep."""

    problem: str
    element: str
    h: float
    dt: float
    scheme: str  # "monolithic" or "fixed_stress"
    acceleration: str = "none"
    tol: float = 0.0

    @property
    def coupling_label(self) -> str:
        if self.scheme == "monolithic":
            return "monolithic"
        return f"fixed-stress {self.acceleration}"


def machine() -> str:
    """CPU model (``lscpu``), cores, Python and OS of this run."""
    out = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
    cpu = next((ln.split(":", 1)[1].strip() for ln in out.splitlines() if ln.startswith("Model name")),
               platform.processor() or "unknown CPU")
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, {platform.system()}"


# -- problems --------------------------------------------------------------------------
def _coupling(case: Case, p_scale: float, s_scale: float) -> CouplingSettings:
    if case.scheme == "monolithic":
        return CouplingSettings(scheme="monolithic")
    return CouplingSettings(scheme="fixed_stress", acceleration=case.acceleration, anderson_depth=5,
                            rel_tol=case.tol, abs_tol_pressure=case.tol * p_scale,
                            abs_tol_stress=case.tol * s_scale, max_iterations=500)


def mandel_consts() -> exact.BiotConstants:
    m = MANDEL
    return exact.BiotConstants(lam=m["lam"], mu=m["mu"], alpha=m["alpha"], biot_modulus=m["biot_modulus"],
                               permeability=m["permeability"], viscosity=m["viscosity"])


def build_mandel(case: Case) -> Simulation:
    m, consts = MANDEL, mandel_consts()
    element, stab = ELEMENTS[case.element]
    d = rectangle(m["a"], m["b"], case.h)
    mat = PoroMaterial.uniform(d.n_cells, E=consts.E, nu=consts.nu, alpha=m["alpha"],
                               biot_modulus=m["biot_modulus"], permeability=m["permeability"],
                               viscosity=m["viscosity"])
    p0 = exact.mandel_initial_pressure(a=m["a"], force=m["force"], consts=consts)
    mech = MechanicsParams(element=element, equilibrate_at_start=True, boundary_conditions=(
        Roller(boundary="left"), Roller(boundary="bottom"), RigidPlate(boundary="top", force=m["force"])))
    flow = FlowParams(drained=("right",), pressure_stabilisation=stab)
    return Simulation.build(d, mat, mech, flow, _coupling(case, p0, m["force"] / m["a"]), initial_pressure=p0)


def terzaghi_consts() -> exact.BiotConstants:
    t = TERZAGHI
    return exact.BiotConstants.from_E_nu(t["E"], t["nu"], alpha=t["alpha"], biot_modulus=t["biot_modulus"],
                                         permeability=t["permeability"], viscosity=t["viscosity"])


def build_terzaghi(case: Case) -> Simulation:
    t, consts = TERZAGHI, terzaghi_consts()
    element, stab = ELEMENTS[case.element]
    n = round(t["height"] / case.h)
    d = rectangle(t["height"] / n, t["height"], t["height"] / n)
    mat = PoroMaterial.uniform(d.n_cells, E=t["E"], nu=t["nu"], alpha=t["alpha"], biot_modulus=t["biot_modulus"],
                               permeability=t["permeability"], viscosity=t["viscosity"])
    p0 = exact.terzaghi_initial_pressure(load=t["load"], consts=consts)
    mech = MechanicsParams(element=element, equilibrate_at_start=True, boundary_conditions=(
        Fixed(boundary="bottom"), Roller(boundary="left"), Roller(boundary="right"),
        Traction(boundary="top", traction=(0.0, -t["load"]))))
    flow = FlowParams(drained=("top",), pressure_stabilisation=stab)
    return Simulation.build(d, mat, mech, flow, _coupling(case, p0, t["load"]), initial_pressure=p0)


def check_times(problem: str) -> tuple[float, ...]:
    if problem == "mandel":
        return MANDEL_CHECKS
    scale = TERZAGHI["height"] ** 2 / terzaghi_consts().c_v
    return tuple(tv * scale for tv in TERZAGHI_CHECKS_TV)


def exact_pressure(problem: str, x: np.ndarray, t: float) -> tuple[np.ndarray, float]:
    """Exact pressure at points x (2, ...) and the reference p0."""
    if problem == "mandel":
        m, c = MANDEL, mandel_consts()
        p0 = exact.mandel_initial_pressure(a=m["a"], force=m["force"], consts=c)
        return np.asarray(exact.mandel_pressure(x[0], t, a=m["a"], force=m["force"], consts=c)), p0
    tz, c = TERZAGHI, terzaghi_consts()
    p0 = exact.terzaghi_initial_pressure(load=tz["load"], consts=c)
    return np.asarray(exact.terzaghi_pressure(x[1], t, height=tz["height"], load=tz["load"], consts=c)), p0


# -- one run ---------------------------------------------------------------------------
def _displacement(sim: Simulation, problem: str) -> float:
    if problem == "mandel":
        return float(sim.field("plate_displacement_top"))
    d, u = sim.domain, sim.field("displacement")
    return float(-np.mean(u[d.boundary_nodes("top"), 1]))


def exact_displacement(problem: str, t: float) -> tuple[float, float]:
    """Exact plate displacement (Mandel) or settlement (Terzaghi) at t, and its error scale."""
    if problem == "mandel":
        m, c = MANDEL, mandel_consts()
        u = float(exact.mandel_plate_displacement(t, a=m["a"], b=m["b"], force=m["force"], consts=c))
        return u, abs(u)
    tz, c = TERZAGHI, terzaghi_consts()
    w = float(exact.terzaghi_settlement(t, height=tz["height"], load=tz["load"], consts=c))
    return w, tz["load"] * tz["height"] / c.K_v


def _run(case: Case, *, keep_fields: bool):
    build = build_mandel if case.problem == "mandel" else build_terzaghi
    checks = check_times(case.problem)
    fields = []
    t0 = time.perf_counter()
    sim = build(case)
    for tc in checks:
        n = max(1, round((tc - sim.time) / case.dt))
        sim.run(times=np.linspace(sim.time, tc, n + 1)[1:])
        if keep_fields:
            fields.append((sim.field("pressure"), _displacement(sim, case.problem)))
    wall = time.perf_counter() - t0
    return sim, wall, fields, sum(sim.iterations)


def run_case(case: Case, repeats: int) -> dict:
    """Errors, wall time (min over repeats) and work counters of one case."""
    sim, wall, fields, iters = _run(case, keep_fields=True)
    walls = [wall] + [_run(case, keep_fields=False)[1] for _ in range(repeats - 1)]
    basis = Basis(sim.domain.mesh, ElementTriP1(), intorder=4)
    x = basis.global_coordinates()
    area = float(np.sum(basis.dx))
    errs, errs_u = [], []
    for tc, (p, u) in zip(check_times(case.problem), fields, strict=True):
        p_ex, p0 = exact_pressure(case.problem, x, tc)
        p_q = np.asarray(basis.interpolate(p))
        errs.append(float(np.sqrt(np.sum((p_q - p_ex) ** 2 * basis.dx) / area)) / p0)
        u_ex, u_scale = exact_displacement(case.problem, tc)
        errs_u.append(abs(u - u_ex) / u_scale)
    steps = len(sim.reports)
    return {**asdict(case), "coupling": case.coupling_label, "error": max(errs), "error_u": max(errs_u),
            "wall_s": min(walls), "steps": steps, "iterations": iters, "iterations_per_step": iters / steps,
            "unknowns": int(sim.mechanics.ndof + sim.domain.n_nodes)}


# -- sweep -----------------------------------------------------------------------------
def sweep(quick: bool = False) -> list[Case]:
    """Monolithic grid over (element, h, Δt); the fixed-stress variants at a few grid points.

    Backward Euler's O(Δt) error dominates Δt ≥ 10 s (Mandel) and T_v-steps ≥ 0.005
    (Terzaghi) on every mesh, so the Δt axis extends down to where the mesh error shows.
    """
    tz_scale = TERZAGHI["height"] ** 2 / terzaghi_consts().c_v
    grids = {
        "mandel": dict(h=(10.0, 5.0, 2.5, 1.25), dt=(50.0, 25.0, 12.5, 6.25, 3.125, 1.5625),
                       split=[("P1-P1", 5.0, 6.25), ("P1-P1", 2.5, 1.5625), ("P1-P1 stab.", 2.5, 1.5625)]),
        "terzaghi": dict(h=(1 / 10, 1 / 20, 1 / 40, 1 / 80),
                         dt=tuple(tv * tz_scale for tv in (0.02, 0.01, 0.005, 0.0025, 0.00125, 0.000625)),
                         split=[("P1-P1", 1 / 20, 0.0025 * tz_scale), ("P1-P1", 1 / 40, 0.000625 * tz_scale),
                                ("P1-P1 stab.", 1 / 40, 0.000625 * tz_scale)]),
    }
    tols = (1e-4, 1e-6, 1e-8, 1e-10)
    if quick:
        grids = {k: dict(h=v["h"][:2], dt=v["dt"][:2], split=[("P1-P1", v["h"][0], v["dt"][0])])
                 for k, v in grids.items()}
        tols = (1e-4, 1e-8)
    cases = []
    for problem, g in grids.items():
        cases += [Case(problem, e, h, dt, "monolithic") for e in ELEMENTS for h in g["h"] for dt in g["dt"]]
        cases += [Case(problem, e, h, dt, "fixed_stress", acc, tol) for e, h, dt in g["split"]
                  for acc in ("none", "aitken", "anderson") for tol in tols]
    return cases


def pareto_mask(wall: np.ndarray, err: np.ndarray) -> np.ndarray:
    """True where no other point is both faster and more accurate (ties kept)."""
    order = np.lexsort((err, wall))
    mask = np.zeros(wall.size, dtype=bool)
    best = np.inf
    for i in order:
        if err[i] < best:
            mask[i] = True
            best = err[i]
    return mask


# -- output ----------------------------------------------------------------------------
MARKERS = {"monolithic": "o", "fixed-stress none": "s", "fixed-stress aitken": "^", "fixed-stress anderson": "D"}
COLOURS = {"P1-P1": "tab:blue", "P1-P1 stab.": "tab:orange", "P2-P1": "tab:green"}


def plot(rows: list[dict], problem: str, path: Path, subtitle: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    rs = [r for r in rows if r["problem"] == problem]
    fig, axes = plt.subplots(1, 2, figsize=(13.0, 5.6))
    for ax, key, front_key, ylabel in (
        (axes[0], "error", "pareto", "pressure: max over checks of RMS error / p0"),
        (axes[1], "error_u", "pareto_u", "displacement: max over checks of relative error"),
    ):
        for r in rs:
            mono = r["coupling"] == "monolithic"
            ax.loglog(r["wall_s"], max(r[key], 1e-12), MARKERS[r["coupling"]], color=COLOURS[r["element"]],
                      mfc=COLOURS[r["element"]] if mono else "none", ms=5 if mono else 6, alpha=0.75)
        front = sorted((r for r in rs if r[front_key]), key=lambda r: r["wall_s"])
        ax.loglog([r["wall_s"] for r in front], [max(r[key], 1e-12) for r in front], "k-", lw=1.2, zorder=0)
        for r in front:
            tol = f", tol {r['tol']:g}" if r["scheme"] != "monolithic" else ""
            ax.annotate(f"{r['element']} h={r['h']:.3g} Δt={r['dt']:.3g}{tol}", (r["wall_s"], max(r[key], 1e-12)),
                        fontsize=5.5, xytext=(4, 2), textcoords="offset points")
        ax.set_xlabel("wall time of build + run [s]")
        ax.set_ylabel(ylabel)
        ax.grid(True, which="both", alpha=0.3)
    handles = [Line2D([], [], color=c, marker="o", ls="", label=e) for e, c in COLOURS.items()]
    handles += [Line2D([], [], color="grey", marker=m, ls="", mfc="grey" if k == "monolithic" else "none",
                       label=k) for k, m in MARKERS.items()]
    handles.append(Line2D([], [], color="k", label="Pareto front (labelled)"))
    fig.legend(handles=handles, fontsize=7, loc="lower center", ncol=len(handles), frameon=False)
    fig.suptitle(f"{problem.capitalize()}: accuracy against cost — {subtitle}", fontsize=9)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2, help="timed runs per case (minimum is kept)")
    ap.add_argument("--quick", action="store_true", help="a tiny sweep, for a smoke test")
    ap.add_argument("--out", type=Path, default=DOCS)
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    rows = []
    cases = sweep(args.quick)
    for i, case in enumerate(cases, 1):
        row = run_case(case, args.repeats)
        rows.append(row)
        print(f"[{i}/{len(cases)}] {case.problem} {case.element} {row['coupling']} tol={case.tol:g} "
              f"h={case.h:.4g} dt={case.dt:.4g}: err {row['error']:.3e}, {row['wall_s']:.3f} s, "
              f"{row['iterations_per_step']:.1f} it/step", flush=True)
    for problem in ("mandel", "terzaghi"):
        idx = [i for i, r in enumerate(rows) if r["problem"] == problem]
        wall = np.array([rows[i]["wall_s"] for i in idx])
        for key, flag in (("error", "pareto"), ("error_u", "pareto_u")):
            mask = pareto_mask(wall, np.array([rows[i][key] for i in idx]))
            for i, m in zip(idx, mask, strict=True):
                rows[i][flag] = bool(m)
    mach = machine()
    fields = ["problem", "element", "coupling", "scheme", "acceleration", "tol", "h", "dt", "unknowns", "steps",
              "iterations", "iterations_per_step", "wall_s", "error", "error_u", "pareto", "pareto_u"]
    with open(args.out / "accuracy-vs-cost.csv", "w", newline="") as fh:
        fh.write(f"# machine: {mach}; repeats: {args.repeats} (min wall time kept)\n")
        w = csv.DictWriter(fh, fieldnames=fields, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{r[k]:.6g}" if isinstance(r[k], float) else r[k]) for k in fields})
    for problem in ("mandel", "terzaghi"):
        plot(rows, problem, args.out / f"accuracy-vs-cost-{problem}.png", mach)
    print(f"machine: {mach}; total {time.perf_counter() - t_start:.0f} s")


if __name__ == "__main__":
    main()

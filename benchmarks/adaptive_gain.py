"""Gain of adaptive time stepping (``[time] adaptive = true``) over fixed steps, through the runner.

Usage::

    python benchmarks/adaptive_gain.py [--only consolidation|topology] [--repeats 3] [--docs docs]
    python benchmarks/adaptive_gain.py --docs docs --merge OTHER/adaptivity.json   # only merge and render

Every run goes through ``coupler.run.run`` (the path of ``tdfrac run``) and is measured by
its steps, coupled solves (rejected adaptive steps included), coupling iterations (all
solves), wall time and CPU time (``time.process_time``), and

* **Terzaghi and Mandel** (``scenes/terzaghi.toml`` on a 0.25 m mesh, ``scenes/mandel.toml``;
  both started from the exact undrained state): the largest relative pressure error
  max|p_h − p|/p0 against ``components.exact`` over the report times (Terzaghi T_v = 0.01,
  0.02, 0.05, 0.1, 0.2, 0.5, 1; Mandel 25, 50, 100, 250, 500, 1000, 2500, 5000 s), for fixed
  runs of N steps and adaptive runs at accuracy 1e-2 … 1e-4. ``steps at equal error`` is the
  N a fixed run needs for the adaptive run's error, interpolated log-log between the fixed
  runs (backward Euler: error ∝ 1/N);
* **topology scenes** (the seed's §6.1 uniaxial and biaxial examples and the Griffith
  pressurised crack): critical pressure and damaged area at a horizon that covers the first
  nucleation and early propagation (§6.1: 1.8 h of the 24 h, with p_c at ≈ 1.5 h; Griffith:
  19.3 s, p_c at ≈ 19.15 s), for the paper's fixed steps (Δt = 24 h/200 = 432 s; Griffith
  1 s), a fixed run with 4× smaller steps, and adaptive runs.

Writes ``<docs>/adaptivity.csv`` and ``<docs>/adaptivity.json`` (merged per group, so the
two groups can be run separately) and renders ``<docs>/adaptivity.md`` from the JSON.
Timings are those of the shared 2-core machine: medians of ``--repeats`` runs for the
consolidation problems, one run for the topology scenes.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import platform
import statistics
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from components import exact  # noqa: E402
from coupler.run import load_scene, run  # noqa: E402

SCENES = ROOT / "scenes"
QUIET = ["output.figures=false", "output.checkpoint_every=0"]
ACCURACIES = ("1e-2", "1e-3", "1e-4")
TOPO_ACCURACIES = ("1e-2", "1e-3")


# ---------------------------------------------------------------------------------------
# Consolidation problems against their exact solutions
# ---------------------------------------------------------------------------------------
def _consts(scene):
    m = scene.material
    return exact.BiotConstants.from_E_nu(m.E, m.nu, alpha=m.alpha, biot_modulus=m.biot_modulus,
                                         permeability=m.permeability, viscosity=scene.fluid.viscosity)


def terzaghi_problem():
    """Scene overrides, report times and the exact pressure of the Terzaghi column."""
    base = load_scene(SCENES / "terzaghi.toml")
    c = _consts(base)
    height, load = base.domain.height, base.load.traction
    t_end = height**2 / c.c_v  # T_v = 1
    times = [tv * t_end for tv in (0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0)]
    p0 = exact.terzaghi_initial_pressure(load=load, consts=c)

    def pressure(points, t):
        return exact.terzaghi_pressure(points[:, 1], t, height=height, load=load, consts=c)

    over = ["mesh.size=0.25 m", f"initial.pressure={p0!r}", "mechanics.equilibrate_at_start=true",
            f"time.end={t_end!r}", "coupling.rel_tol=1e-10", "output.fields=['pressure']"]
    return {"name": "terzaghi", "path": SCENES / "terzaghi.toml", "overrides": over, "times": times,
            "t_end": t_end, "p0": p0, "pressure": pressure, "fixed_n": (100, 200, 400, 800, 1600)}


def mandel_problem():
    """Scene overrides, report times and the exact pressure of Mandel's quarter slab."""
    base = load_scene(SCENES / "mandel.toml")
    c = _consts(base)
    a, force = base.domain.width, base.load.force
    p0 = exact.mandel_initial_pressure(a=a, force=force, consts=c)
    times = [25.0, 50.0, 100.0, 250.0, 500.0, 1000.0, 2500.0, 5000.0]

    def pressure(points, t):
        return exact.mandel_pressure(points[:, 0], t, a=a, force=force, consts=c)

    over = [f"initial.pressure={p0!r}", "mechanics.equilibrate_at_start=true", "coupling.rel_tol=1e-10",
            "output.fields=['pressure']", "output.vtu=true"]
    return {"name": "mandel", "path": SCENES / "mandel.toml", "overrides": over, "times": times,
            "t_end": 5000.0, "p0": p0, "pressure": pressure, "fixed_n": (200, 400, 800, 1600)}


def _vtu_records(out: Path) -> list[tuple[float, str]]:
    return [(float(d.get("timestep")), d.get("file")) for d in ET.parse(out / "fields.pvd").getroot().iter("DataSet")]


def _max_error(out: Path, prob) -> float:
    import meshio

    worst = 0.0
    for t, rel in _vtu_records(out):
        if any(math.isclose(t, x, rel_tol=1e-9) for x in prob["times"]):
            m = meshio.read(out / rel)
            err = np.max(np.abs(m.point_data["pressure"] - prob["pressure"](m.points, t))) / prob["p0"]
            worst = max(worst, float(err))
    return worst


def _timed_run(scene, out: Path, repeats: int) -> tuple[dict, float, float]:
    walls, cpus, summary = [], [], None
    for i in range(repeats):
        d = out / f"r{i}"
        w, c = time.perf_counter(), time.process_time()
        summary = run(scene, d).summary
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return summary, statistics.median(walls), statistics.median(cpus)


def _row(problem: str, setting: str, summary: dict, wall: float, cpu: float, **extra) -> dict:
    a = summary.get("adaptive", {})
    return {"problem": problem, "setting": setting, "steps": summary["steps"], "solves": summary["solves"],
            "rejected": a.get("rejected_error", 0) + a.get("rejected_event", 0),
            "coupling_iterations": summary["coupling_iterations_all"], "wall_s": round(wall, 3),
            "cpu_s": round(cpu, 3), "dt_min_s": a.get("dt_min_s"), "dt_max_s": a.get("dt_max_s"), **extra}


def consolidation(prob, repeats: int, tmp: Path) -> list[dict]:
    """Fixed runs of N steps (output on the report times) and adaptive runs at each accuracy."""
    rows = []
    for n in prob["fixed_n"]:
        every = n // 100 if prob["name"] == "terzaghi" else n // 200  # every report time is an output
        over = [*prob["overrides"], *QUIET, f"time.steps={n}", f"output.every={max(every, 1)}"]
        scene = load_scene(prob["path"], over)
        s, wall, cpu = _timed_run(scene, tmp / f"{prob['name']}_fixed{n}", repeats)
        rows.append(_row(prob["name"], f"fixed N = {n}", s, wall, cpu,
                         max_error=_max_error(tmp / f"{prob['name']}_fixed{n}" / "r0", prob)))
    for acc in ACCURACIES:
        over = [*prob["overrides"], *QUIET, "time.adaptive=true", f"time.accuracy={acc}", "time.steps=10000",
                f"output.figure_times={[float(t) for t in prob['times']]}", "output.every=1000000"]
        scene = load_scene(prob["path"], over)
        s, wall, cpu = _timed_run(scene, tmp / f"{prob['name']}_ada{acc}", repeats)
        err = _max_error(tmp / f"{prob['name']}_ada{acc}" / "r0", prob)
        rows.append(_row(prob["name"], f"adaptive {acc}", s, wall, cpu, max_error=err,
                         steps_at_equal_error=_equal_error_steps(rows, prob["name"], err)))
    return rows


def _equal_error_steps(rows: list[dict], problem: str, err: float) -> float | None:
    """N of a fixed run with error ``err``: log-log interpolation (or extrapolation at slope −1)."""
    fixed = sorted((r["steps"], r["max_error"]) for r in rows if r["problem"] == problem
                   and r["setting"].startswith("fixed"))
    ns, es = np.log([f[0] for f in fixed]), np.log([f[1] for f in fixed])
    le = math.log(err)
    if es[-1] <= le <= es[0]:
        return float(np.exp(np.interp(le, es[::-1], ns[::-1])))
    k = 0 if le > es[0] else -1  # beyond the fixed runs: error ∝ 1/N
    return float(np.exp(ns[k] + (es[k] - le)))


# ---------------------------------------------------------------------------------------
# Topology scenes: critical pressure and damage
# ---------------------------------------------------------------------------------------
TOPOLOGY = {
    "insitu_uniaxial": {"horizon": 1.8 * 3600, "dt": 432.0},
    "pressurized_crack": {"horizon": 19.3, "dt": 1.0},
    "insitu_biaxial": {"horizon": 1.8 * 3600, "dt": 432.0},
}


def topology(name: str, tmp: Path, save=None, only: str | None = None) -> list[dict]:
    spec = TOPOLOGY[name]
    horizon, dt = spec["horizon"], spec["dt"]
    base = [*QUIET, "output.vtu=false", f"time.end={horizon!r}"]
    settings = [("fixed paper Δt", [f"time.steps={round(horizon / dt)}"]),
                ("fixed paper Δt/4", [f"time.steps={round(4 * horizon / dt)}"])]
    first = f"time.steps={round(horizon / dt)}"  # the adaptive runs start with the paper's step
    settings += [(f"adaptive {acc}", ["time.adaptive=true", f"time.accuracy={acc}", first]) for acc in TOPO_ACCURACIES]
    rows = []
    for label, over in settings:
        if only is not None and not label.startswith(only):
            continue
        scene = load_scene(SCENES / f"{name}.toml", [*base, *over])
        out = tmp / f"{name}_{len(rows)}"
        s, wall, cpu = _timed_run(scene, out, 1)
        topo = s.get("topology", {})
        rows.append(_row(name, label, s, wall, cpu, horizon_s=horizon,
                         critical_pressure_Pa=s["critical_pressure_Pa"], nucleation_time_s=s["nucleation_time_s"],
                         damaged_area_m2=s["damaged_area_m2"], events=s["events"],
                         refinements=topo.get("refinements"), cells=topo.get("mesh_cells"),
                         event_dt_s=s.get("adaptive", {}).get("settings", {}).get("event_dt")))
        print(rows[-1], flush=True)
        if save is not None:
            save(rows)
    return rows


# ---------------------------------------------------------------------------------------
# Outputs
# ---------------------------------------------------------------------------------------
COLUMNS = ("problem", "setting", "steps", "solves", "rejected", "coupling_iterations", "wall_s", "cpu_s",
           "max_error", "steps_at_equal_error", "critical_pressure_Pa", "damaged_area_m2", "events",
           "nucleation_time_s", "dt_min_s", "dt_max_s", "event_dt_s", "horizon_s", "refinements", "cells")


def machine() -> str:
    import os

    return f"{platform.machine()}, {os.cpu_count()} cores (shared), Python {platform.python_version()}"


def write_csv(rows: list[dict], path: Path) -> None:
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k) for k in COLUMNS})


def _fmt(x, nd=3) -> str:
    if x is None:
        return "—"
    if isinstance(x, float):
        return f"{x:.{nd}g}"
    return str(x)


def consolidation_table(rows: list[dict], problem: str) -> str:
    head = ("| setting | steps | solves (rejected) | coupling iterations | wall [s] | CPU [s] | max error / p0 "
            "| fixed steps at equal error |\n|---|---|---|---|---|---|---|---|\n")
    lines = [f"| {r['setting']} | {r['steps']} | {r['solves']} ({r['rejected']}) | {r['coupling_iterations']} | "
             f"{_fmt(r['wall_s'])} | {_fmt(r['cpu_s'])} | {_fmt(r['max_error'])} | "
             f"{_fmt(r.get('steps_at_equal_error'), 3)} |" for r in rows if r["problem"] == problem]
    return head + "\n".join(lines)


def topology_table(rows: list[dict], problem: str) -> str:
    head = ("| setting | steps | solves (rejected) | smallest / largest Δt [s] | wall [s] | CPU [s] | p_c [MPa] "
            "| damaged area [m²] | events |\n|---|---|---|---|---|---|---|---|---|\n")
    lines = []
    for r in rows:
        if r["problem"] != problem:
            continue
        pc = None if r["critical_pressure_Pa"] is None else r["critical_pressure_Pa"] / 1e6
        dts = "—" if r["dt_min_s"] is None else f"{r['dt_min_s']:.3g} / {r['dt_max_s']:.3g}"
        label = (f"fixed Δt = {r['horizon_s'] / r['steps']:.4g} s" if r["setting"].startswith("fixed")
                 else f"{r['setting']} (event_dt = {_fmt(r.get('event_dt_s'))} s)")
        lines.append(f"| {label} | {r['steps']} | {r['solves']} ({r['rejected']}) | {dts} | "
                     f"{_fmt(r['wall_s'])} | {_fmt(r['cpu_s'])} | {_fmt(pc, 5)} | {_fmt(r['damaged_area_m2'], 4)} | "
                     f"{r['events']} |")
    return head + "\n".join(lines)


def render(data: dict, path: Path) -> None:
    rows = data["rows"]
    parts = [DOC_HEAD.format(machine=data.get("machine", "?"))]
    for p in ("terzaghi", "mandel"):
        if any(r["problem"] == p for r in rows):
            parts.append(f"### {p.capitalize()}\n\n{consolidation_table(rows, p)}\n")
    parts.append(TOPO_HEAD)
    for p in TOPOLOGY:
        if any(r["problem"] == p for r in rows):
            parts.append(f"### {p}\n\n{topology_table(rows, p)}\n")
    parts.append(reading(rows))
    path.write_text("\n".join(parts))


def _fixed_cost_at(rows: list[dict], problem: str, err: float, key: str) -> float:
    """``key`` (cpu_s, coupling_iterations) of a fixed run with error ``err``, log-log interpolated."""
    fixed = sorted((r["max_error"], r[key]) for r in rows
                   if r["problem"] == problem and r["setting"].startswith("fixed"))
    es, cs = np.log([f[0] for f in fixed]), np.log([f[1] for f in fixed])
    if np.log(err) < es[0]:  # more accurate than every fixed run: cost ∝ 1/error beyond the finest
        return float(np.exp(cs[0] + es[0] - np.log(err)))
    return float(np.exp(np.interp(np.log(err), es, cs)))


def consolidation_reading(rows: list[dict], problem: str) -> list[str]:
    out = []
    for r in rows:
        if r["problem"] != problem or not r["setting"].startswith("adaptive"):
            continue
        n_eq = r["steps_at_equal_error"]
        finest = min(x["max_error"] for x in rows if x["problem"] == problem and x["setting"].startswith("fixed"))
        beyond = " (extrapolated past the finest fixed run at error ∝ 1/N: a lower bound if a mesh error floor is near)"
        cpu_eq = _fixed_cost_at(rows, problem, r["max_error"], "cpu_s")
        it_eq = _fixed_cost_at(rows, problem, r["max_error"], "coupling_iterations")
        out.append(f"* {problem}, accuracy {r['setting'].split()[-1]}: error {100 * r['max_error']:.2g} % of p0 with "
                   f"{r['solves']} solves and {r['coupling_iterations']} coupling iterations; uniform steps need "
                   f"≈ {n_eq:.0f} steps ({n_eq / r['solves']:.1f}× the solves), ≈ {it_eq:.0f} iterations "
                   f"({it_eq / r['coupling_iterations']:.1f}×) and ≈ {cpu_eq:.2g} s CPU "
                   f"({cpu_eq / r['cpu_s']:.1f}× the {r['cpu_s']:.2g} s) for the same error"
                   f"{beyond if r['max_error'] < finest else ''}.")
    return out


def topology_reading(rows: list[dict], problem: str) -> list[str]:
    mine = [r for r in rows if r["problem"] == problem]
    ref = next((r for r in mine if r["setting"] == "fixed paper Δt/4"), None)
    out = []
    for r in mine:
        if ref is None or r is ref or r["critical_pressure_Pa"] is None or ref["critical_pressure_Pa"] is None:
            continue
        dpc = r["critical_pressure_Pa"] / ref["critical_pressure_Pa"] - 1
        da = r["damaged_area_m2"] / ref["damaged_area_m2"] - 1
        label = r["setting"] if r["setting"].startswith("adaptive") else "fixed paper Δt"
        out.append(f"* {problem}, {label}: p_c {100 * dpc:+.2g} % and damaged area {100 * da:+.2g} % from the "
                   f"Δt/4 run, with {r['solves']} solves against {ref['solves']} and {r['cpu_s']:.3g} s CPU against "
                   f"{ref['cpu_s']:.3g} s.")
    return out


def reading(rows: list[dict]) -> str:
    lines = ["## Reading", "", "Computed from the tables above by the script:", ""]
    for p in ("terzaghi", "mandel"):
        lines += consolidation_reading(rows, p)
    lines.append("")
    for p in TOPOLOGY:
        lines += topology_reading(rows, p)
    return "\n".join(lines) + "\n" + DOC_READING


DOC_HEAD = """# Adaptive time stepping: what it gains

Generated by `benchmarks/adaptive_gain.py` (machine: {machine}; timings are medians of the
repeats for Terzaghi and Mandel, one run for the topology scenes; the machine is shared by
six engineers, so walls are noisy and CPU times are given beside them). Every run is
`coupler.run.run`, the path of `tdfrac run`. Table data: `adaptivity.csv`, `adaptivity.json`.

## The scene keys

```toml
[time]
end = "24 h"
steps = 200            # fixed: the number of steps; adaptive: end/steps is the first step
adaptive = true
accuracy = 1e-3        # accepted local error per step, relative to pressure_scale
# dt_min, dt_max, event_dt, pressure_scale, coupling_fraction: see README (scene format)
```

`accuracy` chooses everything: the step-size control (a step is accepted when the
backward-Euler estimate `e = Δt/(Δt+Δt₋₁)·‖p − p*‖∞/p_ref` is ≤ accuracy, and the next step
is `Δt·min(2, max(0.2, 0.9·√(accuracy/e)))`); the coupling tolerance of every step,
`rel_tol = max(coupling.rel_tol, 0.1·min(accuracy, ê))` with `ê` the local error predicted
for that step; and the step `event_dt = accuracy·p_ref/|rate|` that crosses the first
nucleation (the time in which the ramp moves p̄ by accuracy·p_ref, the p_c resolution the
accuracy asks for). A step that crosses the first nucleation with Δt > event_dt is rolled back
with the topology controller and retaken so that it ends half an event step before the
onset the controller located inside the step; the onset is then crossed by event_dt; after
every event the next step is max(event_dt, Δt/4) and the error estimate restarts, so steps
that each have an event (propagation) are event_dt.

## Consolidation against the exact solutions

Terzaghi (0.25 m mesh, 40 elements over the 10 m column, T_v ≤ 1) and Mandel (the shipped
2 m mesh, t ≤ 5000 s), both from the exact undrained state, fixed-stress with Anderson
AA(5); the error is max|p_h − p_exact|/p0 over all nodes and report times (the same report
times for every run). `accuracy` is a *local* target: the global error of a first-order
method under local error control grows like √accuracy (the number of steps grows like
1/√accuracy and their errors add up), as the tables show.
"""

TOPO_HEAD = """## Topology scenes: critical pressure and damage

The full 200-step runs are being sped up separately, so these use a horizon that covers the
first nucleation and early propagation: 1.8 h of the seed's §6.1 examples (p_c at ≈ 1.5 h)
and 19.3 s of the Griffith scene (p_c at ≈ 19.15 s). The paper's setting is Δt = 24 h/200 =
432 s (Griffith: 1 s). The adaptive runs' pressure scale is |p̄(horizon)| (the ramp has not
reached its 8 MPa cap), which sets their event_dt; the controller locates p_c *inside* a step from the quadratic
dependence of D_T on the load, so the fixed p_c is already much better than r·Δt. The §6.2
stratified cases are left out: they nucleate at 0.73 h and then cost 100–900 s per step
(docs/paper-reproduction.md), more than this benchmark's budget on the shared machine.
The fault is the stadium of `fault.shape` for the mesh, the damaged band and the
controller alike (one definition since this change; before it the runner's initial damage
was the rectangle, which is what docs/paper-reproduction.md's p_c values were computed with).
The reference for "equal p_c and damage" is the fixed run with a quarter of the paper's step.
"""

DOC_READING = """
What to pick:

* **Consolidation, diffusion-dominated runs** (no topology): `adaptive = true` pays at
  every accuracy (bullets above), because the solution's time scale changes over the run
  (fast early transients, slow late decay) and uniform steps must be as small as the
  earliest ones. `accuracy` is a *local* target: on Terzaghi, 1e-2, 1e-3 and 1e-4 give
  global errors of about 2.5 %, 1 % and 0.3 % of p0 (the tables). The coupling tolerance
  follows the accuracy, so the split also iterates fewer times per step than at the fixed
  1e-10 (iterations per solve in the tables); where the mesh error dominates (Mandel on the
  shipped 2 m mesh, ≈ 1.3 %), accuracies tighter than 1e-3 buy almost nothing.
* **Topology scenes** (bullets above): the controller locates p_c *inside* a step, so
  p_c hardly depends on the steps — every setting agrees to a fraction of a per cent —
  while the damaged area at the horizon does: on the §6.1 uniaxial scene it grows as the
  steps shrink (fixed 432 s, fixed 108 s, adaptive 1e-2, adaptive 1e-3: see the table), so
  even the Δt/4 run is not converged in damage, and the adaptive 1e-2 run (28 solves) is
  closer to the finest run than Δt/4 (60 solves). The cost is in the nucleations (a
  mechanics re-solve each) and the refinements, not in the coupled solves, so fewer solves
  do not mean less CPU here: a step that crosses the first nucleation is computed twice
  (once to locate the onset, then again after the rollback), a rejected propagation step
  repeats its nucleations, and at 1e-3 the event_dt of 6.5 s makes the propagation cost
  283 solves. What to pick: for p_c alone, fixed paper steps (the cheapest); for damage
  during early propagation, `adaptive = true` at `accuracy = 1e-2`, which gets closest to
  the finest run for fewer solves than Δt/4 but 1.4× its CPU in this implementation;
  1e-3 only to check convergence. The lever for a real gain is a controller query "would
  this state nucleate?" that does not nucleate, so that the onset can be found without the
  discarded nucleation pass.
* The Griffith scene (41 k cells) is the extreme case: nearly all of its cost is the
  nucleation step and its refinement, so adaptive steps cost 3–6× the CPU at equal p_c;
  its damage after p_c is not comparable between step sizes because the scene caps the
  nucleations per step (`max_inner_iterations = 10`), so smaller steps grow more crack.
"""


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=("consolidation", "topology"), default=None)
    ap.add_argument("--topology", nargs="*", default=list(TOPOLOGY), help="topology scenes to run")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--settings", choices=("fixed", "adaptive"), default=None,
                    help="topology scenes: run only the fixed or only the adaptive settings")
    ap.add_argument("--docs", type=Path, default=ROOT / "docs")
    ap.add_argument("--merge", type=Path, nargs="*", default=[],
                    help="adaptivity.json files of separate runs (e.g. --only topology elsewhere) to merge in")
    args = ap.parse_args(argv)
    jpath = args.docs / "adaptivity.json"
    data = json.loads(jpath.read_text()) if jpath.exists() else {"rows": []}
    def save(rows: list[dict]) -> None:
        """Merge finished rows (per problem) and rewrite the JSON, CSV and Markdown."""
        done = {(r["problem"], r["setting"]) for r in rows}
        data["rows"] = [r for r in data["rows"] if (r["problem"], r["setting"]) not in done] + rows
        order = ["terzaghi", "mandel", *TOPOLOGY]
        data["rows"].sort(key=lambda r: order.index(r["problem"]))
        data["machine"] = machine()
        jpath.write_text(json.dumps(data, indent=1) + "\n")
        write_csv(data["rows"], args.docs / "adaptivity.csv")
        render(data, args.docs / "adaptivity.md")

    for other in args.merge:
        rows = json.loads(other.read_text())["rows"]
        save(rows)
    if args.merge:
        return
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        if args.only in (None, "consolidation"):
            for prob in (terzaghi_problem(), mandel_problem()):
                save(consolidation(prob, args.repeats, tmp))
                print(f"{prob['name']} done", flush=True)
        if args.only in (None, "topology"):
            for name in args.topology:
                topology(name, tmp, save, args.settings)


if __name__ == "__main__":
    main()

"""Gain of adaptive time stepping (``[time] adaptive = true``) over fixed steps, through the runner.

Usage::

    python benchmarks/adaptive_gain.py [--only consolidation|topology] [--repeats 3] [--docs docs]
    python benchmarks/adaptive_gain.py --docs docs --merge OTHER/adaptivity.json   # only merge and render
    python benchmarks/adaptive_gain.py --only topology --topology insitu_uniaxial --accuracies 1e-2 3e-2
    python benchmarks/adaptive_gain.py --docs docs --fresh --merge A/adaptivity.json B/adaptivity.json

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
* **topology scenes** (the seed's §6.1 uniaxial and biaxial examples, §6.2 stratified case 1
  and the Griffith pressurised crack): critical pressure, nucleated area and the CPU time to
  the first nucleation and in all, at a horizon that covers the first nucleation and early
  propagation (§6.1: 1.8 h of the 24 h, with p_c at ≈ 1.5 h; §6.2: 60 paper steps, first
  nucleation in step 58; Griffith: 19.3 s, p_c at ≈ 19.15 s), for the paper's fixed steps
  (Δt = 24 h/200 = 432 s; Griffith 1 s) divided by 1, 4 and 16 (``--divisors``; §6.2: 1 and
  4), and adaptive runs (``--accuracies``). The finest fixed run is the reference.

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
TOPO_ACCURACIES = ("1e-2",)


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


def _timed_run(scene, out: Path, repeats: int, trace: list | None = None) -> tuple[dict, float, float]:
    """Median wall and CPU time of ``repeats`` runs; ``trace`` gets (t, CPU so far) per step of the last."""
    walls, cpus, summary = [], [], None
    for i in range(repeats):
        d = out / f"r{i}"
        w, c = time.perf_counter(), time.process_time()
        if trace is not None:
            trace.clear()
        progress = None if trace is None else (lambda p, c=c: trace.append((p.time, time.process_time() - c)))
        summary = run(scene, d, progress=progress).summary
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return summary, statistics.median(walls), statistics.median(cpus)


def _row(problem: str, setting: str, summary: dict, wall: float, cpu: float, **extra) -> dict:
    a = summary.get("adaptive", {})
    return {"problem": problem, "setting": setting, "steps": summary["steps"], "solves": summary["solves"],
            "rejected": a.get("rejected_error", 0) + a.get("rejected_event", 0),
            "coupling_iterations": summary["coupling_iterations_all"], "wall_s": round(wall, 3),
            "cpu_s": round(cpu, 3), "dt_min_s": a.get("dt_min_s"), "dt_max_s": a.get("dt_max_s"),
            "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), **extra}


def merge_rows(stored: list[dict], incoming: list[dict]) -> list[dict]:
    """``stored`` with ``incoming`` rows replacing those of the same (problem, setting), unless the
    stored one finished later (``finished_utc``; a row without it counts as older than any with
    it): a run directory that began as a copy of docs/ carries the stored rows of other settings,
    and merging it must not put them back over newer ones.

    >>> old = {"problem": "p", "setting": "s", "cpu_s": 1.0}
    >>> new = {"problem": "p", "setting": "s", "cpu_s": 2.0, "finished_utc": "2026-12-13T23:00:00Z"}
    >>> [r["cpu_s"] for r in merge_rows([old], [new])], [r["cpu_s"] for r in merge_rows([new], [old])]
    ([2.0], [2.0])
    """
    def key(r: dict) -> tuple[str, str]:
        return r["problem"], r["setting"]

    have = {key(r): r for r in stored}
    take = [r for r in incoming
            if key(r) not in have or r.get("finished_utc", "") >= have[key(r)].get("finished_utc", "")]
    done = {key(r) for r in take}
    return [r for r in stored if key(r) not in done] + take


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
    # §6.2 case 1 (open-crack D_T of topology/contact.py): the first nucleation is inside the
    # paper's step 58 (6.88–6.96 h); 2 steps more (Δt/16 would be 960 steps: Δt/4 is the reference)
    "stratified_case1": {"horizon": 60 * 432.0, "dt": 432.0, "divisors": (1, 4)},
}
#: fixed step divisors (1: the paper's step; the largest is the reference for p_c and damage)
FIXED_DIVISORS = (1, 4, 16)


def topology_settings(horizon: float, dt: float, divisors, accuracies) -> list[tuple[str, list[str]]]:
    """(label, overrides) of the fixed runs (paper Δt / k) and the adaptive runs."""
    out = [("fixed paper Δt" if k == 1 else f"fixed paper Δt/{k}", [f"time.steps={round(k * horizon / dt)}"])
           for k in divisors]
    first = f"time.steps={round(horizon / dt)}"  # the adaptive runs start with the paper's step
    return out + [(f"adaptive {acc}", ["time.adaptive=true", f"time.accuracy={acc}", first]) for acc in accuracies]


def _cpu_to(trace: list, t: float | None) -> float | None:
    """CPU time [s] at the end of the first step that reached ``t`` (the first nucleation)."""
    if t is None:
        return None
    return next((c for tt, c in trace if tt >= t - 1e-9), None)


def topology(name: str, tmp: Path, save=None, only: str | None = None, divisors=FIXED_DIVISORS,
             accuracies=TOPO_ACCURACIES) -> list[dict]:
    spec = TOPOLOGY[name]
    horizon, dt = spec["horizon"], spec["dt"]
    base = [*QUIET, "output.vtu=false", f"time.end={horizon!r}"]
    rows = []
    divisors = [k for k in divisors if k in spec.get("divisors", divisors)]
    for label, over in topology_settings(horizon, dt, divisors, accuracies):
        if only is not None and not label.startswith(only):
            continue
        scene = load_scene(SCENES / f"{name}.toml", [*base, *over])
        out = tmp / f"{name}_{len(rows)}"
        trace: list = []
        s, wall, cpu = _timed_run(scene, out, 1, trace)
        topo = s.get("topology", {})
        rows.append(_row(name, label, s, wall, cpu, horizon_s=horizon,
                         critical_pressure_Pa=s["critical_pressure_Pa"], nucleation_time_s=s["nucleation_time_s"],
                         damaged_area_m2=s["damaged_area_m2"], events=s["events"],
                         refinements=topo.get("refinements"), cells=topo.get("mesh_cells"),
                         cpu_to_nucleation_s=_cpu_to(trace, s["nucleation_time_s"]),
                         event_dt_s=s.get("adaptive", {}).get("settings", {}).get("event_dt"),
                         damage_history=[(h["time_s"], h["damaged_length_m"]) for h in topo.get("mesh_history", [])]))
        print({k: v for k, v in rows[-1].items() if k != "damage_history"}, flush=True)
        if save is not None:
            save(rows)
    return rows


# ---------------------------------------------------------------------------------------
# Outputs
# ---------------------------------------------------------------------------------------
COLUMNS = ("problem", "setting", "steps", "solves", "rejected", "coupling_iterations", "wall_s", "cpu_s",
           "max_error", "steps_at_equal_error", "critical_pressure_Pa", "damaged_area_m2", "nucleated_area_m2",
           "events", "nucleation_time_s", "cpu_to_nucleation_s", "dt_min_s", "dt_max_s", "event_dt_s", "horizon_s",
           "refinements", "cells")


def machine() -> str:
    import os

    try:
        import sksparse  # noqa: F401

        solver = "CHOLMOD (scikit-sparse) for the SPD mechanics solves"
    except ImportError:
        solver = "SuperLU only"
    return f"{platform.machine()}, {os.cpu_count()} cores (shared), Python {platform.python_version()}, {solver}"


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


def _nucleated(r: dict) -> float | None:
    """|ω \\ ω0| at the horizon [m²]: the damaged area less the initial fault (from the damage history)."""
    if "nucleated_area_m2" in r:
        return r["nucleated_area_m2"]
    hist = r.get("damage_history") or []
    if r.get("damaged_area_m2") is None or not hist or not hist[-1][1]:
        return None
    return r["damaged_area_m2"] * (1 - hist[0][1] / hist[-1][1])


def topology_table(rows: list[dict], problem: str) -> str:
    head = ("| setting | steps | solves (rejected) | smallest / largest Δt [s] | CPU to p_c [s] | CPU [s] "
            "| wall [s] | p_c [MPa] | nucleated area [m²] | events | refinements |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|\n")
    lines = []
    for r in rows:
        if r["problem"] != problem:
            continue
        pc = None if r["critical_pressure_Pa"] is None else r["critical_pressure_Pa"] / 1e6
        dts = "—" if r["dt_min_s"] is None else f"{r['dt_min_s']:.3g} / {r['dt_max_s']:.3g}"
        label = (f"fixed Δt = {r['horizon_s'] / r['steps']:.4g} s" if r["setting"].startswith("fixed")
                 else f"{r['setting']} (event_dt = {_fmt(r.get('event_dt_s'))} s)")
        lines.append(f"| {label} | {r['steps']} | {r['solves']} ({r['rejected']}) | {dts} | "
                     f"{_fmt(r.get('cpu_to_nucleation_s'))} | {_fmt(r['cpu_s'])} | {_fmt(r['wall_s'])} | "
                     f"{_fmt(pc, 5)} | "
                     f"{_fmt(_nucleated(r), 4)} | {r['events']} | {_fmt(r.get('refinements'))} |")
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


def _reference(mine: list[dict]) -> dict | None:
    """The fixed run with the smallest step: the reference for p_c and damage."""
    fixed = [r for r in mine if r["setting"].startswith("fixed")]
    return min(fixed, key=lambda r: r["horizon_s"] / r["steps"], default=None)


def topology_reading(rows: list[dict], problem: str) -> list[str]:
    """p_c and nucleated area against the finest fixed run, with the solves and CPU they cost."""
    mine = [r for r in rows if r["problem"] == problem]
    ref = _reference(mine)
    if ref is None or ref["critical_pressure_Pa"] is None or not _nucleated(ref):
        return []
    dt_ref = ref["horizon_s"] / ref["steps"]
    out = []
    for r in mine:
        if r is ref or r["critical_pressure_Pa"] is None or _nucleated(r) is None:
            continue
        dpc = r["critical_pressure_Pa"] / ref["critical_pressure_Pa"] - 1
        da = _nucleated(r) / _nucleated(ref) - 1
        label = r["setting"] if r["setting"].startswith("adaptive") else \
            f"fixed Δt = {r['horizon_s'] / r['steps']:.4g} s"
        out.append(f"* {problem}, {label}: p_c {100 * dpc:+.2g} % and nucleated area {100 * da:+.2g} % from the "
                   f"Δt = {dt_ref:.4g} s run, with {r['solves']} solves against {ref['solves']}, "
                   f"{_fmt(r.get('cpu_to_nucleation_s'))} s CPU to p_c against "
                   f"{_fmt(ref.get('cpu_to_nucleation_s'))} s "
                   f"and {r['cpu_s']:.3g} s CPU in all against {ref['cpu_s']:.3g} s.")
    return out


def equal_damage_reading(rows: list[dict], problem: str) -> list[str]:
    """Each adaptive run against the fixed run closest to it in nucleated area: solves and CPU."""
    mine = [r for r in rows if r["problem"] == problem and _nucleated(r)]
    fixed = [r for r in mine if r["setting"].startswith("fixed")]
    out = []
    for r in mine:
        if not r["setting"].startswith("adaptive") or not fixed:
            continue
        f = min(fixed, key=lambda x: abs(_nucleated(x) / _nucleated(r) - 1))
        da = _nucleated(r) / _nucleated(f) - 1
        out.append(f"* {problem}, {r['setting']} against the fixed run closest in damage (Δt = "
                   f"{f['horizon_s'] / f['steps']:.4g} s, nucleated area {100 * da:+.2g} %, "
                   f"p_c {100 * (r['critical_pressure_Pa'] / f['critical_pressure_Pa'] - 1):+.2g} %): "
                   f"solves fixed/adaptive {f['solves'] / r['solves']:.1f}, CPU fixed/adaptive "
                   f"{f['cpu_s'] / r['cpu_s']:.2f} ({f['cpu_s']:.3g} s against {r['cpu_s']:.3g} s); CPU to p_c "
                   f"{_fmt(f.get('cpu_to_nucleation_s'))} s against {_fmt(r.get('cpu_to_nucleation_s'))} s.")
    return out


def reading(rows: list[dict]) -> str:
    lines = ["## Reading", "", "Computed from the tables above by the script:", ""]
    for p in ("terzaghi", "mandel"):
        lines += consolidation_reading(rows, p)
    lines.append("")
    for p in TOPOLOGY:
        lines += topology_reading(rows, p)
    lines += ["", "At equal damage (a ratio fixed/adaptive above 1 is a gain of the adaptive run):", ""]
    for p in TOPOLOGY:
        lines += equal_damage_reading(rows, p)
    return "\n".join(lines) + "\n" + DOC_READING


DOC_HEAD = """# Adaptive time stepping: what it gains

Generated by `benchmarks/adaptive_gain.py` (machine: {machine}; timings are medians of the
repeats for Terzaghi and Mandel, one run for the topology scenes; the machine is shared by
four engineers, so walls are noisy and CPU times, `time.process_time()`, are given beside them). Every run is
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
accuracy asks for). Before the first nucleation, a step larger than event_dt asks the
controller's read-only `nucleation_forecast()` whether it would nucleate (D_T F on the
step's end state with the controller's gates, against the nucleation area) and where inside
the step the onset lies (the quadratic dependence of D_T on the load); if the step overshoots
the onset by more than event_dt it is rolled back *before* anything nucleates and retaken to
end event_dt/2 after the onset. A step that has nucleated is kept, and a step rejected for its
time error is rejected before the controller runs, so no nucleation (with its re-solve and
refinement) is ever computed twice. After every event the next step is max(event_dt, Δt/4)
and the error estimate restarts, so steps that each have an event (propagation) are
event_dt; between events the error estimate lets them grow.

## Consolidation against the exact solutions

Terzaghi (0.25 m mesh, 40 elements over the 10 m column, T_v ≤ 1) and Mandel (the shipped
2 m mesh, t ≤ 5000 s), both from the exact undrained state, fixed-stress with Anderson
AA(5); the error is max|p_h − p_exact|/p0 over all nodes and report times (the same report
times for every run). `accuracy` is a *local* target: the global error of a first-order
method under local error control grows like √accuracy (the number of steps grows like
1/√accuracy and their errors add up), as the tables show.
"""

TOPO_HEAD = """## Topology scenes: critical pressure and damage

Horizons that cover the first nucleation and early propagation: 1.8 h of the seed's §6.1
examples (p_c at ≈ 1.5 h, 1000 s of propagation after it), 60 paper steps (7.2 h) of the
§6.2 stratified case 1 (its first nucleation is inside the paper's step 58, then 2 steps of
propagation; the contact rule of `insitu_stress.follows_damage = "open"` with the gap law and the open-crack D_T;
the §6.1 and §6.2 rows rerun at 6ce19aa, when the paper scenes moved to the selection of seed eq. (44),
with the same events, areas and p_c as before) and 19.3 s of the
Griffith scene (p_c at ≈ 19.15 s). The paper's setting is Δt = 24 h/200 = 432 s (Griffith:
1 s); the fixed runs divide it by 1, 4 and 16 (§6.2: 1 and 4), and the finest fixed run is
the reference for p_c and damage (§6.2: Δt/4; with the binary contact rule that run had been
stopped after 42 min of CPU in the contact re-solves of its propagation steps, with the gap law it
takes 38 s). The adaptive runs start with the paper's step; their
pressure scale is |p̄(horizon)| (the ramp has not reached its 8 MPa cap), which sets their
event_dt. The controller locates p_c *inside* a step from the quadratic dependence of D_T
on the load, so every setting's p_c is much better than r·Δt. Damage is compared as the
nucleated area |ω \\ ω0| at the horizon (the damaged area less the initial fault). "CPU to
p_c" is the CPU time at the end of the first accepted step past the located onset (the
scene build included); "CPU" is the whole run. One run per setting (a topology run is
minutes); the machine was loaded by the other engineers' jobs during these runs (1-minute
load average 6–11 on the 2 cores for the Griffith rows; the §6.1 and §6.2 rows of the rerun at
6ce19aa ran beside one or two other benchmark processes, load not recorded), which inflates
wall times far more than CPU times.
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
* **Topology scenes, damage during propagation** (the equal-damage bullets): here the
  damage is what depends on the step — the crack grows at frozen pressure inside a step and
  the fluid reaches the new cells only in the next one, so the nucleated area at the
  horizon grows as the steps shrink (the fixed rows) — and the adaptive runs pay. At
  `accuracy = 1e-2` the §6.1 runs reproduce the nucleated area of the finest fixed run
  (Δt/16) to 0.1 % with a tenth or less of its solves and less CPU (ratios above); at 3e-2
  they match the Δt/4 run at about its CPU. The §6.2 case 1 (gap law) is the other way round:
  the horizon ends two steps after the onset, and the Δt/4 reference grows 2.8× the nucleated
  area of the paper-step run (31 events against 11), so neither the paper's step nor the
  adaptive run at 1e-2 (9 events, −71 % of the reference's area, for 6.1 s of CPU against 38.2 s)
  has converged damage at this horizon; finer or more accurate runs were not made. The cost of a
  propagation step is the re-factorisation of the block system after the damage changed,
  the nucleations (a mechanics re-solve each) and the refinements (a rebuild each); the
  last two are set by the damage grown, not by the steps, so the gain is bounded by the
  propagation steps saved: fewer than uniform steps need, because the error control takes
  large steps up to the onset and event_dt = accuracy·p_ref/rate steps after it. Nothing
  is computed twice: the step that crosses the onset is rejected on the controller's
  forecast before it nucleates (the `rejected` column counts these and the error
  rejections, which also happen before the controller runs), where the previous
  implementation nucleated, refined, rolled back and repeated. That pass was a few seconds
  of CPU on these scenes, a small part of their cost: the earlier reading of "no gain" came
  mostly from comparing with the Δt/4 run, whose damage is not converged (the Δt/16 rows),
  and from slower solvers at the time.
* **Topology scenes, critical pressure alone**: no gain, and none to be had. The controller
  locates p_c inside a step, so every setting agrees to a fraction of a per cent (§6.1:
  ≤ 0.25 %) and the paper's step is already as accurate as the finest; with fixed steps the
  block system is factorised once and every step before the onset is a cheap solve, while
  each adaptive step of a new size refactorises it, so a fixed step (the paper's or Δt/4)
  reaches p_c for less CPU than the adaptive runs on §6.1 and the Griffith scene. On §6.2
  case 1 the onset is located inside the step as well (the contact gate applied along the
  step): the paper's step, Δt/4 and the adaptive run agree to 0.2 % (4.6379 / 4.6386 / 4.6293
  MPa), and the adaptive run, whose error control takes large steps up to the onset, reaches it
  with less CPU (6.1 s against 9.9 s).
  What to pick for p_c alone: the fixed paper steps.
* The Griffith scene (4e4 cells) is the extreme case: nearly all of its cost is the
  nucleation step and its refinement, so adaptive steps cost 1.1–1.7× the CPU at equal p_c
  and damage; its damage after p_c is not comparable between step sizes because the scene
  caps the nucleations per step (`max_inner_iterations = 10`).
* The next lever (not implemented): keep the step size on a ladder (change it only by
  factors of 2) so that the block factorisation is reused between changes, as the fixed
  runs reuse theirs; it would take the adaptive cost to p_c down to the fixed one.
"""


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=("consolidation", "topology"), default=None)
    ap.add_argument("--topology", nargs="*", default=list(TOPOLOGY), help="topology scenes to run")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--settings", choices=("fixed", "adaptive"), default=None,
                    help="topology scenes: run only the fixed or only the adaptive settings")
    ap.add_argument("--divisors", type=int, nargs="*", default=list(FIXED_DIVISORS),
                    help="topology scenes: fixed runs with the paper's step divided by these")
    ap.add_argument("--accuracies", nargs="*", default=list(TOPO_ACCURACIES),
                    help="topology scenes: accuracies of the adaptive runs")
    ap.add_argument("--fresh", action="store_true",
                    help="drop the stored rows of the topology scenes run (or merged) now: results of older code")
    ap.add_argument("--docs", type=Path, default=ROOT / "docs")
    ap.add_argument("--merge", type=Path, nargs="*", default=None,
                    help="adaptivity.json files of separate runs (e.g. --only topology elsewhere) to merge in")
    args = ap.parse_args(argv)
    jpath = args.docs / "adaptivity.json"
    data = json.loads(jpath.read_text()) if jpath.exists() else {"rows": []}
    def save(rows: list[dict]) -> None:
        """Merge finished rows (per problem) and rewrite the JSON, CSV and Markdown."""
        for r in rows:  # keep the nucleated area, not the per-step damage history it comes from
            if "damage_history" in r:
                r["nucleated_area_m2"] = _nucleated(r)
                del r["damage_history"]
        data["rows"] = merge_rows(data["rows"], rows)
        order = ["terzaghi", "mandel", *TOPOLOGY]
        data["rows"].sort(key=lambda r: order.index(r["problem"]))
        data["machine"] = machine()
        jpath.write_text(json.dumps(data, indent=1) + "\n")
        write_csv(data["rows"], args.docs / "adaptivity.csv")
        render(data, args.docs / "adaptivity.md")

    for other in args.merge or ():
        rows = json.loads(other.read_text())["rows"]
        if args.fresh:  # the merged problems replace every stored row of theirs
            data["rows"] = [r for r in data["rows"] if r["problem"] not in {x["problem"] for x in rows}]
        save(rows)
    if args.merge is not None:  # merge and render only (also with no files: re-render the JSON)
        if not args.merge:
            save([])
        return
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        if args.only in (None, "consolidation"):
            for prob in (terzaghi_problem(), mandel_problem()):
                save(consolidation(prob, args.repeats, tmp))
                print(f"{prob['name']} done", flush=True)
        if args.only in (None, "topology"):
            for name in args.topology:
                if args.fresh:
                    data["rows"] = [r for r in data["rows"] if r["problem"] != name]
                topology(name, tmp, save, args.settings, args.divisors, args.accuracies)


if __name__ == "__main__":
    main()

"""Run the seed's examples (N = 200 increments) and the Griffith scene; record results and wall time.

Usage::

    python benchmarks/paper_scenes.py [--scenes NAME ...] [--out DIR] [--docs docs]

For every scene this runs the runner's loop in-process (``coupler.build.build_simulation``,
``topology.build_controller``, ``sim.step`` / ``controller.after_step``) for the scene's
N = 200 steps or until the wall-time budget (``--budget``, default 600 s, the issue's
target) is spent, then writes

* ``<docs>/paper-results.json``: critical pressure, nucleation time, damaged area, events,
  refinements, cells, steps done, wall time and status per scene (merged with earlier
  entries; ``status = "budget"`` means the budget ran out before step N);
* ``<docs>/figures/damage_<scene>.png``: the last damage, zoomed on the damaged region;
* for the stratified cases, a run at constant well pressure (8 MPa, topology off) and the
  time after which the pressure field stays within 1 % of its final value, the paper's
  "steady state after about 15 hours".

Wall times are those of this machine (2 cores); they are a report, not a test.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import traceback
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

PAPER = {
    "pressurized_crack": {"critical_pressure_MPa": None},
    "insitu_uniaxial": {"critical_pressure_MPa": 1.04},
    "insitu_biaxial": {"critical_pressure_MPa": 1.04},
    "stratified_case1": {"critical_pressure_MPa": 4.64, "propagation_start_h": 7.0, "steady_h": 15.0},
    "stratified_case2": {"critical_pressure_MPa": 6.00, "propagation_start_h": 9.0, "steady_h": 15.0},
}


def damage_figure(domain, damage, name: str, path: Path, note: str = "") -> None:
    """Final damage (cells), zoomed on the damaged cells with a margin."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.tri import Triangulation

    p, tri = domain.mesh.p, domain.mesh.t.T
    dmg = np.asarray(damage, dtype=float)
    T = Triangulation(p[0], p[1], tri)
    fig, ax = plt.subplots(figsize=(5.5, 5))
    ax.tripcolor(T, facecolors=dmg, cmap="Greys", vmin=0, vmax=1, edgecolors="none")
    hit = tri[dmg > 0.5].ravel()
    if hit.size:
        x, y = p[0, hit], p[1, hit]
        cx, cy = 0.5 * (x.min() + x.max()), 0.5 * (y.min() + y.max())
        r = 0.5 * max(np.ptp(x), np.ptp(y)) * 1.15 + 0.05
        ax.set_xlim(cx - r, cx + r)
        ax.set_ylim(cy - r, cy + r)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{name}: damage {note}\n({tri.shape[0]} cells)", fontsize=9)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)


def steady_time(scene_path: Path, *, tol: float = 0.01) -> float | None:
    """Constant well pressure 8 MPa, no damage growth: time after which the nodal pressure stays
    within ``tol`` (relative to its maximum) of the final field, sampled every 15 min for 48 h."""
    from coupler.build import build_simulation
    from coupler.scene import load_scene

    scene = load_scene(scene_path, ["schedule.p0='8 MPa'", "schedule.rate='0 MPa/h'", "topology.enabled=false"])
    sim = build_simulation(scene)
    dt, n = 900.0, 192
    fields = []
    for _ in range(n):
        sim.step(dt)
        fields.append(sim.field("pressure"))
    f = np.array(fields)
    err = np.abs(f - f[-1]).max(axis=1) / np.abs(f[-1]).max()
    bad = np.flatnonzero(err > tol)
    i = 0 if bad.size == 0 else bad[-1] + 1
    return float((i + 1) * dt) if i < n else None


def run_scene(name: str, docs: Path, budget: float, overrides: list[str]) -> dict:
    """The runner's loop (build, controller, step, after_step) with a wall-time budget."""
    import topology
    from coupler.build import build_simulation
    from coupler.scene import load_scene

    path = ROOT / "scenes" / f"{name}.toml"
    entry: dict = {"scene": f"scenes/{name}.toml", "paper": PAPER.get(name, {}), "overrides": overrides}
    t0 = time.perf_counter()
    try:
        scene = load_scene(path, overrides)
        sim = build_simulation(scene)
        ctl = topology.build_controller(scene, sim)
        sim = ctl.simulation
        n, dt = scene.time.steps, scene.time.dt
        step_walls: list[float] = []
        k = 0
        while k < n and time.perf_counter() - t0 <= budget:
            t1 = time.perf_counter()
            report = sim.step(dt)
            ctl.after_step(sim, report)
            sim = ctl.simulation
            step_walls.append(time.perf_counter() - t1)
            k += 1
        entry.update(status="completed" if k == n else "budget", steps=k, steps_planned=n,
                     time_reached_s=float(sim.time), **ctl.summary())
        entry.pop("mesh_history", None)
        entry["max_step_wall_s"] = float(max(step_walls))
        entry["settings"] = {"unilateral": ctl.settings.unilateral,
                             "prestress_follows_damage": ctl.settings.prestress_follows_damage,
                             "kappa_J_m3": ctl.kappa, "nucleation_area_m2": ctl.settings.nucleation_area}
        note = f"at t = {sim.time / 3600:.2f} h" + ("" if k == n else f" (stopped after {k} of {n} steps)")
        damage_figure(sim.domain, ctl.damage, name, docs / "figures" / f"damage_{name}.png", note)
    except Exception as exc:  # record the failure, keep going with the other scenes
        entry.update(status="failed", error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc(limit=4))
    entry["wall_time_s"] = time.perf_counter() - t0
    if name.startswith("stratified"):
        t1 = time.perf_counter()
        try:
            entry["steady_state_s"] = steady_time(path)
        except Exception as exc:
            entry["steady_state_error"] = f"{type(exc).__name__}: {exc}"
        entry["steady_wall_time_s"] = time.perf_counter() - t1
    return entry


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="*", default=list(PAPER))
    ap.add_argument("--budget", type=float, default=600.0, help="wall-time budget per scene [s]")
    ap.add_argument("--set", action="append", default=[], dest="overrides",
                    help="scene override applied to every scene (key.path=value)")
    ap.add_argument("--docs", default=str(ROOT / "docs"))
    ap.add_argument("--results", default=None, help="results JSON (default: DOCS/paper-results.json)")
    a = ap.parse_args(argv)
    docs = Path(a.docs)
    results_path = Path(a.results) if a.results else docs / "paper-results.json"
    results = json.loads(results_path.read_text()) if results_path.exists() else {}
    for name in a.scenes:
        print(f"== {name}", flush=True)
        entry = run_scene(name, docs, a.budget, list(a.overrides))
        results[name] = entry
        print(json.dumps({k: v for k, v in entry.items() if k != "traceback"}, indent=1), flush=True)
        docs.mkdir(parents=True, exist_ok=True)
        results_path.write_text(json.dumps(results, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

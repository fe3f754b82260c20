"""Run the seed's examples (N = 200 increments) and the Griffith scene; record results and wall time.

Usage::

    python benchmarks/paper_scenes.py [--scene NAME ...] [--budget 600] [--docs docs]
    python benchmarks/paper_scenes.py --table          # the cost table of docs/paper-reproduction.md
    python benchmarks/paper_scenes.py --growth         # CPU in capped steps against the others

``--scene`` may be repeated; each scene is independent, so scenes can run in parallel
processes (the results JSON is merged under a file lock).

For every scene this runs the runner's loop in-process (``coupler.build.build_simulation``,
``topology.build_controller``, ``sim.step`` / ``controller.after_step``) for the scene's
N = 200 steps or until the budget (``--budget``, default 600 s, the issue's target; wall time,
or CPU time with ``--clock cpu`` on a shared machine) is spent (a step still running then is
abandoned, and the steps completed before are reported), then writes

* ``<docs>/paper-results.json``: critical pressure, nucleation time, damaged area, events,
  refinements, cells, steps done, wall and CPU time, the slowest step, the mechanics
  factorisations and low-rank updates, the sparse backend, and the status per scene (merged
  with earlier entries; per step: CPU time, events and factorised solves after it;
  ``status = "budget"`` means the budget ran out before step N, ``"running"`` a provisional
  entry merged after each completed step (what a killed run leaves),
  ``"stopped"`` that the scene asked to stop at its first unsettled step,
  ``--set topology.on_unsettled=stop``; with ``--tag TAG`` the entry is ``NAME:TAG``);
* ``<docs>/figures/damage_<scene>.png``: the last damage, zoomed on the damaged region
  (``damage_<scene>_<TAG>.png`` with ``--tag``);
* for the stratified cases, a run at constant well pressure (8 MPa, topology off) and the
  time after which the pressure field stays within 1 % of its final value, the paper's
  "steady state after about 15 hours".

Wall times are those of this machine (2 cores, shared); they are a report, not a test. CPU
time (``time.process_time``, all threads of the process) is recorded next to them because the
machine is shared: wall time over CPU time shows the contention.

The mechanics re-solve after each nucleation is a low-rank update of the Cholesky factor when
scikit-sparse (CHOLMOD) is installed (``apt-get install libsuitesparse-dev`` then
``pip install scikit-sparse==0.4.16``), otherwise a SuperLU refactorisation; ``backend`` in
the results says which one ran.
"""

from __future__ import annotations

import argparse
import fcntl
import hashlib
import json
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: issue 4's target: each paper scene's N = 200 steps in 10 minutes on 2 cores
TARGET_S = 600.0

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


def steady_time(scene_path: Path, overrides: Sequence[str] = (), *, tol: float = 0.01) -> float | None:
    """Constant well pressure 8 MPa, no damage growth: time after which the nodal pressure stays
    within ``tol`` (relative to its maximum) of the final field, sampled every 15 min for 48 h.
    ``overrides`` are the run's (a changed flow boundary or viscosity changes this time)."""
    from coupler.build import build_simulation
    from coupler.scene import load_scene

    scene = load_scene(scene_path, [*overrides, "schedule.p0='8 MPa'", "schedule.rate='0 MPa/h'",
                                    "topology.enabled=false"])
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


class _BudgetSpent(Exception):
    """The budget ran out inside a step (raised by the interval timer's signal)."""


def _arm_budget(clock: str, seconds: float | None) -> None:
    """Raise :class:`_BudgetSpent` after ``seconds`` more of the budget's clock (None: disarm).

    The CPU clock is the process's CPU time of all threads (ITIMER_PROF), as ``time.process_time``;
    the signal is handled between bytecodes, i.e. after the C call running then returns.
    """
    import signal

    which, sig = (signal.ITIMER_REAL, signal.SIGALRM) if clock == "wall" else (signal.ITIMER_PROF, signal.SIGPROF)

    def handler(signum, frame):
        raise _BudgetSpent

    if seconds is None:
        signal.setitimer(which, 0.0)
        return
    signal.signal(sig, handler)
    signal.setitimer(which, max(seconds, 1e-3))


def run_scene(name: str, docs: Path, budget: float, overrides: list[str], clock: str = "wall",
              tag: str | None = None, progress: Callable[[dict], None] | None = None) -> dict:
    """The runner's loop (build, controller, step, after_step) within a budget.

    A step still running when the budget is spent is abandoned: the entry reports the steps
    completed before (their summary, figure and CPU time, ``cpu_time_s``) and the time the
    abandoned step had run (``stopped_step_s``). After each completed step, ``progress`` gets a
    provisional entry (``status = "running"``: the controller's summary and the per-step
    records so far, no figure), so a run killed on the way (out of memory, by hand) keeps what
    it had reported.
    """
    import topology
    from components.fem import factorization_counts
    from coupler.build import build_simulation
    from coupler.scene import load_scene

    path = ROOT / "scenes" / f"{name}.toml"
    entry: dict = {"scene": f"scenes/{name}.toml", "paper": PAPER.get(name, {}), "overrides": overrides,
                   "budget_s": budget, "budget_clock": clock}
    t0, c0 = time.perf_counter(), time.process_time()
    spent = (lambda: time.perf_counter() - t0) if clock == "wall" else (lambda: time.process_time() - c0)
    try:
        scene = load_scene(path, overrides)
        sim = build_simulation(scene)
        ctl = topology.build_controller(scene, sim)
        sim = ctl.simulation
        n, dt = scene.time.steps, scene.time.dt
        entry["mesh_cells_start"] = sim.domain.n_cells
        step_walls: list[float] = []
        k = 0
        counts0 = factorization_counts()
        done = (0.0, 0.0, float(sim.time), ctl.summary(), sim.domain, ctl.damage, counts0, sim)
        cpu_steps: list[float] = []
        events_steps: list[int] = []  # nucleation events after each step: the work per step
        solves_steps: list[int] = []  # factorised solves (mechanics and block) after each step

        def per_step() -> dict:  # the per-step records, copied (the lists keep growing)
            return {"cpu_after_step_s": list(cpu_steps), "events_after_step": list(events_steps),
                    "solves_after_step": list(solves_steps)}

        while k < n and spent() < budget:
            t1 = time.perf_counter()
            _arm_budget(clock, budget - spent())
            try:
                report = sim.step(dt)
                ctl.after_step(sim, report)
            except _BudgetSpent:
                entry["stopped_step_s"] = spent() - (done[0] if clock == "wall" else done[1])
                break
            finally:
                _arm_budget(clock, None)
            sim = ctl.simulation
            step_walls.append(time.perf_counter() - t1)
            k += 1
            cpu_steps.append(time.process_time() - c0)
            events_steps.append(len(ctl.events))
            solves_steps.append(factorization_counts()["solves"] - counts0["solves"])
            done = (time.perf_counter() - t0, cpu_steps[-1], float(sim.time), ctl.summary(), sim.domain,
                    ctl.damage, factorization_counts(), sim)
            if progress is not None:
                progress({**entry, "status": "running", "steps": k, "steps_planned": n, "time_reached_s": done[2],
                          **done[3], **per_step(), "wall_time_s": done[0], "cpu_time_s": done[1]})
            print(f"  {name} step {k}: events {len(ctl.events)}, refinements {ctl.refinements}, "
                  f"cells {sim.domain.n_cells}, wall {time.perf_counter() - t0:.0f} s, "
                  f"CPU {time.process_time() - c0:.0f} s", file=sys.stderr, flush=True)
            if ctl.stop_reason:  # topology.on_unsettled = "stop", as the runner honours it
                entry["stop_reason"] = ctl.stop_reason
                break
        wall_done, cpu_done, time_done, summary, domain, damage, counts, sim = done
        status = "completed" if k == n else ("stopped" if "stop_reason" in entry else "budget")
        entry.update(status=status, steps=k, steps_planned=n, time_reached_s=time_done, **summary)
        entry.update(per_step())
        # issue 4 item 4: cells added per metre of new band (nucleated area over δ); the whole
        # (time, cells, damaged length) history stays in the entry as mesh_history
        grown = entry["nucleated_area_m2"] / ctl.settings.delta
        entry["cells_per_m_new_band"] = (entry["mesh_cells"] - entry["mesh_cells_start"]) / grown if grown else None
        entry["max_step_wall_s"] = float(max(step_walls)) if step_walls else 0.0
        entry["slowest_step"] = int(np.argmax(step_walls)) + 1 if step_walls else 0
        entry.update({f"mechanics_{k}": v - counts0[k] for k, v in counts.items()})
        entry["mechanics_backend"] = getattr(sim.mechanics._factor, "backend", "none")
        entry["block_solver"] = getattr(sim.coupler, "block_solver", "none")  # the monolithic block's
        entry["settings"] = {"unilateral": ctl.settings.unilateral,
                             "prestress_follows_damage": ctl.settings.prestress_follows_damage,
                             "kappa_J_m3": ctl.kappa, "nucleation_area_m2": ctl.settings.nucleation_area}
        note = f"at t = {time_done / 3600:.2f} h" + ("" if k == n else f" (stopped after {k} of {n} steps)")
        if "stop_reason" in entry:
            note += ", the first step whose growth did not settle"
        figure = f"damage_{name}.png" if tag is None else f"damage_{name}_{tag}.png"
        damage_figure(domain, damage, name, docs / "figures" / figure, note)
        entry["wall_time_s"], entry["cpu_time_s"] = wall_done, cpu_done
    except Exception as exc:  # record the failure, keep going with the other scenes
        entry.update(status="failed", error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc(limit=4))
        entry["wall_time_s"] = time.perf_counter() - t0
        entry["cpu_time_s"] = time.process_time() - c0
    if name.startswith("stratified"):
        t1 = time.perf_counter()
        try:
            entry["steady_state_s"] = steady_time(path, overrides)
        except Exception as exc:
            entry["steady_state_error"] = f"{type(exc).__name__}: {exc}"
        entry["steady_wall_time_s"] = time.perf_counter() - t1
    return entry


def cost_table(results: dict) -> str:
    """The cost table of docs/paper-reproduction.md from the results JSON."""
    head = ("| scene | steps done of N | simulated time | events | refinements | cells at the end "
            "| wall time | CPU time | budget | slowest step (wall) | mechanics factorisations / low-rank updates "
            "| backend (mechanics / block) | cells added per m of new band |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    rows = [head]
    for name in PAPER:
        e = results.get(name)
        if e is None or e.get("status") in ("failed", "running"):  # running: a killed run's last report
            continue
        rows.append(
            f"| {name} | {e['steps']} of {e['steps_planned']} | {e['time_reached_s'] / 3600:.2f} h "
            f"| {e['events']} | {e['refinements']} | {e['mesh_cells']} | {e['wall_time_s']:.0f} s "
            f"| {e.get('cpu_time_s', float('nan')):.0f} s "
            f"| {e.get('budget_s', 600):.0f} s {e.get('budget_clock', 'wall')} "
            f"| {e['max_step_wall_s']:.0f} s (step {e.get('slowest_step', '?')}) "
            f"| {e.get('mechanics_factorizations', '?')} / {e.get('mechanics_updates', '?')} "
            f"| {e.get('mechanics_backend', '?')} / {e.get('block_solver', 'superlu')} | {_per_m(e)} |")
    return "\n".join(rows)


def growth_table(results: dict) -> str:
    """Where the CPU time of the entries with per-step records goes: the capped steps (ended at
    ``max_inner_iterations`` with |ω*| ≥ A_n left, ``capped_times_s``) against the others."""
    head = ("| entry | steps done | capped steps | CPU in capped steps | CPU in the others | events in capped "
            "steps | CPU per event (capped) | solves per event (capped) | CPU time / 600 s |\n"
            "|---|---|---|---|---|---|---|---|---|")
    rows = [head]
    for name, e in results.items():
        if "events_after_step" not in e or e.get("status") == "failed":
            continue
        cpu = np.diff(np.r_[0.0, e["cpu_after_step_s"]])
        events = np.diff(np.r_[0, e["events_after_step"]])
        solves = np.diff(np.r_[0, e["solves_after_step"]])
        dt = e["time_reached_s"] / e["steps"] if e["steps"] else 0.0
        capped = np.zeros(e["steps"], dtype=bool)
        for t in e.get("capped_times_s", []):
            capped[round(t / dt) - 1] = True
        n_ev = int(events[capped].sum())
        per_ev = f"{cpu[capped].sum() / n_ev:.2f} s" if n_ev else "—"
        sol_ev = f"{solves[capped].sum() / n_ev:.1f}" if n_ev else "—"
        rows.append(f"| {name} | {e['steps']} of {e['steps_planned']} | {int(capped.sum())} "
                    f"| {cpu[capped].sum():.0f} s | {cpu[~capped].sum():.0f} s | {n_ev} | {per_ev} | {sol_ev} "
                    f"| {e['cpu_time_s'] / TARGET_S:.2f} |")
    return "\n".join(rows)


def _per_m(entry: dict) -> str:
    v = entry.get("cells_per_m_new_band")
    return "—" if v is None else f"{v:.0f}"


def merge_results(results_path: Path, name: str, entry: dict) -> None:
    """Read-merge-write under an exclusive lock, so parallel ``--scene`` runs keep each other's entries."""
    results_path.parent.mkdir(parents=True, exist_ok=True)
    key = hashlib.sha1(str(results_path.resolve()).encode()).hexdigest()[:12]
    with open(Path(tempfile.gettempdir()) / f"paper-results-{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        results = json.loads(results_path.read_text()) if results_path.exists() else {}
        results[name] = entry
        tmp = results_path.with_suffix(".tmp")
        tmp.write_text(json.dumps(results, indent=1, sort_keys=True) + "\n")
        tmp.replace(results_path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", "--scenes", nargs="*", action="extend", dest="scenes", default=None,
                    help=f"scene name (repeatable); default all of {', '.join(PAPER)}")
    ap.add_argument("--budget", type=float, default=TARGET_S, help="time budget per scene [s]")
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                    help="what the budget counts: wall time (the issue's target, on an idle machine) or "
                         "the process's CPU time (all threads; fair on a shared machine, never below wall "
                         "time of an idle run)")
    ap.add_argument("--set", action="append", default=[], dest="overrides",
                    help="scene override applied to every scene (key.path=value)")
    ap.add_argument("--tag", default=None,
                    help="store the entries as NAME:TAG (and figures as damage_NAME_TAG.png), beside the rows")
    ap.add_argument("--docs", default=str(ROOT / "docs"))
    ap.add_argument("--results", default=None, help="results JSON (default: DOCS/paper-results.json)")
    ap.add_argument("--table", action="store_true", help="print the cost table from the results and exit")
    ap.add_argument("--growth", action="store_true",
                    help="print where the CPU time goes (capped steps against the others) and exit")
    a = ap.parse_args(argv)
    docs = Path(a.docs)
    results_path = Path(a.results) if a.results else docs / "paper-results.json"
    if a.table or a.growth:
        results = json.loads(results_path.read_text())
        print(cost_table(results) if a.table else growth_table(results))
        return 0
    names = a.scenes or list(PAPER)
    unknown = [n for n in names if n not in PAPER]
    if unknown:
        ap.error(f"--scene {unknown[0]!r}: allowed {', '.join(PAPER)}")
    if not (a.budget > 0):
        ap.error(f"--budget {a.budget!r}: must be > 0 s")
    if a.tag is not None and not all(c.isalnum() or c in "_-=." for c in a.tag):
        ap.error(f"--tag {a.tag!r}: use letters, digits and _-=. only (it names a file)")
    for name in names:
        print(f"== {name}", flush=True)
        key = name if a.tag is None else f"{name}:{a.tag}"
        entry = run_scene(name, docs, a.budget, list(a.overrides), a.clock, a.tag,
                          progress=lambda e, key=key: merge_results(results_path, key, e))
        print(json.dumps({k: v for k, v in entry.items() if k != "traceback"}, indent=1), flush=True)
        merge_results(results_path, key, entry)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

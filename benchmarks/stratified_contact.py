"""Seed §6.2 with the contact-like prestress rule: critical pressure and propagation start.

Usage::

    python benchmarks/stratified_contact.py [--scenes stratified_case1 ...] [--after 0]
                                            [--docs docs] [--set key=value ...] [--tag T]
                                            [--inclusion open|eq39] [--figure] [--budget S]
    python benchmarks/stratified_contact.py --annotate     # derived fields of the stored entries

Runs the runner's loop (``coupler.build.build_simulation``, ``topology.build_controller``,
``sim.step`` / ``controller.after_step``) on the scene's own step size until the first
nucleation, plus ``--after`` steps, and merges into ``<docs>/stratified-contact.json`` per
scene: the critical well pressure and time located inside the step, the same at step
resolution, the paper's values, the events, the cells, the well pressure at which the fault
has opened (95 % of its cells before the first nucleation), the margin p_c − that pressure and
the LEFM estimate of that margin, and the wall and CPU time
(``time.process_time``) per step. ``--inclusion`` chooses what D_T nucleates
(``topology.contact.ContactRule.inclusion_sheds_insitu``): ``open`` (default) an open crack
that sheds σ0 like the open cells, ``eq39`` the seed's inclusion that keeps σ0. ``--figure``
draws the damage at the end to ``<docs>/figures/damage_<scene>_<tag or inclusion>.png``. The scenes' 200
steps to 24 h are not run: after the first nucleation a step costs minutes
(docs/paper-reproduction.md), and p_c and the start of propagation are decided before.

Wall times are those of this machine (2 cores shared with other jobs); they are a report,
not a test.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

PAPER = {"stratified_case1": {"critical_pressure_MPa": 4.64, "propagation_start_h": 7.0},
         "stratified_case2": {"critical_pressure_MPa": 6.00, "propagation_start_h": 9.0}}


def fault_stats(ctl, sim) -> dict:
    """Contact stress s_c = n·(Ce + σ0)·n + (1 − α)p and total normal stress on the initial fault [MPa].

    With the gap law the normal effective stress of a released cell is (1 − r) n·(Ce + σ0)·n, e the
    total strain (the opening included), so both are taken with that factor there.
    """
    from topology.contact import band_normals, effective_stress, normal_component

    mech, mat, dom = sim.mechanics, sim.material, sim.domain
    fault = ctl.initial_damage
    p = mech.get("pressure")[dom.mesh.t].mean(axis=0)
    n = band_normals(dom.centroids, dom.areas, fault, 1.5 * ctl.settings.delta)
    sig = effective_stress(mech.get("strain"), lam=mat.lam, mu=mat.mu, insitu_stress=ctl._insitu)
    alpha = mech.get("biot_alpha")
    s_n = normal_component(sig, n) * (1.0 - mech.get("crack_release"))
    s_c = (s_n + (1.0 - alpha) * p)[fault] / 1e6
    total = (s_n - alpha * p)[fault] / 1e6
    # the rule's own open set (binary: ρ < 1 and ζ < 1; gap: a crack release)
    is_open = ctl.contact.open_set(ctl.damage > 0, sim) if ctl.contact is not None else \
        (mech.get("stiffness_factor") < 1) & (ctl.damage > 0)
    return {"t_h": sim.time / 3600, "p_bar_MPa": sim.schedule(sim.time) / 1e6,
            "fault_pressure_median_MPa": float(np.median(p[fault]) / 1e6),
            "open_cells": int(is_open.sum()), "damaged_cells": int((ctl.damage > 0).sum()),
            "s_c_min_MPa": float(s_c.min()), "s_c_median_MPa": float(np.median(s_c)),
            "s_c_max_MPa": float(s_c.max()), "total_normal_median_MPa": float(np.median(total))}


def opening_pressure(history: list[dict], fraction: float = 0.95) -> float | None:
    """Well pressure [MPa] of the first step after which ``fraction`` of the fault is open."""
    return next((h["p_bar_MPa"] for h in history
                 if h.get("damaged_cells") and h["open_cells"] >= fraction * h["damaged_cells"]), None)


def lefm_margin(scene) -> float:
    """Net pressure [MPa] at which LEFM grows the fault: the bottom roller is a symmetry plane,
    so a fault of length h from it is a crack of length 2h, p_net = √(E′G_c/(πh)), E′ = E/(1 − ν²)
    of the fault's layer (the scene's background material); the other layer is not included."""
    mat, fault, topo = scene.material, scene.fault, scene.topology
    e_prime = mat.E / (1.0 - mat.nu**2)
    return float(np.sqrt(e_prime * topo.fracture_energy / (np.pi * fault.length)) / 1e6)


def annotate(entry: dict) -> dict:
    """Derived fields from a stored record: opening pressure, margin, the LEFM margin estimate."""
    from coupler.scene import load_scene

    scene = load_scene(ROOT / entry["scene"], entry.get("overrides", []))
    first = entry.get("first_event")
    history = entry["history"]
    if first is not None:
        history = [h for h in history if h["t_h"] * 3600 < first["time_s"] - 1e-6]
    p_open = opening_pressure(history)
    pc = entry.get("critical_pressure_MPa")
    return {**entry, "fault_open_pressure_MPa": p_open,
            "margin_above_opening_MPa": None if p_open is None or pc is None else pc - p_open,
            "lefm_margin_estimate_MPa": lefm_margin(scene)}


def run_scene(name: str, overrides: list[str], after: int, inclusion: str = "open",
              budget: float | None = None) -> tuple[dict, object, object]:
    """Step ``name`` until the first nucleation and ``after`` more steps (or until ``budget``
    seconds of wall time are spent, checked between steps); return the record, the simulation
    and the controller."""
    from dataclasses import replace

    import topology
    from coupler.build import build_simulation
    from coupler.scene import load_scene

    scene = load_scene(ROOT / "scenes" / f"{name}.toml", overrides)
    sim = build_simulation(scene)
    ctl = topology.build_controller(scene, sim)
    if ctl.contact is not None:
        ctl.contact = replace(ctl.contact, inclusion_sheds_insitu=inclusion == "open")
    sim = ctl.simulation
    walls, cpus, history = [], [], []
    left = None
    for k in range(scene.time.steps):
        w, c = time.perf_counter(), time.process_time()
        report = sim.step(scene.time.dt)
        ctl.after_step(sim, report)
        sim = ctl.simulation
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
        history.append(fault_stats(ctl, sim) if ctl.contact is not None else {"t_h": sim.time / 3600})
        print(f"{name}: step {k + 1} {history[-1]}, {len(ctl.events)} events, {walls[-1]:.1f} s", flush=True)
        if ctl.critical_pressure is not None and left is None:
            left = after
        if left is not None:
            if left == 0:
                break
            left -= 1
        if budget is not None and sum(walls) > budget:
            break
    first = ctl.events[0] if ctl.events else None
    summary = ctl.summary()
    summary.pop("mesh_history", None)
    record = {"scene": f"scenes/{name}.toml", "overrides": overrides, "paper": PAPER.get(name, {}),
            "inclusion": inclusion, "contact_law": getattr(ctl.contact, "law", None),
            "steps_done": len(walls), "time_reached_s": float(sim.time),
            "critical_pressure_MPa": None if ctl.critical_pressure is None else ctl.critical_pressure / 1e6,
            "critical_pressure_step_MPa": (None if ctl.critical_pressure_step is None
                                           else ctl.critical_pressure_step / 1e6),
            "nucleation_time_h": None if ctl.nucleation_time is None else ctl.nucleation_time / 3600,
            "step_wall_s_median": sorted(walls)[len(walls) // 2], "step_wall_s_max": max(walls),
            "wall_time_s": sum(walls), "cpu_time_s": sum(cpus), "history": history,
            "first_event": None if first is None else first.as_dict(), **summary}
    return annotate(record), sim, ctl


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=list(PAPER))
    ap.add_argument("--after", type=int, default=0, help="steps to run after the first nucleation")
    ap.add_argument("--docs", type=Path, default=ROOT / "docs")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--tag", default="", help="store the entries as '<scene>:<tag>' (variants)")
    ap.add_argument("--inclusion", choices=("open", "eq39"), default="open",
                    help="D_T of an open crack that sheds σ0 (default) or of seed eq. (39), which keeps it")
    ap.add_argument("--figure", action="store_true", help="draw the damage at the end")
    ap.add_argument("--budget", type=float, default=None, help="stop after this many seconds of wall time")
    ap.add_argument("--annotate", action="store_true",
                    help="recompute the derived fields of the stored entries (no runs) and exit")
    args = ap.parse_args(argv)
    out = args.docs / "stratified-contact.json"
    if args.annotate:
        data = {k: annotate(v) for k, v in json.loads(out.read_text()).items()}
        out.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
        return 0
    for name in args.scenes:
        entry, sim, ctl = run_scene(name, args.overrides, args.after, args.inclusion, args.budget)
        if args.figure:
            from paper_scenes import damage_figure

            key = f"{name}_{args.tag or args.inclusion}"  # not paper_scenes.py's damage_<scene>.png
            note = f"{len(ctl.events)} events, {sim.time / 3600:.2f} h, p̄ = {sim.schedule(sim.time) / 1e6:.2f} MPa"
            damage_figure(sim.domain, ctl.damage, name, args.docs / "figures" / f"damage_{key}.png", note)
        data = json.loads(out.read_text()) if out.exists() else {}
        data[f"{name}:{args.tag}" if args.tag else name] = entry
        tmp = out.with_suffix(".tmp")
        tmp.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
        tmp.replace(out)
        print(json.dumps({k: entry[k] for k in ("critical_pressure_MPa", "nucleation_time_h", "wall_time_s")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

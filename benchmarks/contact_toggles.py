"""How the §6.2 contact iterations toggle cells: per re-solve, and per factor refresh.

Usage::

    python benchmarks/contact_toggles.py [--scene stratified_case1] [--steps 61] [--from-step 58]
                                         [--json docs/contact-toggles.json]
    python benchmarks/contact_toggles.py --load-state S57.pkl --steps 4 [--contact relative_violation=0.5]

Runs the runner's loop (as ``benchmarks/paper_scenes.py``) and, from ``--from-step`` on (1-based
steps after it), records for every contact update that follows a nucleation the cells switched
by each re-solve (how many, how many of them open, and their median and 90th-percentile distance
to the new inclusion in units of δ), and for every mechanics factor refresh the rows its matrix
change touches; per step it prints the events, the refreshes, the percentiles of the rows
touched and the process-wide refactorisation reasons of :func:`components.fem.factorization_counts`;
for every contact update (``exits``) the open cells it settled on and how many damaged cells
the criteria would still switch without the rule's two-switch limit (a settled set that the
criteria themselves accept has none).
``--load-state`` continues a ``benchmarks/profile_scene.py --save-state`` file (fresh factors,
equal to rounding), so that contact policies (``--contact KEY=VALUE``, a
:class:`topology.contact.ContactRule` field) can be compared from one state.
Instrumentation only: it wraps ``ContactRule.update``/``inputs`` and ``Factorization.refreshed``
and changes nothing they compute. ``--law`` chooses the contact law the scene runs with
(``topology.contact_law``; default ``binary``, which the records in docs/contact-toggles.json are
of; the §6.2 scenes use ``gap`` since 299f668); the ``exits`` apply that law's own criteria.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="stratified_case1")
    ap.add_argument("--steps", type=int, default=61)
    ap.add_argument("--from-step", type=int, default=58, help="first recorded step (1-based)")
    ap.add_argument("--json", type=Path, default=None, help="also write the records here")
    ap.add_argument("--load-state", type=Path, default=None,
                    help="continue from a benchmarks/profile_scene.py --save-state file for --steps more "
                         "steps, all recorded (--scene and --from-step are ignored)")
    ap.add_argument("--law", choices=("binary", "gap"), default="binary",
                    help="the contact law to run (topology.contact_law)")
    ap.add_argument("--contact", action="append", default=[], metavar="KEY=VALUE",
                    help="override a topology.contact setting (a ContactRule field), e.g. relative_violation=0.5")
    a = ap.parse_args(argv)
    if a.load_state is not None:
        a.from_step = 1
    if a.steps < 1 or not (1 <= a.from_step <= a.steps):
        ap.error(f"--steps {a.steps!r} / --from-step {a.from_step!r}: need 1 <= from-step <= steps")
    import components.fem as fem
    import topology
    import topology.contact as tc
    from coupler.build import build_simulation
    from coupler.scene import load_scene

    rec: dict = {"on": False, "ctl": None, "near": None, "switches": [], "rows": [], "exits": []}
    orig_update, orig_inputs, orig_refreshed = tc.ContactRule.update, tc.ContactRule.inputs, fem.Factorization.refreshed

    def inputs(self, open_cells, **kw):
        ctl, near = rec["ctl"], rec["near"]
        if rec["on"] and ctl is not None and near is not None and near.any():
            now = self.open_set(ctl._damage, ctl.simulation)
            sw = np.flatnonzero(open_cells != now)
            if sw.size:
                c = ctl.simulation.domain.centroids
                dist = cKDTree(c[near]).query(c[sw])[0] / ctl.settings.delta
                rec["switches"][-1].append({"switched": int(sw.size), "opened": int((open_cells & ~now).sum()),
                                            "median_distance_delta": float(np.median(dist)),
                                            "p90_distance_delta": float(np.percentile(dist, 90))})
        return orig_inputs(self, open_cells, **kw)

    def update(self, controller, *args, **kw):
        rec["ctl"] = controller
        if rec["on"]:
            rec["switches"].append([])
        out = orig_update(self, controller, *args, **kw)
        if rec["on"]:  # the settled open set against what the criteria ask without the two-switch limit
            now = self.open_set(controller._damage, controller.simulation)
            want = self.wanted_open(controller) if self.law == "binary" else \
                controller._damage & (self.gap_drive(controller) > 0.0)
            rec["exits"].append({"resolves": int(out), "open": int(now.sum()),
                                 "want_open": int((want & ~now).sum()), "want_closed": int((now & ~want).sum())})
        return out

    def refreshed(self, A, **kw):
        if rec["on"] and self.updatable and A.shape == self.shape:
            rec["rows"].append(int(np.unique(fem._change(self._A, fem.sp.csc_matrix(A)).row).size))
        return orig_refreshed(self, A, **kw)

    tc.ContactRule.update = update
    tc.ContactRule.inputs = inputs
    fem.Factorization.refreshed = refreshed

    if a.load_state is not None:
        from profile_scene import load_state

        scene, ctl = load_state(a.load_state)
    else:
        scene = load_scene(ROOT / "scenes" / f"{a.scene}.toml", [("topology.contact_law", a.law)])
        ctl = topology.build_controller(scene, build_simulation(scene))
    if a.contact:
        ctl.contact = _with_contact_overrides(ctl.contact, a.contact, ap)
    if ctl.contact is None or ctl.contact.law != a.law:
        ap.error(f"--law {a.law}: this state has the contact law {getattr(ctl.contact, 'law', None)!r}")
    done = len(ctl.mesh_history) - 1 if a.load_state is not None else 0  # steps before this run
    orig_nucleate = ctl._nucleate

    def nucleate(omega, *args, **kw):
        rec["near"] = omega
        try:
            return orig_nucleate(omega, *args, **kw)
        finally:
            rec["near"] = None

    ctl._nucleate = nucleate
    sim = ctl.simulation
    steps = []
    for k in range(done + 1, done + a.steps + 1):
        rec["on"] = k >= done + a.from_step
        rec["switches"], rec["rows"], rec["exits"] = [], [], []
        c0 = time.process_time()
        report = sim.step(scene.time.dt)
        ctl.after_step(sim, report)
        sim = ctl.simulation
        if not rec["on"]:
            continue
        rows = np.array(rec["rows"])
        after_nucleation = [s for s in rec["switches"] if s]
        row = {"step": k, "events": len(ctl.events), "cells": sim.domain.n_cells,
               "cpu_s": time.process_time() - c0, "refreshes": int(rows.size),
               "rows_touched_p50_p90_p99": np.percentile(rows, [50, 90, 99]).tolist() if rows.size else None,
               "rows_touched_over_600": int((rows > 600).sum()), "counts": fem.factorization_counts(),
               "resolves_per_nucleation_update": [len(s) for s in after_nucleation],
               "exits": rec["exits"],
               "first_resolves": [s[:3] for s in after_nucleation]}
        steps.append(row)
        print(json.dumps({k: v for k, v in row.items() if k not in ("first_resolves", "exits")}), flush=True)
    first = [r for s in steps for upd in s["first_resolves"] for r in upd[:1]]
    if first:
        sw = np.array([r["switched"] for r in first])
        md = np.array([r["median_distance_delta"] for r in first])
        print(f"first re-solve after a nucleation: median {np.median(sw):.0f} cells switched "
              f"(median of their median distance to the inclusion {np.median(md):.2f} δ)")
    exits = [e for s in steps for e in s["exits"]]
    if exits:
        bad = [e["want_open"] + e["want_closed"] for e in exits]
        print(f"contact updates: {len(exits)}; settled with cells whose criterion still asks to switch "
              f"(held by the two-switch limit): {sum(b > 0 for b in bad)}, median {np.median(bad):.0f}, "
              f"max {max(bad)} cells (of a median {np.median([e['open'] for e in exits]):.0f} open)")
    per = [n for s in steps for n in s["resolves_per_nucleation_update"]]
    if per:
        print(f"re-solves per contact update after a nucleation: median {np.median(per):.1f}, "
              f"90th percentile {np.percentile(per, 90):.0f}, max {max(per)} ({len(per)} updates)")
    if a.json is not None:
        a.json.write_text(json.dumps({"scene": a.scene, "law": a.law, "steps": steps}, indent=1) + "\n")
    return 0


def _with_contact_overrides(rule, pairs: list[str], ap: argparse.ArgumentParser):
    """``rule`` with the ``KEY=VALUE`` overrides (values parsed as TOML scalars)."""
    import dataclasses
    import tomllib

    if rule is None:
        ap.error("--contact: this scene has no contact rule")
    kw = {}
    fields = {f.name for f in dataclasses.fields(rule) if f.init}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or key not in fields:
            ap.error(f"--contact {pair!r}: expected KEY=VALUE with KEY one of {sorted(fields)}")
        kw[key] = tomllib.loads(f"v = {value}")["v"]
    return dataclasses.replace(rule, **kw)


if __name__ == "__main__":
    raise SystemExit(main())

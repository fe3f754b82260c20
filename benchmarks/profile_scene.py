"""Where a topology scene's time goes: cProfile of a few coupling steps, grouped by phase.

Usage::

    python benchmarks/profile_scene.py [--scene insitu_uniaxial] [--steps 16] [--from-step 13]
    python benchmarks/profile_scene.py --steps 82 --from-step 81 --save-state /tmp/s82.pkl
    python benchmarks/profile_scene.py --load-state /tmp/s82.pkl --steps 1 --max-nucleations 20

Runs the runner's loop (as ``benchmarks/paper_scenes.py``) for ``--steps`` steps and profiles
the steps from ``--from-step`` on (the first nucleations of the §6.1 scenes are at step 14,
1-based). Prints per step the wall and CPU time, events, refinements and cells, then the CPU
share of the phases: mesh rebuilds after a refinement (assembly, setup factorisation,
refinement and transfer), nucleation re-solves (factor update or refactorisation, solves), the
coupled step and the rest. Numbers are of this machine and of the installed sparse backend.

The profiler reads the process's CPU clock (a system call, not the vDSO) at every Python call
and return, so profiled steps take longer than unprofiled ones, by how many Python calls they
make: §6.2 case 1 steps 63–64 from a saved state took 80.4 s of CPU profiled and 59.3 s without
the profiler on an AMD EPYC VM (the other core busy with another run in both). Compare versions
under the same mode; ``--no-profile`` times the steps alone (the per-step lines), for costs to
quote.

``--save-state FILE`` pickles the scene and the controller (with its simulation) after the
last step; ``--load-state FILE`` continues from such a file for ``--steps`` more steps, all
profiled. Factorisations are not picklable: the file holds their matrices, and loading
factorises them afresh (a fresh factor where the saved run had an updated one, equal to
rounding), so a continued run is a cost proxy, not a bit-for-bit continuation.
``--update-rows N`` refactorises factor changes of more than N rows instead of updating them
(``components.fem.UPDATE_MAX_ROWS``, for the whole run); ``--block-update-rows N`` does the same
for the monolithic block's factor (``coupler.monolithic.BLOCK_UPDATE_ROWS``).
``--max-nucleations`` lowers the cap of nucleations per step (``topology.max_inner_iterations``)
for the profiled steps: a late step of the §6.1 scenes takes 100 nucleations and minutes, and its
first few nucleations are the same path at the same mesh size.

Why the refinements happen and what another refinement setting does::

    python benchmarks/profile_scene.py --load-state /tmp/s82.pkl --steps 1 --trace-refinements base.jsonl
    python benchmarks/profile_scene.py --load-state /tmp/s82.pkl --steps 1 --refinement candidates=0.3333 \
        --trace-refinements cand.jsonl
    python benchmarks/profile_scene.py --compare-traces base.jsonl cand.jsonl

``--trace-refinements`` writes one JSON line per refinement of the profiled steps (the tips of ω,
their distance to the points refined before, the nearest coarse cell, the candidate cells) and one
per nucleation (its cells' centroids, how many are coarser than the target size), and prints
:func:`trace_summary`. ``--refinement KEY=VALUE`` replaces a ``topology.refinement`` setting (SI
value) for the profiled steps, ``--topology KEY=VALUE`` a field of ``TopologySettings`` (for
example ``per_front=false``); ``--set`` is a scene override for a run from the start.
``--compare-traces`` gives the distances between the nucleated cells of two traces of the same
steps, ``--compare-states`` those between the damage of two saved states.
"""

from __future__ import annotations

import argparse
import cProfile
import dataclasses
import functools
import io
import json
import pickle
import pstats
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: phases by the function whose cumulative time they are (file suffix, function name)
PHASES = {
    "refinement: rebuild (assembly, setup factorisation)": ("topology/refine.py", "rebuild_simulation"),
    "refinement: mesh refinement": ("topology/refine.py", "refine_mesh_near"),
    "refinement: transfer of cells, boundaries, pressure": ("topology/refine.py", "transfer_domain"),
    "nucleation: frozen-pressure re-solve": ("topology/controller.py", "_resolve_mechanics"),
    "coupled step (monolithic)": ("coupler/api.py", "step"),
    "contact: band normals (§6.2 contact rule)": ("topology/contact.py", "band_normals"),
}


def _cumulative(stats: pstats.Stats, suffix: str, func: str) -> float:
    return sum(v[3] for k, v in stats.stats.items() if k[0].endswith(suffix) and k[2] == func)


class _StatePickler(pickle.Pickler):
    """Pickles a factorisation as its matrix (refactorised on load) and a SuperLU object as None."""

    def reducer_override(self, obj):
        import scipy.sparse.linalg as spla

        from components.fem import Factorization

        if isinstance(obj, Factorization):  # by reference to components.fem, not to this script
            return functools.partial(Factorization, spd=obj.spd, backend=obj._backend_request, ldl=obj.ldl), (obj._A,)
        if isinstance(obj, spla.SuperLU):
            return type(None), ()
        return NotImplemented


def save_state(path: Path, scene, ctl) -> None:
    """Pickle ``(scene, controller)`` to ``path`` (see the module docstring)."""
    buf = io.BytesIO()
    _StatePickler(buf, protocol=pickle.HIGHEST_PROTOCOL).dump((scene, ctl))
    path.write_bytes(buf.getvalue())


def load_state(path: Path):
    """``(scene, controller)`` from :func:`save_state`; the monolithic block factor is rebuilt at
    the next step."""
    scene, ctl = pickle.loads(path.read_bytes())
    coupler = ctl.simulation.coupler
    if hasattr(coupler, "_lu"):
        coupler._key = None  # its SuperLU factor was not saved
    return scene, ctl


def _angle_deg(u: np.ndarray, v: np.ndarray) -> float:
    """Angle between two directions [deg]; nan if either is zero."""
    nu, nv = float(np.hypot(*u)), float(np.hypot(*v))
    if nu == 0 or nv == 0:
        return float("nan")
    return float(np.degrees(np.arccos(np.clip(np.dot(u, v) / (nu * nv), -1.0, 1.0))))


class RefinementTrace:
    """Why each refinement happens: wraps ``topology.refine.refine_around`` and records, for every
    call that refines, the tips of ω (clusters of its cells closer than 2d), the distance of each
    tip to the points refined around before (in this run), the nearest coarse cell that triggered
    it, and the angle between the track direction (from the damage behind) and the direction to
    the candidate cells ω* = {D_T F < 0} ahead of the tip (within ``ahead`` of it)."""

    def __init__(self) -> None:
        self.rows: list[dict] = []
        self.coarse_nucleated: list[int] = []  # per nucleation: its cells coarser than the target size
        self._seen = np.empty((0, 2))

    def install(self) -> None:
        import topology.refine as tr

        inner = tr.refine_around

        def traced(controller, omega, td=None):
            row = self._before(controller, omega, td)
            res = inner(controller, omega, td)
            if res is not None:
                row["cells_after"] = int(res.simulation.domain.n_cells)
                self.rows.append(row)
                self._seen = np.vstack([self._seen, row.pop("_points")])
            return res

        tr.refine_around = traced
        self._count_coarse_nucleations()

    def _count_coarse_nucleations(self) -> None:
        """Record, at every nucleation, how many of its cells are coarser than the target size."""
        from topology.controller import TopologyController
        from topology.refine import refinement_lengths

        inner = TopologyController._nucleate
        coarse = self.coarse_nucleated

        def nucleate(controller, omega, *args, **kwargs):
            size = refinement_lengths(controller.settings).size
            coarse.append(int(np.count_nonzero(controller.simulation.domain.h_cells()[omega] > size * (1 + 1e-9))))
            return inner(controller, omega, *args, **kwargs)

        TopologyController._nucleate = nucleate

    def _before(self, controller, omega, td) -> dict:
        from scipy.spatial import cKDTree

        from topology.refine import refinement_lengths, refinement_points

        L = refinement_lengths(controller.settings)
        dom = controller.simulation.domain
        c = dom.centroids
        pts = c[omega]
        points = refinement_points(controller, omega, td)
        coarse = np.flatnonzero(dom.h_cells() > L.size * (1 + 1e-9))
        d_coarse, j = cKDTree(c[coarse]).query(pts, k=1)
        tips = _clusters(pts, 2.0 * L.diameter)
        behind = c[np.asarray(controller._damage, bool) & ~omega]
        star = ((controller.topological_derivative() if td is None else td) < 0) & ~omega
        out = []
        for t in tips:
            centre = pts[t].mean(axis=0)
            near_b = behind[np.hypot(*(behind - centre).T) <= 4.0 * L.diameter] if behind.size else behind
            track = centre - near_b.mean(axis=0) if len(near_b) else np.zeros(2)
            near_s = c[star][np.hypot(*(c[star] - centre).T) <= L.ahead] if star.any() else np.empty((0, 2))
            to_star = near_s.mean(axis=0) - centre if len(near_s) else np.zeros(2)
            k = int(np.argmin(d_coarse[t]))
            trig = c[coarse[j[t][k]]] - pts[t][k]
            prev = float(cKDTree(self._seen).query(centre)[0]) if self._seen.size else float("inf")
            out.append({"centre": centre.round(4).tolist(), "prev_dist_d": prev / L.diameter,
                        "coarse_dist_d": float(d_coarse[t][k]) / L.diameter,
                        "track_vs_trigger_deg": _angle_deg(track, trig),
                        "track_vs_candidates_deg": _angle_deg(track, to_star), "candidates_near": len(near_s)})
        return {"step": len(controller.mesh_history), "event": len(controller.events), "cells": int(dom.n_cells),
                "diameter": L.diameter, "omega": int(omega.sum()), "candidates": _candidate_census(controller, star),
                "tips": out, "_points": points}

    def event_rows(self, events: list, *, first: int) -> list[dict]:
        """The nucleations of the traced steps (``events``, the first numbered ``first``)."""
        return [{"event": first + k, "cells": int(e.cells.size), "coarse_cells": self.coarse_nucleated[k],
                 "centroids": e.centroids.round(4).tolist()} for k, e in enumerate(events)]


def _candidate_census(controller, star: np.ndarray) -> dict:
    """The candidate cells ω* (outside ω): how many, their area, how many are coarser than the
    target size and how many of those reach A_n alone, and their largest distance to the damage."""
    from scipy.spatial import cKDTree

    from topology.refine import refinement_lengths

    dom = controller.simulation.domain
    L = refinement_lengths(controller.settings)
    area, coarse = dom.areas, dom.h_cells() > L.size * (1 + 1e-9)
    damage = np.asarray(controller._damage, bool)
    far = cKDTree(dom.centroids[damage]).query(dom.centroids[star])[0].max() / L.diameter if star.any() else 0.0
    return {"cells": int(star.sum()), "area_m2": float(area[star].sum()), "coarse": int((star & coarse).sum()),
            "coarse_area_m2": float(area[star & coarse].sum()),
            "coarse_reaching_An": int((star & coarse & (area >= controller.settings.nucleation_area)).sum()),
            "largest_distance_to_damage_d": float(far)}


def _read_trace(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def trace_summary(rows: list[dict]) -> str:
    """Why the refinements of a trace happened. A tip whose own cells include a coarse cell (the
    trigger distance 0) is a *coarse candidate*: an ω* cell coarser than the target size selected as
    a front of its own; the other tips count as *near coarse* if a coarse cell lies within 1.5 d
    (the default trigger). For each coarse candidate: was a cell within 1 d of it nucleated by the
    nucleation that followed the refinement (the events of the trace)?"""
    refs = [r for r in rows if "tips" in r]
    tips = [t for r in refs for t in r["tips"]]
    if not tips:
        return "refinement trace: no refinement"
    events = {r["event"]: np.asarray(r["centroids"], dtype=float).reshape(-1, 2) for r in rows if "centroids" in r}
    d = _median_finite([t["prev_dist_d"] for t in tips if t["coarse_dist_d"] > 0])
    a = _median_finite([t["track_vs_candidates_deg"] for t in tips])
    on = sum(t["prev_dist_d"] <= 1.0 for t in tips if t["coarse_dist_d"] > 0)
    lone = [(r, t) for r in refs for t in r["tips"] if t["coarse_dist_d"] == 0]
    only_lone = sum(all(t["coarse_dist_d"] == 0 or t["coarse_dist_d"] > 1.5 for t in r["tips"]) for r in refs)
    taken = 0
    for r, t in lone:
        ev = events.get(r["event"])
        if ev is not None and ev.size and np.min(np.hypot(*(ev - np.asarray(t["centre"])).T)) <= 1.0 * r["diameter"]:
            taken += 1
    lone_d = _median_finite([t["prev_dist_d"] for _, t in lone])
    census = refs[0].get("candidates", {})
    coarse = [r["coarse_cells"] for r in rows if "coarse_cells" in r]
    return (f"refinement trace: {len(refs)} refinements, {len(tips)} tips ({len(tips) - len(lone)} crack tips, "
            f"{len(lone)} coarse candidates); {only_lone} refinements had no crack tip within 1.5 d of a coarse "
            f"cell; crack tips: median distance to the points refined before {d:.2f} d ({on} within 1 d), "
            f"median angle track / candidates {a:.0f} deg; coarse candidates: median distance to the points "
            f"refined before {lone_d:.1f} d, nucleated (a cell within 1 d) after their refinement: {taken}; "
            f"nucleated cells coarser than the target size: {sum(coarse)} in {sum(c > 0 for c in coarse)} of "
            f"{len(coarse)} nucleations; candidate cells at the first refinement: {census}")


def _median_finite(v: list[float]) -> float:
    a = np.asarray([x for x in v if np.isfinite(x)], dtype=float)
    return float(np.median(a)) if a.size else float("nan")


def _clusters(pts: np.ndarray, gap: float) -> list[np.ndarray]:
    """Indices of the clusters of ``pts`` (one crack tip each), as :func:`topology.refine.ahead_points`."""
    from topology.refine import tip_clusters

    n, label = tip_clusters(pts, gap)
    return [np.flatnonzero(label == i) for i in range(n)]


def _nucleated_points(path: Path) -> np.ndarray:
    """Centroids (n, 2) of every cell nucleated in the profiled steps of a ``--trace-refinements`` file."""
    rows = _read_trace(path)
    pts = [np.asarray(r["centroids"], dtype=float).reshape(-1, 2) for r in rows if "centroids" in r]
    return np.vstack(pts) if pts else np.empty((0, 2))


def compare_traces(a: Path, b: Path, diameter: float) -> str:
    """How far apart the nucleated cells of two traces are: for the cells of each, the distance to
    the nearest nucleated cell of the other, in inclusion diameters (median, 95th percentile,
    largest) and the share within one diameter."""
    from scipy.spatial import cKDTree

    pa, pb = _nucleated_points(a), _nucleated_points(b)
    if pa.size == 0 or pb.size == 0:
        return f"compare: {pa.shape[0]} / {pb.shape[0]} nucleated cells, nothing to compare"
    lines = [f"compare: {pa.shape[0]} nucleated cells in {a.name}, {pb.shape[0]} in {b.name}"]
    for name, x, y in ((a.name, pa, pb), (b.name, pb, pa)):
        dist = cKDTree(y).query(x)[0] / diameter
        lines.append(f"  {name} to the other: median {np.median(dist):.2f} d, 95 % {np.percentile(dist, 95):.2f} d, "
                     f"max {dist.max():.2f} d, within 1 d {100 * np.mean(dist <= 1.0):.1f} %")
    return "\n".join(lines)


def compare_damage(a, b) -> str:
    """How far apart the damage of two controllers (saved states, possibly on different meshes) is:
    the band length |ω|/δ of each and the length of each's damage farther than 1 d and 3 d from
    any damaged cell of the other (d the inclusion diameter)."""
    from scipy.spatial import cKDTree

    s = a.settings
    ma, mb = (c.damage > 0.5 for c in (a, b))
    ca, cb = a.simulation.domain.centroids[ma], b.simulation.domain.centroids[mb]
    aa, ab = a.simulation.domain.areas[ma], b.simulation.domain.areas[mb]
    lines = [f"damage: band length {a.damaged_length:.4f} m and {b.damaged_length:.4f} m "
             f"({ca.shape[0]} and {cb.shape[0]} cells)"]
    for name, x, w, y in (("first", ca, aa, cb), ("second", cb, ab, ca)):
        dist = cKDTree(y).query(x)[0] / s.diameter
        far1, far3 = (float(w[dist > k].sum()) / s.delta for k in (1.0, 3.0))
        lines.append(f"  {name}: {far1:.4f} m of band farther than 1 d from the other's damage, {far3:.4f} m "
                     f"farther than 3 d; largest distance {dist.max():.2f} d")
    return "\n".join(lines)


def _key_values(items: list[str]) -> dict:
    """``KEY=VALUE`` strings as a dict; values parsed as JSON (numbers, true/false, null) or kept as words."""
    kw = {}
    for item in items:
        key, _, value = item.partition("=")
        try:
            kw[key] = json.loads(value)
        except json.JSONDecodeError:
            kw[key] = value
    return kw


def _profiled_settings(settings, max_nucleations: int | None, refinement: list[str],
                       topology: list[str] = ()):
    """``settings`` with the cap of nucleations and the ``KEY=VALUE`` refinement and topology settings
    replaced (a field that the settings do not have raises TypeError)."""
    if max_nucleations is not None:
        settings = dataclasses.replace(settings, max_inner_iterations=max_nucleations)
    kw = _key_values(refinement)
    if kw:
        settings = dataclasses.replace(settings, refinement=dataclasses.replace(settings.refinement, **kw))
    kw = _key_values(list(topology))
    if kw:
        settings = dataclasses.replace(settings, **kw)
    return settings


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="insitu_uniaxial")
    ap.add_argument("--steps", type=int, default=16)
    ap.add_argument("--from-step", type=int, default=13, help="first profiled step (0-based)")
    ap.add_argument("--dump", type=Path, default=None, help="also write the raw pstats to this file")
    ap.add_argument("--no-profile", action="store_true",
                    help="time the steps without cProfile (its per-call CPU clock inflates them), no phases")
    ap.add_argument("--save-state", type=Path, default=None, help="pickle scene and controller at the end")
    ap.add_argument("--load-state", type=Path, default=None,
                    help="continue from a --save-state file (--scene and --from-step are ignored)")
    ap.add_argument("--max-nucleations", type=int, default=None,
                    help="cap of nucleations per profiled step (topology.max_inner_iterations)")
    ap.add_argument("--trace-refinements", type=Path, default=None,
                    help="write why each refinement of the profiled steps happened (JSON lines) to this file")
    ap.add_argument("--refinement", action="append", default=[], metavar="KEY=VALUE",
                    help="a topology.refinement setting for the profiled steps (SI value), repeatable")
    ap.add_argument("--topology", action="append", default=[], metavar="KEY=VALUE",
                    help="a TopologySettings field for the profiled steps (e.g. per_front=false), repeatable")
    ap.add_argument("--update-rows", type=int, default=None, metavar="N",
                    help="factor changes touching more rows are refactorised (components.fem.UPDATE_MAX_ROWS)")
    ap.add_argument("--block-update-rows", type=int, default=None, metavar="N",
                    help="the same for the monolithic block's factor (coupler.monolithic.BLOCK_UPDATE_ROWS)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="scene override (as tdfrac run --set), for a run from the start")
    ap.add_argument("--compare-traces", type=Path, nargs=2, default=None, metavar=("A", "B"),
                    help="compare the nucleated cells of two --trace-refinements files of the same steps and exit "
                         "(distances in inclusion diameters of --scene)")
    ap.add_argument("--compare-states", type=Path, nargs=2, default=None, metavar=("A", "B"),
                    help="compare the damage of two --save-state files and exit")
    a = ap.parse_args(argv)
    if a.compare_states is not None:
        print(compare_damage(*(load_state(path)[1] for path in a.compare_states)))
        return 0
    if a.compare_traces is not None:
        import topology
        from coupler.scene import load_scene

        d = topology.settings_from_scene(load_scene(ROOT / "scenes" / f"{a.scene}.toml", [])).diameter
        print(compare_traces(*a.compare_traces, diameter=d))
        for path in a.compare_traces:
            print(f"{path.name}: {trace_summary(_read_trace(path))}")
        return 0
    if a.load_state is not None:
        a.from_step = 0
    if a.steps < 1 or not (0 <= a.from_step < a.steps):
        ap.error(f"--steps {a.steps!r} / --from-step {a.from_step!r}: need 0 <= from-step < steps")
    if a.max_nucleations is not None and a.max_nucleations < 1:
        ap.error(f"--max-nucleations {a.max_nucleations!r}: need >= 1")
    if a.update_rows is not None:
        if a.update_rows < 0:
            ap.error(f"--update-rows {a.update_rows!r}: need >= 0")
        import components.fem

        components.fem.UPDATE_MAX_ROWS = a.update_rows  # the whole run (set before any factor exists)
    if a.block_update_rows is not None:
        if a.block_update_rows < 0:
            ap.error(f"--block-update-rows {a.block_update_rows!r}: need >= 0")
        import coupler.monolithic

        coupler.monolithic.BLOCK_UPDATE_ROWS = a.block_update_rows  # read at each block refresh
    if a.load_state is not None:
        scene, ctl = load_state(a.load_state)
    else:
        import topology
        from coupler.build import build_simulation
        from coupler.scene import load_scene

        scene = load_scene(ROOT / "scenes" / f"{a.scene}.toml", a.overrides)
        ctl = topology.build_controller(scene, build_simulation(scene))
    try:  # bad --refinement / --topology keys fail now, not after the unprofiled steps
        _profiled_settings(ctl.settings, a.max_nucleations, a.refinement, a.topology)
    except (TypeError, ValueError) as exc:
        ap.error(f"--refinement/--topology: {exc}")
    trace = RefinementTrace() if a.trace_refinements is not None else None
    n_events = 0  # events before the profiled steps
    sim = ctl.simulation
    done = len(ctl.mesh_history) - 1 if a.load_state is not None else 0  # steps before this run
    prof = cProfile.Profile(time.process_time)
    for k in range(a.steps):
        t1, c1 = time.perf_counter(), time.process_time()
        if k == a.from_step:
            ctl.settings = _profiled_settings(ctl.settings, a.max_nucleations, a.refinement, a.topology)
            n_events = len(ctl.events)
            if trace is not None:
                trace.install()
        if k >= a.from_step and not a.no_profile:
            prof.enable()
        report = sim.step(scene.time.dt)
        ctl.after_step(sim, report)
        prof.disable()
        sim = ctl.simulation
        print(f"step {done + k + 1}: wall {time.perf_counter() - t1:.2f} s, CPU {time.process_time() - c1:.2f} s, "
              f"events {len(ctl.events)}, refinements {ctl.refinements}, cells {sim.domain.n_cells}, "
              f"band length {ctl.damaged_length:.4f} m", flush=True)
    if a.save_state is not None:
        save_state(a.save_state, scene, ctl)
    if trace is not None:
        rows = trace.rows + trace.event_rows(ctl.events[n_events:], first=n_events)
        a.trace_refinements.write_text("".join(json.dumps(r) + "\n" for r in rows))
        print(trace_summary(rows))
    if a.no_profile:
        return 0
    stats = pstats.Stats(prof)
    if a.dump is not None:
        stats.dump_stats(a.dump)
    total = stats.total_tt
    print(f"profiled CPU time: {total:.1f} s")
    for name, (suffix, func) in PHASES.items():
        t = _cumulative(stats, suffix, func)
        print(f"  {name}: {t:.1f} s ({100 * t / total:.0f} %)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

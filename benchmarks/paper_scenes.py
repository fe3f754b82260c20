"""Run the seed's examples (N = 200 increments) and the Griffith scene; record results and wall time.

Usage::

    python benchmarks/paper_scenes.py [--scenes NAME ...] [--out DIR] [--docs docs]

For every scene this runs ``coupler.run.run`` in-process (the CLI path), then writes

* ``<docs>/paper-results.json``: critical pressure, nucleation time, damaged area, events,
  refinements, cells, wall time and status per scene (merged with earlier entries);
* ``<docs>/figures/damage_<scene>.png``: the final damage, zoomed on the damaged region;
* for the stratified cases, a flow-only run at constant well pressure (8 MPa, topology
  off) and the time at which the pressure field is steady (every node within 1 % of the
  final field), the paper's "steady state after about 15 hours".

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


def _last_fields(out: Path):
    import meshio

    files = sorted((out / "fields").glob("*.vtu"))
    return meshio.read(files[-1]) if files else None


def damage_figure(out: Path, name: str, path: Path) -> None:
    """Final damage (cells), zoomed on the damaged cells with a margin."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.tri import Triangulation

    m = _last_fields(out)
    if m is None:
        return
    tri = m.cells_dict["triangle"]
    dmg = np.asarray(m.cell_data["damage"][0], dtype=float)
    x, y = m.points[:, 0], m.points[:, 1]
    T = Triangulation(x, y, tri)
    fig, ax = plt.subplots(figsize=(5.5, 5))
    ax.tripcolor(T, facecolors=dmg, cmap="Greys", vmin=0, vmax=1, edgecolors="none")
    hit = tri[dmg > 0.5].ravel()
    if hit.size:
        x0, x1, y0, y1 = x[hit].min(), x[hit].max(), y[hit].min(), y[hit].max()
        pad = 0.15 * max(x1 - x0, y1 - y0) + 0.05
        cx, cy, r = 0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * max(x1 - x0, y1 - y0) + pad
        ax.set_xlim(cx - r, cx + r)
        ax.set_ylim(cy - r, cy + r)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{name}: damage at the end ({tri.shape[0]} cells)")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)


def steady_time(scene_path: Path, out: Path) -> float | None:
    """Constant well pressure 8 MPa, no topology: first output time with every probe within 1 % of its end value."""
    from coupler.run import run
    from coupler.scene import load_scene

    scene = load_scene(scene_path, [
        "schedule.p0='8 MPa'", "schedule.rate='0 MPa/h'", "topology.enabled=false", "time.steps=96",
        "output.every=1", "output.vtu=false", "output.figures=false", "output.checkpoint_every=0"])
    res = run(scene, out)
    names = list(res.probes)
    final = np.array([res.probes[n][-1] for n in names])
    vals = np.stack([res.probes[n] for n in names], axis=1)
    ok = np.all(np.abs(vals - final) <= 0.01 * np.abs(final).max(), axis=1)
    # first time after which every later sample stays within 1 %
    bad = np.flatnonzero(~ok)
    i = 0 if bad.size == 0 else bad[-1] + 1
    return float(res.times[i]) if i < len(res.times) else None


def run_scene(name: str, out_root: Path, docs: Path) -> dict:
    from coupler.run import run
    from coupler.scene import load_scene

    path = ROOT / "scenes" / f"{name}.toml"
    out = out_root / name
    t0 = time.perf_counter()
    entry: dict = {"scene": f"scenes/{name}.toml", "paper": PAPER.get(name, {})}
    try:
        res = run(load_scene(path), out)
        s = res.summary
        topo = s.get("topology", {}) or {}
        entry.update(status=s["status"], steps=s["steps"], critical_pressure_Pa=s["critical_pressure_Pa"],
                     nucleation_time_s=s["nucleation_time_s"], damaged_area_m2=s["damaged_area_m2"],
                     events=s["events"], refinements=topo.get("refinements"), cells_end=topo.get("mesh_cells"),
                     kappa_J_m3=topo.get("kappa_J_m3"), coupling_iterations=int(np.sum(s["coupling_iterations"])))
        damage_figure(out, name, docs / "figures" / f"damage_{name}.png")
    except Exception as exc:  # record the failure, keep going with the other scenes
        entry.update(status="failed", error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc(limit=3))
    entry["wall_time_s"] = time.perf_counter() - t0
    if name.startswith("stratified"):
        t1 = time.perf_counter()
        try:
            entry["steady_state_s"] = steady_time(path, out_root / f"{name}_steady")
        except Exception as exc:
            entry["steady_state_error"] = f"{type(exc).__name__}: {exc}"
        entry["steady_wall_time_s"] = time.perf_counter() - t1
    return entry


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="*", default=list(PAPER))
    ap.add_argument("--out", default="/tmp/tdfrac-paper")
    ap.add_argument("--docs", default=str(ROOT / "docs"))
    ap.add_argument("--results", default=None, help="results JSON (default: DOCS/paper-results.json)")
    a = ap.parse_args(argv)
    docs = Path(a.docs)
    results_path = Path(a.results) if a.results else docs / "paper-results.json"
    results = json.loads(results_path.read_text()) if results_path.exists() else {}
    for name in a.scenes:
        print(f"== {name}", flush=True)
        entry = run_scene(name, Path(a.out), docs)
        results[name] = entry
        print(json.dumps({k: v for k, v in entry.items() if k != "traceback"}, indent=1), flush=True)
        docs.mkdir(parents=True, exist_ok=True)
        results_path.write_text(json.dumps(results, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

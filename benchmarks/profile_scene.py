"""Where a topology scene's time goes: cProfile of a few coupling steps, grouped by phase.

Usage::

    python benchmarks/profile_scene.py [--scene insitu_uniaxial] [--steps 16] [--from-step 13]

Runs the runner's loop (as ``benchmarks/paper_scenes.py``) for ``--steps`` steps and profiles
the steps from ``--from-step`` on (the first nucleations of the §6.1 scenes are at step 14,
1-based). Prints per step the wall and CPU time, events, refinements and cells, then the CPU
share of the phases: mesh rebuilds after a refinement (assembly, setup factorisation,
refinement and transfer), nucleation re-solves (factor update or refactorisation, solves), the
coupled step and the rest. Numbers are of this machine and of the installed sparse backend.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: phases by the function whose cumulative time they are (file suffix, function name)
PHASES = {
    "refinement: rebuild (assembly, setup factorisation)": ("topology/refine.py", "rebuild_simulation"),
    "refinement: mesh refinement": ("topology/refine.py", "refine_mesh_near"),
    "refinement: transfer of cells, boundaries, pressure": ("topology/refine.py", "transfer_domain"),
    "nucleation: frozen-pressure re-solve": ("topology/controller.py", "_resolve_mechanics"),
    "coupled step (monolithic)": ("coupler/api.py", "step"),
}


def _cumulative(stats: pstats.Stats, suffix: str, func: str) -> float:
    return sum(v[3] for k, v in stats.stats.items() if k[0].endswith(suffix) and k[2] == func)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="insitu_uniaxial")
    ap.add_argument("--steps", type=int, default=16)
    ap.add_argument("--from-step", type=int, default=13, help="first profiled step (0-based)")
    ap.add_argument("--dump", type=Path, default=None, help="also write the raw pstats to this file")
    a = ap.parse_args(argv)
    if a.steps < 1 or not (0 <= a.from_step < a.steps):
        ap.error(f"--steps {a.steps!r} / --from-step {a.from_step!r}: need 0 <= from-step < steps")
    import topology
    from coupler.build import build_simulation
    from coupler.scene import load_scene

    scene = load_scene(ROOT / "scenes" / f"{a.scene}.toml", [])
    ctl = topology.build_controller(scene, build_simulation(scene))
    sim = ctl.simulation
    prof = cProfile.Profile(time.process_time)
    for k in range(a.steps):
        t1, c1 = time.perf_counter(), time.process_time()
        if k >= a.from_step:
            prof.enable()
        report = sim.step(scene.time.dt)
        ctl.after_step(sim, report)
        prof.disable()
        sim = ctl.simulation
        print(f"step {k + 1}: wall {time.perf_counter() - t1:.2f} s, CPU {time.process_time() - c1:.2f} s, "
              f"events {len(ctl.events)}, refinements {ctl.refinements}, cells {sim.domain.n_cells}", flush=True)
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

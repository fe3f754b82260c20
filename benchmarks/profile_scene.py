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

``--save-state FILE`` pickles the scene and the controller (with its simulation) after the
last step; ``--load-state FILE`` continues from such a file for ``--steps`` more steps, all
profiled. Factorisations are not picklable: the file holds their matrices, and loading
factorises them afresh (a fresh factor where the saved run had an updated one, equal to
rounding), so a continued run is a cost proxy, not a bit-for-bit continuation.
``--max-nucleations`` lowers the cap of nucleations per step (``topology.max_inner_iterations``)
for the profiled steps: a late step of the §6.1 scenes takes 100 nucleations and minutes, and its
first few nucleations are the same path at the same mesh size.
"""

from __future__ import annotations

import argparse
import cProfile
import dataclasses
import functools
import io
import pickle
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
            return functools.partial(Factorization, spd=obj.spd, backend=obj._backend_request), (obj._A,)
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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="insitu_uniaxial")
    ap.add_argument("--steps", type=int, default=16)
    ap.add_argument("--from-step", type=int, default=13, help="first profiled step (0-based)")
    ap.add_argument("--dump", type=Path, default=None, help="also write the raw pstats to this file")
    ap.add_argument("--save-state", type=Path, default=None, help="pickle scene and controller at the end")
    ap.add_argument("--load-state", type=Path, default=None,
                    help="continue from a --save-state file (--scene and --from-step are ignored)")
    ap.add_argument("--max-nucleations", type=int, default=None,
                    help="cap of nucleations per profiled step (topology.max_inner_iterations)")
    a = ap.parse_args(argv)
    if a.load_state is not None:
        a.from_step = 0
    if a.steps < 1 or not (0 <= a.from_step < a.steps):
        ap.error(f"--steps {a.steps!r} / --from-step {a.from_step!r}: need 0 <= from-step < steps")
    if a.max_nucleations is not None and a.max_nucleations < 1:
        ap.error(f"--max-nucleations {a.max_nucleations!r}: need >= 1")
    if a.load_state is not None:
        scene, ctl = load_state(a.load_state)
    else:
        import topology
        from coupler.build import build_simulation
        from coupler.scene import load_scene

        scene = load_scene(ROOT / "scenes" / f"{a.scene}.toml", [])
        ctl = topology.build_controller(scene, build_simulation(scene))
    sim = ctl.simulation
    done = len(ctl.mesh_history) - 1 if a.load_state is not None else 0  # steps before this run
    prof = cProfile.Profile(time.process_time)
    for k in range(a.steps):
        t1, c1 = time.perf_counter(), time.process_time()
        if k == a.from_step and a.max_nucleations is not None:
            ctl.settings = dataclasses.replace(ctl.settings, max_inner_iterations=a.max_nucleations)
        if k >= a.from_step:
            prof.enable()
        report = sim.step(scene.time.dt)
        ctl.after_step(sim, report)
        prof.disable()
        sim = ctl.simulation
        print(f"step {done + k + 1}: wall {time.perf_counter() - t1:.2f} s, CPU {time.process_time() - c1:.2f} s, "
              f"events {len(ctl.events)}, refinements {ctl.refinements}, cells {sim.domain.n_cells}", flush=True)
    if a.save_state is not None:
        save_state(a.save_state, scene, ctl)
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

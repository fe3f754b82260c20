"""CPU cost of one crack-tip refinement and rebuild of the simulation, by phase, at ~1e5 cells.

Usage::

    python benchmarks/rebuild_cost.py [--scene insitu_uniaxial] [--branch 0.8] [--width 0.1]
                                      [--repeats 3] [--warmup 1] [--monolithic | --factor]

Builds the scene's simulation and topology controller, grows the mesh once to the size of the
§6.1 runs after their first nucleations (about 1e5 cells: refined to δ/4 within ``--width`` of
two straight vertical branches of length ``--branch`` from the fault tips, adopted by the
controller), then
times ``topology.refine.refine_around`` for one nucleation-sized set of cells just ahead of the
upper branch, ``--repeats`` times from the same state (``refine_around`` does not change the
controller), with one BLAS thread as ``TopologyController.after_step`` runs it. Prints, per
phase, the median CPU time (``time.process_time``) over the repeats:
the mesh refinement (``refine_mesh_near``), the transfer of cells and boundaries
(``transfer_domain``), the pressure interpolation (``interpolate_p1``) and the rebuild of the
simulation (``rebuild_simulation``: assembly of the operators, mechanics equilibration, coupler
initialisation), with the rebuild's own split into mechanics assembly, flow assembly and
factorisations. Numbers are of this machine and of the installed sparse backend.

``--branch 3.0`` grows the mesh to about 2.7e5 cells, the size of the late §6.1 steps (82–83).

``--monolithic`` times instead the factorisation of the monolithic block system of the grown
mesh's next coupled step (``coupler.monolithic.MonolithicCoupler._assemble``: the symmetrically
scaled quasi-definite matrix, SuperLU with a symmetric ordering and no pivoting) against
CHOLMOD's simplicial LDLᵀ of the same matrix (which accepts the negative pivots of the pressure
block) with its AMD and METIS orderings: CPU time, relative residual of one solve and the
difference of the solutions.

``--factor`` times the CHOLMOD factorisation of the grown mesh's reduced stiffness, split into
the symbolic analysis (``analyze``, AMD) and the numeric factorisation (``cholesky_inplace``),
and names the BLAS library CHOLMOD runs on (from ``/proc/self/maps``): the numeric part is
dense supernodal kernels, so it depends on that library (``LD_LIBRARY_PATH`` can point this one
process at another ``libblas.so.3``).

``--warmup`` repeats run first, untimed: on this machine (a Firecracker VM) the first touch of
memory the VM has not used before costs 30–100 µs per 4 KiB page, kernel time that
``process_time`` counts, so the first rebuilds of a process pay up to a second more for the same
work. A long run reuses its memory, so the warm numbers are the ones of a rebuild in the middle
of a run; ``--warmup 0`` shows the cold ones.
"""

from __future__ import annotations

import argparse
import functools
import os
import platform
import statistics
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

import numpy as np
import scipy
import skfem

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: timed functions: (label, module, attribute); wrapped for the measurement only
TIMED = (
    ("refine_mesh_near", "topology.refine", "refine_mesh_near"),
    ("transfer_domain", "topology.refine", "transfer_domain"),
    ("interpolate_p1", "topology.refine", "interpolate_p1"),
    ("rebuild_simulation", "topology.refine", "rebuild_simulation"),
    ("  mechanics assembly", "components.mechanics.solver", "MechanicsSolver._assemble_operators"),
    ("  flow assembly", "components.flow.solver", "FlowSolver._assemble_operators"),
    ("  factorisations (Factorization)", "components.fem", "Factorization.__init__"),
)


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _wrap(totals: dict[str, float], label: str, fn: Callable) -> Callable:
    @functools.wraps(fn)
    def timed(*args, **kwargs):
        c = time.process_time()
        try:
            return fn(*args, **kwargs)
        finally:
            totals[label] += time.process_time() - c
    return timed


def _owner(module: str, attr: str) -> tuple[object, str]:
    """The object holding ``attr`` (``"Class.method"`` or a function name) in ``module``."""
    import importlib

    owner: object = importlib.import_module(module)
    *path, name = attr.split(".")
    for part in path:
        owner = getattr(owner, part)
    return owner, name


def install_timers(totals: dict[str, float]) -> None:
    """Wrap the functions of :data:`TIMED` so that their CPU time adds up in ``totals``."""
    for label, module, attr in TIMED:
        owner, name = _owner(module, attr)
        setattr(owner, name, _wrap(totals, label, getattr(owner, name)))


def restore_timers() -> None:
    """Undo :func:`install_timers`."""
    for _, module, attr in TIMED:
        owner, name = _owner(module, attr)
        fn = getattr(owner, name)
        setattr(owner, name, getattr(fn, "__wrapped__", fn))


def grown_controller(scene_name: str, branch: float, width: float):
    """The scene's controller after its mesh was refined to δ/4 within ``width`` of two vertical
    branches of length ``branch`` from the fault tips; returns it and the upper branch's end."""
    import topology
    from coupler.build import build_simulation
    from coupler.scene import load_scene
    from topology.refine import RefinementResult, interpolate_p1, rebuild_simulation, refine_mesh_near, transfer_domain

    scene = load_scene(ROOT / "scenes" / f"{scene_name}.toml", [])
    ctl = topology.build_controller(scene, build_simulation(scene))
    f = scene.fault
    tip = 0.5 * f.length * np.array([np.cos(np.radians(f.angle)), np.sin(np.radians(f.angle))])
    upper, lower = np.asarray(f.center) + tip, np.asarray(f.center) - tip
    s = np.arange(0.0, branch + 1e-12, 0.5 * ctl.settings.diameter)
    pts = np.vstack([upper + np.outer(s, [0.0, 1.0]), lower - np.outer(s, [0.0, 1.0])])
    sim = ctl.simulation
    mesh = refine_mesh_near(sim.domain.mesh, pts, radius=width, size=ctl.settings.delta / 4.0)
    dom, parent = transfer_domain(sim.domain, mesh)
    material = sim.material.subset(parent)
    inputs = ctl.cell_inputs(damage=ctl._damage[parent], sim=_View(material))
    pressure = interpolate_p1(sim.domain.mesh, sim.flow.get("pressure"), mesh.p)
    new = rebuild_simulation(sim, domain=dom, material=material, parent=parent, cell_inputs=inputs,
                             pressure=pressure, time=sim.time)
    ctl._adopt(RefinementResult(simulation=new, parent=parent))
    return ctl, upper + np.array([0.0, branch])


class _View:
    def __init__(self, material) -> None:
        self.material = material


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="insitu_uniaxial")
    ap.add_argument("--branch", type=float, default=0.8, help="length of each branch [m]")
    ap.add_argument("--width", type=float, default=0.1, help="half-width of the refined branches [m]")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=1, help="untimed repeats first (see below)")
    ap.add_argument("--monolithic", action="store_true", help="time the monolithic block factorisations")
    ap.add_argument("--factor", action="store_true", help="time CHOLMOD's analysis and numeric factorisation")
    a = ap.parse_args(argv)
    if a.repeats < 1 or a.warmup < 0 or not (a.branch > 0 and a.width > 0):
        ap.error(f"--repeats {a.repeats!r} must be >= 1, --warmup {a.warmup!r} >= 0, --branch {a.branch!r} "
                 f"and --width {a.width!r} > 0")
    from components.fem import factorization_counts
    from components.threads import single_blas_thread
    from topology.refine import refine_around

    ctl, end = grown_controller(a.scene, a.branch, a.width)
    if a.factor:
        return mechanics_factorisation(ctl, a.repeats)
    if a.monolithic:
        from coupler.scene import load_scene

        return monolithic_factorisations(ctl, a.repeats, load_scene(ROOT / "scenes" / f"{a.scene}.toml", []).time.dt)
    dom = ctl.simulation.domain
    d = ctl.settings.diameter
    # one nucleation-sized inclusion just beyond the refined strip (its cells are coarser)
    omega = np.hypot(*(dom.centroids - (end + np.array([0.0, a.width - 0.5 * d]))).T) <= 0.5 * d
    print(f"machine: {_cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"numpy {np.__version__}, scipy {scipy.__version__}, scikit-fem {skfem.__version__}; "
          f"1-min load average at start {os.getloadavg()[0]:.1f}")
    print(f"mesh before the timed refinement: {dom.n_cells} cells, {dom.n_nodes} nodes; "
          f"inclusion of {int(omega.sum())} cells")
    runs: list[dict[str, float]] = []
    cells = n_factor = 0
    for _ in range(a.warmup):  # the VM's first touch of fresh memory costs up to 0.1 ms per page
        with single_blas_thread():
            refine_around(ctl, omega)
    for _ in range(a.repeats):
        totals: dict[str, float] = defaultdict(float)
        install_timers(totals)
        n0 = factorization_counts()["factorizations"]
        c = time.process_time()
        with single_blas_thread():  # as TopologyController.after_step runs it
            res = refine_around(ctl, omega)
        totals["total refine_around"] = time.process_time() - c
        n_factor = factorization_counts()["factorizations"] - n0
        restore_timers()
        if res is None:
            raise RuntimeError("rebuild_cost: the timed inclusion did not trigger a refinement")
        cells = res.simulation.domain.n_cells
        del res  # as in a run: the old simulation and the one being built are alive, no third
        runs.append(dict(totals))
    print(f"1-min load average at end {os.getloadavg()[0]:.1f}")
    print(f"refined mesh: {cells} cells; factorisations per rebuild: {n_factor}; CPU seconds, "
          f"median of {a.repeats}:")
    for label in [t[0] for t in TIMED] + ["total refine_around"]:
        vals = [r.get(label, 0.0) for r in runs]
        print(f"  {label:34s} {statistics.median(vals):7.3f}   ({', '.join(f'{v:.3f}' for v in vals)})")
    return 0


def _scaled_block_matrix(coupler, dt: float):
    """The matrix ``MonolithicCoupler._assemble`` factorises (scaled, CSC), as it builds it."""
    import scipy.sparse as sp

    coupler._key = None
    coupler._assemble(dt)
    free = coupler._free
    J = sp.bmat([[coupler._Kr, -coupler._Br[:, free]],
                 [-coupler._Br[:, free].T, -coupler._S[free][:, free]]]).tocsc()
    D = sp.diags(coupler._scale)
    return (D @ J @ D).tocsc()


def _blas_libraries() -> list[str]:
    """The BLAS and LAPACK shared libraries mapped into this process, less numpy's and scipy's own."""
    names = set()
    for line in Path("/proc/self/maps").read_text().splitlines():
        path = line.split()[-1]
        if ("blas" in path.lower() or "lapack" in path.lower()) and "site-packages" not in path:
            names.add(path)
    return sorted(names)


def mechanics_factorisation(ctl, repeats: int) -> int:
    """Print the CPU time of CHOLMOD's analysis and numeric factorisation of the reduced stiffness."""
    from components.threads import single_blas_thread

    try:
        from sksparse.cholmod import analyze
    except ImportError:
        print("scikit-sparse is not installed: nothing to time")
        return 0
    m = ctl.simulation.mechanics
    A = m._reduced_stiffness()
    with single_blas_thread():
        an, nu = [], []
        for _ in range(repeats):
            c = time.process_time()
            f = analyze(A)
            an.append(time.process_time() - c)
            c = time.process_time()
            f.cholesky_inplace(A)
            nu.append(time.process_time() - c)
    print(f"reduced stiffness: {ctl.simulation.domain.n_cells} cells, {A.shape[0]} unknowns, {A.nnz} entries, "
          f"factor {f.L().nnz} entries; BLAS: {', '.join(_blas_libraries())}")
    print(f"  analysis {statistics.median(an):.3f} s, numeric {statistics.median(nu):.3f} s "
          f"(CPU, median of {repeats})")
    return 0


def monolithic_factorisations(ctl, repeats: int, dt: float) -> int:
    """Print the CPU time of SuperLU and of CHOLMOD's simplicial LDLᵀ on the monolithic matrix."""
    import scipy.sparse.linalg as spla

    from components.threads import single_blas_thread

    try:
        from sksparse.cholmod import analyze, cholesky
    except ImportError:
        print("scikit-sparse is not installed: nothing to compare")
        return 0
    sim = ctl.simulation
    with single_blas_thread():
        A = _scaled_block_matrix(sim.coupler, float(dt))
        b = np.random.default_rng(0).standard_normal(A.shape[0])
        print(f"monolithic matrix: {sim.domain.n_cells} cells, {A.shape[0]} unknowns, {A.nnz} entries; "
              f"CPU seconds, median of {repeats}; residual |b - Ax|/|b| of one solve")

        def superlu():
            return spla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                             options={"SymmetricMode": True}).solve

        def superlu_metis():  # SuperLU in a METIS order computed by CHOLMOD (once per mesh in a run)
            perm = analyze(A, ordering_method="metis").P()
            lu = spla.splu(A[perm][:, perm].tocsc(), permc_spec="NATURAL", diag_pivot_thresh=0.0,
                           options={"SymmetricMode": True})
            inv = np.argsort(perm)
            return lambda r: lu.solve(r[perm])[inv]

        variants = {"SuperLU (MMD_AT_PLUS_A, no pivoting)": superlu,
                    "SuperLU in METIS order, with the ordering": superlu_metis}
        for order in ("amd", "metis"):
            variants[f"CHOLMOD simplicial LDLt ({order})"] = (
                lambda o=order: cholesky(A, mode="simplicial", ordering_method=o))
        ref = None
        for label, make in variants.items():
            times = []
            for _ in range(repeats):
                c = time.process_time()
                solve = make()
                times.append(time.process_time() - c)
            x = np.asarray(solve(b))
            res = float(np.linalg.norm(b - A @ x) / np.linalg.norm(b))
            if ref is None:
                ref, diff = x, ""
            else:
                diff = f", |x - x_SuperLU|/|x_SuperLU| {np.linalg.norm(x - ref) / np.linalg.norm(ref):.1e}"
            print(f"  {label:44s} factor {statistics.median(times):7.3f} s  residual {res:.1e}{diff}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

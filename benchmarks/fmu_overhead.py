"""Wall time of a coupled run through FMUs against the same run in-process (issue 5 benchmark).

The scene is a loaded, top-drained square with log-normal permeability on an ``n × n`` grid
of P1 triangles ((n+1)² nodes; n = 99 gives 10 000 nodes). The same fixed-stress
coupler (Anderson acceleration) runs

* in-process: :meth:`coupler.Simulation.build` on :class:`MechanicsSolver`/:class:`FlowSolver`;
* through FMUs: :func:`fmu.export.export_all`, then :func:`coupler.fmu_adapter.open_fmu_pair`
  and :func:`coupler.fmu_adapter.fmu_simulation` (FMI 2 and/or FMI 3), with either exchange
  path of :class:`coupler.fmu_adapter.FmuComponent`: ``fmi`` (plain ``fmi2SetReal``/``GetReal``,
  ``fmi3Set/GetFloat64`` — what any importer does) and ``direct`` (the same-interpreter fast
  path to the FMU's tdfrac facade).

Two scenarios: ``plain`` (fixed material: after the first step every coupling iteration is
two back-substitutions with reused factorisations, the lightest possible compute) and
``damage`` (a damaged band widens between steps through ``set_cell_inputs``, as the topology
controller does on a fixed mesh, so both components refactorise every step).

Reported per path: export and load times (one-off), initialisation, stepping time (wall and
process CPU), the stepping ratio FMU / in-process (target ≤ 1.15), the time spent in the
adapter's FMI calls other than ``doStep`` (transfers and state handling), the iteration
counts and the largest relative field difference. Each path runs ``--repeat`` times, order
alternated, and the median is reported (the machine is shared; timings are noisy). BLAS runs
single-threaded (``--threads``) so that other jobs on the machine do not oversubscribe it.

Usage::

    python benchmarks/fmu_overhead.py --n 99 --steps 5 --fmi 2 3 --exchange fmi direct --out docs
"""

from __future__ import annotations

import os
import sys

if __name__ == "__main__":  # before numpy is imported
    _threads = sys.argv[sys.argv.index("--threads") + 1] if "--threads" in sys.argv else "1"
    for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_var, _threads)

import argparse
import csv
import functools
import platform
import shutil
import subprocess
import tempfile
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from components.flow import FlowParams
from components.materials import PoroMaterial
from components.mechanics import Fixed, MechanicsParams, Roller, Traction
from components.mesh import rectangle
from coupler import CouplingSettings, Simulation
from coupler.fmu_adapter import FmuComponent, FmuError, fmu_simulation, open_fmu_pair
from fmu.export import export_all
from fmu.spec import ComponentSpec

FIELDS = ("pressure", "mean_total_stress", "displacement")


def make_spec(n: int) -> ComponentSpec:
    """Loaded square [0, 1]², drained on top, rollers on the sides, log-normal permeability."""
    d = rectangle(1.0, 1.0, 1.0 / n, nx=n, ny=n)
    rng = np.random.default_rng(12345)
    m = d.n_cells
    mat = PoroMaterial(E=np.full(m, 1e8), nu=np.full(m, 0.25), alpha=np.full(m, 0.9),
                       biot_modulus=np.full(m, 2e9), permeability=1e-13 * np.exp(rng.normal(0.0, 0.5, m)),
                       viscosity=1e-3)
    mech = MechanicsParams(boundary_conditions=(
        Fixed(boundary="bottom"), Roller(boundary="left"), Roller(boundary="right"),
        Traction(boundary="top", traction=(0.0, -1e5))))
    return ComponentSpec(domain=d, material=mat, mechanics=mech, flow=FlowParams(drained=("top",)),
                         metadata={"scene": f"benchmark-square-{n}"})


@dataclass
class Run:
    """Timings [s] and results of one run."""

    path: str
    init: float
    steps: float
    steps_cpu: float
    iterations: list[int]
    fields: dict[str, np.ndarray]
    fmi_calls: dict[str, float] = field(default_factory=dict)


def damage_schedule(spec: ComponentSpec):
    """``on_step`` callback widening a horizontal damaged band (ρ = 0.5) by one cell row per step."""
    y = spec.domain.centroids[:, 1]
    h = float(spec.domain.h_cells().min())

    def on_step(sim: Simulation, report) -> None:
        k = len(sim.reports)
        rho = np.where(np.abs(y - 0.5) < k * h, 0.5, 1.0)
        sim.set_cell_inputs(stiffness_factor=rho)

    return on_step


def _run_in_process(spec: ComponentSpec, coupling: CouplingSettings, dt: float, n_steps: int,
                    on_step=None) -> Run:
    t0 = time.perf_counter()
    sim = Simulation.build(spec.domain, spec.material, spec.mechanics, spec.flow, coupling)
    t1, c1 = time.perf_counter(), time.process_time()
    sim.run(dt=dt, n_steps=n_steps, on_step=on_step)
    t2, c2 = time.perf_counter(), time.process_time()
    return Run("in-process", t1 - t0, t2 - t1, c2 - c1, sim.iterations, {f: sim.field(f) for f in FIELDS})


class _CallTimer:
    """Accumulates wall time per FmuComponent method (instrumentation of the benchmark only)."""

    METHODS = ("set", "get", "get_state", "set_state", "do_step")

    def __init__(self) -> None:
        self.total: dict[str, float] = defaultdict(float)
        self._saved = {}

    def __enter__(self) -> _CallTimer:
        for name in self.METHODS:
            orig = getattr(FmuComponent, name)
            self._saved[name] = orig

            @functools.wraps(orig)
            def wrapper(comp, *a, _orig=orig, _name=name, **k):
                t = time.perf_counter()
                try:
                    return _orig(comp, *a, **k)
                finally:
                    self.total[_name] += time.perf_counter() - t

            setattr(FmuComponent, name, wrapper)
        return self

    def __exit__(self, *exc: object) -> None:
        for name, orig in self._saved.items():
            setattr(FmuComponent, name, orig)


def _run_fmu(folder: Path, version: int, exchange: str, coupling: CouplingSettings, dt: float, n_steps: int,
             on_step=None) -> tuple[Run, float]:
    t0 = time.perf_counter()
    mech, flow = open_fmu_pair(folder, exchange=exchange)
    t1 = time.perf_counter()
    if mech.exchange != exchange or flow.exchange != exchange:
        raise RuntimeError(f"asked for exchange {exchange!r}, got {mech.exchange!r}/{flow.exchange!r}")
    try:
        with _CallTimer() as timer:
            sim = fmu_simulation(mech, flow, coupling)
            t2, c2 = time.perf_counter(), time.process_time()
            timer.total.clear()
            sim.run(dt=dt, n_steps=n_steps, on_step=on_step)
            t3, c3 = time.perf_counter(), time.process_time()
        fields = {f: sim.field(f) for f in FIELDS}
        return (Run(_path_name(version, exchange), t2 - t1, t3 - t2, c3 - c2, sim.iterations, fields,
                    dict(timer.total)), t1 - t0)
    finally:
        mech.close()
        flow.close()


def _reused(folder: Path, spec: ComponentSpec):
    """The export in ``folder`` if it holds both FMUs for this spec's mesh and parameters, else None."""
    from types import SimpleNamespace

    mech, flow = folder / "mechanics.fmu", folder / "flow.fmu"
    if not (mech.exists() and flow.exists()):
        return None
    try:
        with FmuComponent(mech, exchange="fmi") as comp:
            same = comp.spec.sha256() == spec.sha256()
    except FmuError as e:  # e.g. exported by other tdfrac code (the bundle check refuses it)
        raise SystemExit(f"--export-dir {folder.parent}: cannot reuse {folder} ({e}); delete it") from None
    if not same:
        raise SystemExit(f"--export-dir {folder.parent}: {folder} holds FMUs of another mesh or parameters; "
                         "delete it")
    return SimpleNamespace(mechanics=mech, flow=flow)


def machine_info() -> dict[str, str]:
    """CPU model and core count (``lscpu``), Python and library versions."""
    info = {"python": platform.python_version(), "platform": platform.platform()}
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        keys = {"Model name": "cpu", "CPU(s)": "cpus", "Thread(s) per core": "threads_per_core",
                "Core(s) per socket": "cores_per_socket", "Socket(s)": "sockets"}
        for line in out.splitlines():
            k, _, v = line.partition(":")
            if k.strip() in keys:
                info[keys[k.strip()]] = v.strip()
    except (OSError, subprocess.CalledProcessError):
        info["cpu"] = platform.processor() or "unknown"
    import fmpy
    import pythonfmu
    import pythonfmu3
    import scipy
    import skfem

    info.update(numpy=np.__version__, scipy=scipy.__version__, skfem=skfem.__version__,
                fmpy=fmpy.__version__, pythonfmu=pythonfmu.__version__, pythonfmu3=pythonfmu3.__version__)
    return info


def _path_name(version: int, exchange: str) -> str:
    return f"FMI {version}" + (" direct" if exchange == "direct" else "")


@dataclass
class Measured:
    """All repeats of one path: medians of the timings, fields of the first run."""

    runs: list[Run]
    loads: list[float]

    def median(self, key: str) -> float:
        return float(np.median([getattr(r, key) for r in self.runs]))

    def median_fmi_other(self) -> float:
        return float(np.median([sum(t for k, t in r.fmi_calls.items() if k != "do_step") for r in self.runs]))


def _measure(spec, exports, paths, coupling, args, on_step) -> tuple[dict[str, Measured], list[int]]:
    """Every path ``args.repeat`` times, the order reversed every other repeat."""
    out: dict[str, Measured] = {}
    order = [("in-process", None, None), *paths]
    for r in range(args.repeat):
        for name, version, exchange in (order if r % 2 == 0 else order[::-1]):
            if version is None:
                run, load = _run_in_process(spec, coupling, args.dt, args.steps, on_step), 0.0
            else:
                run, load = _run_fmu(exports[version].mechanics.parent, version, exchange, coupling, args.dt,
                                     args.steps, on_step)
            out.setdefault(name, Measured([], [])).runs.append(run)
            out[name].loads.append(load)
            print(f"  repeat {r + 1}: {run.path:14s} init {run.init:6.2f} s, steps {run.steps:7.3f} s wall, "
                  f"{run.steps_cpu:7.3f} s CPU, iterations {run.iterations}", flush=True)
    return {name: out[name] for name, _, _ in order}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=99, help="cells per side (nodes = (n+1)^2)")
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--dt", type=float, default=2.0, help="time step [s]")
    ap.add_argument("--fmi", type=int, nargs="+", default=[2, 3], choices=[2, 3])
    ap.add_argument("--exchange", nargs="+", default=["fmi", "direct"], choices=["fmi", "direct"],
                    help="FmuComponent exchange paths to time")
    ap.add_argument("--scenario", nargs="+", default=["plain", "damage"], choices=["plain", "damage"])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", default="1", help="BLAS threads (set before numpy is imported)")
    ap.add_argument("--out", type=Path, default=None, help="folder for fmu-benchmark.md/.csv")
    ap.add_argument("--export-dir", type=Path, default=None,
                    help="keep the exported FMUs here and reuse them when their mesh hash matches "
                         "(export times are then not measured)")
    ap.add_argument("--from-csv", type=Path, default=None,
                    help="only re-render fmu-benchmark.md in --out from an earlier fmu-benchmark.csv")
    args = ap.parse_args(argv)
    if args.from_csv is not None:
        rows, info = rows_from_csv(args.from_csv)
        write_report(args.out or args.from_csv.parent, rows, info, args)
        return

    spec = make_spec(args.n)
    coupling = CouplingSettings()
    print(f"mesh: {spec.n_nodes} nodes, {spec.n_cells} cells; {args.steps} steps of {args.dt} s", flush=True)
    tmp = args.export_dir or Path(tempfile.mkdtemp(prefix="tdfrac_bench_"))
    rows = []
    try:
        exports, export_time, sizes = {}, {}, {}
        for v in args.fmi:
            t = time.perf_counter()
            exports[v] = _reused(tmp / f"fmi{v}", spec) or export_all(spec, tmp / f"fmi{v}", v, coupling=coupling)
            export_time[v] = time.perf_counter() - t
            sizes[v] = (exports[v].mechanics.stat().st_size + exports[v].flow.stat().st_size) / 1e6
            print(f"FMI {v}: export {export_time[v]:.1f} s, {sizes[v]:.1f} MB", flush=True)
        paths = [(_path_name(v, e), v, e) for v in args.fmi for e in args.exchange]
        for scenario in args.scenario:
            print(f"scenario {scenario}", flush=True)
            on_step = damage_schedule(spec) if scenario == "damage" else None
            measured = _measure(spec, exports, paths, coupling, args, on_step)
            rows += _rows(scenario, spec, args, measured, export_time, sizes)
    finally:
        if args.export_dir is None:
            shutil.rmtree(tmp, ignore_errors=True)
    for row in rows:
        print({k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()})
    if args.out is not None:
        write_report(args.out, rows, machine_info(), args)


def _rows(scenario: str, spec: ComponentSpec, args: argparse.Namespace, measured: dict[str, Measured],
          export_time: dict[int, float], sizes: dict[int, float]) -> list[dict]:
    """One table row per path: medians over the repeats, ratios of medians."""
    ref = measured["in-process"]
    ref_run = ref.runs[0]
    wall0, cpu0, init0 = ref.median("steps"), ref.median("steps_cpu"), ref.median("init")
    rows = []
    for name, m in measured.items():
        v = None if name == "in-process" else int(name.split()[1])
        run = m.runs[0]
        diff = max(float(np.max(np.abs(r.fields[f] - ref_run.fields[f])) / np.max(np.abs(ref_run.fields[f])))
                   for r in m.runs for f in FIELDS)
        n_it = max(sum(run.iterations), 1)
        wall, cpu, init, fmi_other = m.median("steps"), m.median("steps_cpu"), m.median("init"), m.median_fmi_other()
        rows.append({
            "scenario": scenario, "path": name, "nodes": spec.n_nodes, "cells": spec.n_cells,
            "steps": args.steps, "repeats": len(m.runs), "iterations": sum(run.iterations),
            "same_iterations": all(r.iterations == ref_run.iterations for r in m.runs), "max_rel_field_diff": diff,
            "export_s": export_time.get(v, 0.0) if v else 0.0,
            "fmu_size_MB": sizes.get(v, 0.0) if v else 0.0, "load_s": float(np.median(m.loads)),
            "init_s": init, "steps_s": wall, "ratio_steps": wall / wall0,
            "steps_cpu_s": cpu, "ratio_steps_cpu": cpu / cpu0,
            "ratio_init_plus_steps": (init + wall) / (init0 + wall0),
            "fmi_transfer_state_s": fmi_other,
            "fmi_transfer_state_ms_per_iteration": 1e3 * fmi_other / n_it,
            "ms_per_iteration": 1e3 * wall / n_it,
        })
    return rows


def rows_from_csv(path: Path) -> tuple[list[dict], dict[str, str]]:
    """Rows and machine info of a ``fmu-benchmark.csv`` (numbers parsed back)."""
    rows, info = [], {}
    with path.open() as fh:
        for rec in csv.DictReader(fh):
            row: dict = {}
            for k, v in rec.items():
                if k.startswith("machine_"):
                    info[k[len("machine_"):]] = v
                elif v in ("True", "False"):
                    row[k] = v == "True"
                else:
                    try:
                        row[k] = int(v)
                    except ValueError:
                        try:
                            row[k] = float(v)
                        except ValueError:
                            row[k] = v
            rows.append(row)
    return rows, info


def _verdict(r: dict) -> str:
    """Met only if wall and CPU ratios are both ≤ 1.15: on a busy machine the wall ratio alone can
    drop below 1 (the in-process run waited longer for a core), the CPU ratio cannot."""
    met = "**met**" if max(r["ratio_steps"], r["ratio_steps_cpu"]) <= 1.15 else "**not met**"
    return (f"* {r['scenario']}, {r['path']}: {r['ratio_steps']:.2f}× wall, {r['ratio_steps_cpu']:.2f}× CPU "
            f"— 1.15× {met}")


def write_report(out: Path, rows: list[dict], info: dict[str, str], args: argparse.Namespace) -> None:
    """Write ``fmu-benchmark.csv`` (one row per path, machine info repeated) and ``fmu-benchmark.md``."""
    out.mkdir(parents=True, exist_ok=True)
    with (out / "fmu-benchmark.csv").open("w", newline="") as fh:
        cols = list(rows[0]) + [f"machine_{k}" for k in info]
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for row in rows:
            w.writerow({**row, **{f"machine_{k}": v for k, v in info.items()}})
    fmt = lambda x: f"{x:.3g}" if isinstance(x, float) else str(x)  # noqa: E731
    table = ["| scenario | path | steps, wall [s] | ratio (wall) | steps, CPU [s] | ratio (CPU) | "
             "wall per iteration [ms] | FMI set/get/state [ms/iteration] | ratio (init+steps) | init [s] | load [s] | "
             "export [s] | FMU size [MB] | iterations | same iterations | max rel. diff |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        table.append("| " + " | ".join(fmt(r[k]) for k in (
            "scenario", "path", "steps_s", "ratio_steps", "steps_cpu_s", "ratio_steps_cpu", "ms_per_iteration",
            "fmi_transfer_state_ms_per_iteration", "ratio_init_plus_steps", "init_s", "load_s", "export_s",
            "fmu_size_MB", "iterations", "same_iterations", "max_rel_field_diff")) + " |")
    machine = "\n".join(f"* {k}: {v}" for k, v in info.items())
    summary = "\n".join(_verdict(r) for r in rows if r["path"] != "in-process")
    text = f"""# FMU overhead benchmark

Produced by `python benchmarks/fmu_overhead.py --n {args.n} --steps {args.steps} --dt {args.dt} --fmi \
{' '.join(map(str, args.fmi))} --exchange {' '.join(args.exchange)} --scenario {' '.join(args.scenario)} \
--repeat {args.repeat} --out docs` (issue 5). Raw numbers: `fmu-benchmark.csv`.

Scene: loaded, top-drained square, log-normal permeability, {rows[0]['nodes']} nodes and {rows[0]['cells']}
cells (P1), {args.steps} coupled steps, fixed-stress split with Anderson acceleration. Scenario *plain*:
fixed material, factorisations reused after the first step (lightest compute per iteration); scenario
*damage*: a damaged band (ρ = 0.5) widens by one cell row per step through `set_cell_inputs` (what the
topology controller does on a fixed mesh), so both components refactorise every step. The FMU runs drive the
same `SplitCoupler` over two `FmuComponent`s (fmpy low-level API, `doStep` and `get/setFMUstate` rollback at
every iteration, one serialised state per component and step) with one of two exchange paths:

* **FMI 2 / FMI 3**: plain `fmi2SetReal`/`fmi2GetReal` (`fmi3SetFloat64`/`fmi3GetFloat64`) with value
  references and values in persistent numpy buffers — what any FMI importer can do;
* **… direct**: the same FMUs, with whole variables handed as numpy arrays to the FMU's tdfrac facade,
  which runs in the same interpreter (`FmuComponent(exchange="auto")`, the default when available).
  Everything but the value transfer stays an FMI call; `tests/fmu/test_exchange.py` checks that both
  paths give the same values, and `tests/fmu/test_fmu_integration.py` the same coupled run.

On both paths the flow's `pressure_iterate` is not sent while the flow ignores it (cell-wise
L = α²/K_b, scale 1: `coupler.fmu_adapter.pressure_iterate_redundant`), only once per step before the
FMU state is taken.

Stepping time FMU / in-process, medians of {args.repeat} repeats (target ≤ 1.15 in wall time; counted as
met only when the CPU-time ratio is ≤ 1.15 too, because on a busy machine the wall ratio is noisy and
can even fall below 1):

{summary}

Repeats alternate the order of the paths, on a shared 2-core machine with other jobs running, BLAS
single-threaded: wall times carry ±10–30 % noise (more when the machine is busy: compare wall with CPU);
the CPU time of this process is the steadier measure.

{chr(10).join(table)}

* *steps*: wall and process CPU time of `Simulation.run`; *init*: components set up and the initial stress handed over
  (`Simulation.build` / `fmu_simulation`); *load*: unzip, read the model description, instantiate
  (FMU only, one-off); *export*: `export_all` of both FMUs and the SSP (one-off; 0 when reused).
* *FMI set/get/state*: wall time inside the adapter's `set`, `get`, `get_state` and `set_state` (value
  transfers and FMU-state handling) per coupling iteration; `doStep` (the solves) is excluded.
* FMI 2 exchanges fields as one Real scalar per entry, so its model description lists every entry
  (export and load grow with the mesh); FMI 3 uses one array per field.

Where the extra time goes on the plain paths: every coupling iteration moves σ̄ (cells) into the flow,
the pressure out of it and into the mechanics, and σ̄ out of the mechanics, about 40 000 values in and
30 000 out at this mesh size. pythonfmu's and pythonfmu3's native layers hand each call's values to
Python as lists (one float object per value, built with `Py_BuildValue`, plus one int per value
reference in FMI 2), which the facade converts to numpy and back. That cost (column *FMI
set/get/state*) does not depend on the solver work, so the ratio is largest when an iteration is
cheapest (*plain*: two back-substitutions with reused factorisations) and approaches 1 as the work per
iteration grows (*damage*: refactorisation every step). The direct path skips exactly that conversion.
Rollback itself is cheap: a live FMU-state handle is restored at every iteration and serialised only
when a snapshot leaves the adapter. Not done: sending only the fields that changed since the last
exchange. Every field the split exchanges changes in every iteration, so only the few once-per-step
transfers could be skipped, and after a rollback "unchanged" would have to be judged against the
restored state.

Machine:

{machine}
"""
    (out / "fmu-benchmark.md").write_text(text)
    print(f"wrote {out / 'fmu-benchmark.md'} and {out / 'fmu-benchmark.csv'}")


if __name__ == "__main__":
    main()

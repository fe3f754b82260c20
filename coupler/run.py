"""Run a scene: the Python API behind ``tdfrac run``.

>>> from pathlib import Path
>>> import tempfile
>>> scene = load_scene(Path(__file__).parents[1] / "scenes" / "terzaghi.toml",
...                    ["time.steps=4", "output.figures=false", "output.vtu=false"])
>>> res = run(scene, tempfile.mkdtemp())
>>> res.summary["status"], res.summary["steps"], len(res.times), sorted(res.probes)
('completed', 4, 5, ['p_base', 'p_mid', 'settlement'])

A run loops over uniform steps, or (``time.adaptive = true``) over error-controlled steps
of :mod:`coupler.adaptive` that land exactly on the output times (``output.interval``,
``output.figure_times``, the end). After every step it hands the step report to the
topology controller (when ``topology.enabled``). An adaptive step that is rejected (time
error above ``time.accuracy``, or a first nucleation crossed by a step larger than
``time.event_dt``) is rolled back with the controller: the simulation object (a refinement
makes a new one), its component states and acceleration history, and every attribute of
the controller. At every output step it samples the probes and writes a VTU file; at
every checkpoint step it pickles everything that evolves (component
states, acceleration history, controller state, mesh and material, and the bookkeeping of
the outputs) so that ``run(..., resume=True)`` continues exactly where the checkpoint was
taken and reproduces the uninterrupted ``probes.csv`` (the adaptive stepper's state is
checkpointed too).
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import importlib
import importlib.metadata
import math
import platform
import time as _time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .adaptive import (
    AdaptiveStepper,
    Verdict,
    reached,
    restore_simulation,
    save_simulation,
    stops_between,
    topology_verdict,
)
from .api import Simulation
from .build import (
    Components,
    build_adaptive_settings,
    build_components,
    build_flow_params,
    build_mechanics_params,
    build_simulation,
)
from .output import (
    ProbeSampler,
    load_pickle,
    plot_probes,
    plot_scene,
    plot_snapshot,
    save_pickle,
    write_json,
    write_probes_csv,
    write_pvd,
    write_vtu,
)
from .scene import Issue, Scene, SceneError, load_scene, scene_from_dict, scene_to_dict
from .settings import StepReport

__all__ = [
    "CHECKPOINT",
    "Progress",
    "Result",
    "RunFailed",
    "TopologyUnavailable",
    "load_scene",
    "resume_scene",
    "run",
    "show",
    "validate",
]

CHECKPOINT = "checkpoint.pkl"
_CHECKPOINT_VERSION = 1


class RunFailed(RuntimeError):
    """A run could not be carried out (missing backend, controller, ...)."""


class TopologyUnavailable(RunFailed):
    """``topology.enabled`` is true but ``topology.build_controller`` does not exist."""


@dataclass(frozen=True)
class Progress:
    """Handed to the ``progress`` callback after every step."""

    step: int
    #: number of steps of the run; None for adaptive steps (not known in advance)
    steps: int | None
    time: float
    end: float
    iterations: int
    #: size of the step just taken [s]
    dt: float | None = None


@dataclass(frozen=True)
class Result:
    """What a run produced: the summary, the probe histories and where the files are."""

    out: Path
    summary: dict[str, Any]
    times: NDArray[np.float64]
    probes: dict[str, NDArray[np.float64]]
    resumed_from_step: int | None = None


@dataclass
class _Book:
    """Bookkeeping of a run that must survive a restart (pickled in the checkpoint)."""

    scene: dict[str, Any]
    step: int = 0
    iterations: list[int] = field(default_factory=list)
    events: list[Any] = field(default_factory=list)
    probe_rows: list[list[float]] = field(default_factory=list)
    records: list[tuple[float, str]] = field(default_factory=list)
    wall_time_s: float = 0.0


# ---------------------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------------------
def validate(scene: Scene) -> Components:
    """Build the mesh and material of a valid scene (mesh-dependent checks); return them."""
    return build_components(scene)


def show(scene: Scene, path: str | Path) -> Path:
    """Figure of mesh, named boundaries, fault, well, probes and the material maps."""
    c = build_components(scene)
    plot_scene(scene, c.domain, c.material, path)
    return Path(path)


def resume_scene(out: str | Path) -> Scene:
    """The scene of the run checkpointed in ``out`` (for ``tdfrac run --resume DIR``)."""
    ck = Path(out) / CHECKPOINT
    if not ck.exists():
        raise SceneError([Issue("--resume", str(out), f"no {CHECKPOINT} in this directory; nothing to resume")])
    return scene_from_dict(_read_checkpoint(ck)["book"].scene)


def run(scene: Scene, out: str | Path, *, resume: bool = False,
        progress: Callable[[Progress], None] | None = None, fmu_dir: str | Path | None = None) -> Result:
    """Run ``scene`` and write its outputs to ``out``; continue from a checkpoint if ``resume``.

    Raises :class:`coupler.CouplingDidNotConverge` (or another error) when a step fails; the
    summary is then written with ``status = "failed"`` and the run stays resumable from its
    last checkpoint.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    state = _load_resume_state(scene, out) if resume else None
    runner = _Runner(scene, out, state, progress, fmu_dir)
    return runner.execute()


# ---------------------------------------------------------------------------------------
# Checkpoints
# ---------------------------------------------------------------------------------------
def _read_checkpoint(path: Path) -> dict[str, Any]:
    state = load_pickle(path)
    if not isinstance(state, dict) or state.get("version") != _CHECKPOINT_VERSION:
        raise SceneError([Issue("--resume", str(path), "not a checkpoint of this tdfrac version")])
    return state


def _diff(a: Any, b: Any, path: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        keys = list(dict.fromkeys([*a, *b]))
        return [d for k in keys for d in _diff(a.get(k), b.get(k), f"{path}.{k}" if path else k)]
    return [] if a == b else [path]


def _load_resume_state(scene: Scene, out: Path) -> dict[str, Any] | None:
    ck = out / CHECKPOINT
    if not ck.exists():
        return None
    state = _read_checkpoint(ck)
    changed = _diff(state["book"].scene, scene_to_dict(scene))
    if changed:
        raise SceneError([Issue(k, "", "differs from the checkpointed run; resume needs the same scene")
                          for k in changed[:10]])
    return state


# ---------------------------------------------------------------------------------------
# The run
# ---------------------------------------------------------------------------------------
def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for dist in ("tdfrac", "numpy", "scipy", "scikit-fem", "meshio", "pint", "matplotlib"):
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = "unknown"
    return out


def _make_controller(scene: Scene, sim: Simulation) -> Any:
    """``topology.build_controller(scene, sim)`` (imported lazily) when ``topology.enabled``."""
    if not scene.topology.enabled:
        return None
    try:
        topology = importlib.import_module("topology")
    except ImportError as exc:
        raise TopologyUnavailable(f"topology controller not available: cannot import 'topology' ({exc})") from exc
    build = getattr(topology, "build_controller", None)
    if build is None:
        raise TopologyUnavailable(
            "topology controller not available: the 'topology' package has no build_controller(scene, sim); "
            "set topology.enabled = false to run without nucleation")
    controller = build(scene, sim)
    if controller is None:
        raise TopologyUnavailable("topology controller not available: build_controller returned None")
    return controller


def _simulation(scene: Scene, state: dict[str, Any] | None, fmu_dir: str | Path | None) -> Simulation:
    """A fresh simulation, on the checkpointed mesh and material when resuming."""
    if fmu_dir is not None:
        from .fmu_adapter import scene_fmu_simulation

        return scene_fmu_simulation(scene, fmu_dir, state)
    if state is None:
        return build_simulation(scene)
    comps = Components(state["domain"], state["material"], build_mechanics_params(scene), build_flow_params(scene))
    return build_simulation(scene, comps, damage=state["damage"], start_time=state["time"])


def _restore(sim: Simulation, state: dict[str, Any]) -> None:
    """Put the checkpointed component states and acceleration history into ``sim``."""
    sim.flow.set_state(state["flow"])
    sim.mechanics.set_state(state["mechanics"])
    sim.time = state["time"]
    if state["acceleration"] is not None:
        sim.coupler.acc = copy.deepcopy(state["acceleration"])


class _Runner:
    """One run (fresh or resumed): stepping, outputs, checkpoints, summary."""

    def __init__(self, scene: Scene, out: Path, state: dict[str, Any] | None,
                 progress: Callable[[Progress], None] | None, fmu_dir: str | Path | None) -> None:
        self.scene, self.out, self.progress = scene, out, progress
        self.book: _Book = state["book"] if state else _Book(scene=scene_to_dict(scene))
        self.resumed_from = self.book.step if state else None
        self.sim = _simulation(scene, state, fmu_dir)
        self.controller = _make_controller(scene, self.sim)
        self._follow_controller()
        if state is not None:
            _restore(self.sim, state)
            if self.controller is not None:
                self.controller.set_state(state["topology"])
        self.stepper = self._make_stepper(state)
        self._static_damage = state["damage"] if state else None
        self._sampler: ProbeSampler | None = None
        self._t0 = _time.perf_counter()
        self._wall0 = self.book.wall_time_s
        #: why the run stopped before its end (the controller's ``stop_reason``), or None
        self.stopped: str | None = None

    # -- loop ---------------------------------------------------------------------------
    def execute(self) -> Result:
        try:
            if self.book.step == 0 and not self.book.probe_rows:
                self._output(0)
                if self.scene.output.checkpoint_every:
                    self._checkpoint()
            self._loop()
        except BaseException as exc:
            with contextlib.suppress(Exception):  # never mask the original error
                self._write_summary("failed", f"{type(exc).__name__}: {exc}")
            raise
        if self.scene.output.checkpoint_every:
            self._checkpoint()  # resuming a finished run is then a no-op (a stopped one goes on)
        self._figures()
        summary = self._write_summary("completed" if self.stopped is None else "stopped", None)
        return self._result(summary)

    def _loop(self) -> None:
        if self.stepper is not None:
            self._loop_adaptive()
        else:
            self._loop_fixed()

    def _loop_fixed(self) -> None:
        t = self.scene.time
        for k in range(self.book.step + 1, t.steps + 1):
            report = self.sim.step(t.dt)
            self.book.step = k
            self.book.iterations.append(int(report.iterations))
            self._after_step(report)
            stop = self._stop_reason()
            if k % self.scene.output.every == 0 or k == t.steps or stop:
                self._output(k)
            every = self.scene.output.checkpoint_every
            if every and k % every == 0 and k < t.steps and not stop:
                self._checkpoint()
            if self.progress is not None:
                self.progress(Progress(k, t.steps, self.sim.time, t.end, int(report.iterations), report.dt))
            if stop:
                self.stopped = stop
                return

    # -- adaptive steps -----------------------------------------------------------------
    def _make_stepper(self, state: dict[str, Any] | None) -> AdaptiveStepper | None:
        if not self.scene.time.adaptive:
            return None
        t = self.scene.time
        stepper = AdaptiveStepper(self.sim, build_adaptive_settings(self.scene), min(t.dt, t.step_max),
                                  driver=_RunDriver(self))
        if state is not None and state.get("adaptive") is not None:
            stepper.set_state(state["adaptive"])
        return stepper

    def _stops(self) -> list[float]:
        """Output times the adaptive steps land on: multiples of output.interval, figure times, end."""
        t, o = self.scene.time, self.scene.output
        grid = () if o.interval is None else o.interval * np.arange(1, math.ceil(t.end / o.interval) + 1)
        return stops_between(self.sim.time, t.end, [*grid, *o.figure_times])

    def _loop_adaptive(self) -> None:
        t, o, stepper = self.scene.time, self.scene.output, self.stepper
        assert stepper is not None
        for stop in self._stops():
            while not reached(self.sim.time, stop):
                report, verdict = stepper.step(stop)
                k = self.book.step = self.book.step + 1
                self.book.iterations.append(int(report.iterations))
                self.book.events.extend(_plain(e, self.sim.time) for e in verdict.events)
                done = reached(self.sim.time, t.end)
                halt = self._stop_reason()
                if reached(self.sim.time, stop) or (o.interval is None and k % o.every == 0) or halt:
                    self._output(k)
                if o.checkpoint_every and k % o.checkpoint_every == 0 and not done and not halt:
                    self._checkpoint()
                if self.progress is not None:
                    self.progress(Progress(k, None, self.sim.time, t.end, int(report.iterations), report.dt))
                if halt:
                    self.stopped = halt
                    return

    def _stop_reason(self) -> str | None:
        """The controller's request to end the run after the step just accepted (None: go on)."""
        return getattr(self.controller, "stop_reason", None)

    def _after_step(self, report: StepReport) -> None:
        if self.controller is None:
            return
        events = self.controller.after_step(self.sim, report) or []
        self._follow_controller()
        self.book.events.extend(_plain(e, self.sim.time) for e in events)

    def _follow_controller(self) -> None:
        """The controller may hand over a new simulation (fault applied, mesh refined)."""
        if self.controller is not None:
            self.sim = getattr(self.controller, "simulation", self.sim)

    # -- fields ---------------------------------------------------------------------------
    def _damage(self) -> NDArray[np.float64]:
        if self.controller is not None:
            return np.asarray(self.controller.damage, dtype=float)
        if self._static_damage is None or self._static_damage.size != self.sim.domain.n_cells:
            from .build import initial_damage

            self._static_damage = initial_damage(self.scene, self.sim.domain)
        return self._static_damage

    def _snapshot(self) -> dict[str, NDArray[np.float64]]:
        sim = self.sim
        return {
            "pressure": sim.field("pressure"),
            "displacement": sim.field("displacement"),
            "mean_total_stress": sim.field("mean_total_stress"),
            "damage": self._damage(),
            "permeability": sim.flow.get("permeability"),
        }

    def _probe_values(self, snap: Mapping[str, NDArray[np.float64]]) -> list[float]:
        if self._sampler is None or self._sampler.domain.mesh is not self.sim.domain.mesh:
            self._sampler = ProbeSampler(self.sim.domain, self.scene.output.probes)
        values = self._sampler.sample(snap)
        return [values[n] for n in self._sampler.names]

    def _output(self, k: int) -> None:
        snap = self._snapshot()
        o = self.scene.output
        if o.vtu:
            rel = f"fields/step_{k:06d}.vtu"
            write_vtu(self.out / rel, self.sim.domain, {f: snap[f] for f in o.fields})
            self.book.records.append((self.sim.time, rel))
            write_pvd(self.out / "fields.pvd", self.book.records)
        self.book.probe_rows.append([self.sim.time, *self._probe_values(snap)])
        write_probes_csv(self.out / "probes.csv", [p.name for p in o.probes], self.book.probe_rows)

    # -- persistence ------------------------------------------------------------------------
    def _wall(self) -> float:
        return self._wall0 + (_time.perf_counter() - self._t0)

    def _checkpoint(self) -> None:
        self.book.wall_time_s = self._wall()
        acc = getattr(self.sim.coupler, "acc", None)
        save_pickle(self.out / CHECKPOINT, {
            "version": _CHECKPOINT_VERSION,
            "book": self.book,
            "time": self.sim.time,
            "domain": self.sim.domain,
            "material": self.sim.material,
            "damage": self._damage().copy(),
            "flow": self.sim.flow.get_state(),
            "mechanics": self.sim.mechanics.get_state(),
            "acceleration": acc,
            "topology": self.controller.get_state() if self.controller is not None else None,
            "adaptive": self.stepper.get_state() if self.stepper is not None else None,
        })
        # a run resumed from here factorises afresh: so does this one, to stay bit for bit the same
        self.sim.discard_factorizations()

    def _topology_summary(self) -> dict[str, Any]:
        c = self.controller
        if c is None:
            return {"critical_pressure_Pa": None, "nucleation_time_s": None, "damaged_area_m2": 0.0}
        out = {
            "critical_pressure_Pa": _opt_float(c.critical_pressure),
            "nucleation_time_s": _opt_float(c.nucleation_time),
            "damaged_area_m2": float(c.damaged_area or 0.0),
        }
        if hasattr(c, "summary"):
            out["topology"] = c.summary()
        return out

    def _adaptive_summary(self) -> dict[str, Any]:
        if self.stepper is None:
            return {"solves": self.book.step, "coupling_iterations_all": int(sum(self.book.iterations))}
        log = self.stepper.log
        dts = [dt for _, dt, _ in log.accepted]
        return {
            "solves": log.solves, "coupling_iterations_all": log.iterations,
            "adaptive": {
                "accepted": len(log.accepted),
                "rejected_error": sum(r[3] == "error" for r in log.rejected),
                "rejected_event": sum(r[3] == "event" for r in log.rejected),
                "dt_min_s": min(dts, default=None), "dt_max_s": max(dts, default=None),
                "step_times_s": [t for t, _, _ in log.accepted], "step_sizes_s": dts,
                "step_errors": [e for _, _, e in log.accepted],
                "settings": dataclasses.asdict(self.stepper.s),
            },
        }

    def _write_summary(self, status: str, error: str | None) -> dict[str, Any]:
        summary = {
            "status": status,
            "error": error,
            "stop_reason": self.stopped,
            "scene": self.book.scene,
            "versions": _versions(),
            "wall_time_s": self._wall(),
            "steps": self.book.step,
            "time_s": float(self.sim.time),
            "coupling_iterations": list(self.book.iterations),
            **self._adaptive_summary(),
            **self._topology_summary(),
            "output_times_s": [row[0] for row in self.book.probe_rows],
            "events": len(self.book.events),
            "resumed_from_step": self.resumed_from,
            "files": {"probes": "probes.csv", "fields": "fields.pvd" if self.scene.output.vtu else None,
                      "events": "events.json" if self.book.events else None,
                      "figures": sorted(p.name for p in (self.out / "figures").glob("*.png"))},
        }
        if self.book.events:
            write_json(self.out / "events.json", {"events": list(self.book.events)})
        write_json(self.out / "summary.json", summary)
        return summary

    def _figures(self) -> None:
        o = self.scene.output
        if not o.figures:
            return
        figs = self.out / "figures"
        rows = np.asarray(self.book.probe_rows, dtype=float)
        if o.probes:
            plot_probes(rows[:, 0], [p.name for p in o.probes], rows[:, 1:], [p.field for p in o.probes],
                        figs / "probes.png")
        if not (o.vtu and self.book.records):
            return
        for t_req in o.figure_times or (self.scene.time.end,):
            t_out, rel = min(self.book.records, key=lambda r: abs(r[0] - t_req))
            for name in ("pressure", "damage"):
                if name in o.fields:
                    plot_snapshot(self.out / rel, name, t_out, figs / f"{name}_t{t_out:.6g}s.png")

    def _result(self, summary: dict[str, Any]) -> Result:
        rows = np.asarray(self.book.probe_rows, dtype=float).reshape(len(self.book.probe_rows), -1)
        names = [p.name for p in self.scene.output.probes]
        return Result(out=self.out, summary=summary, times=rows[:, 0],
                      probes={n: rows[:, i + 1] for i, n in enumerate(names)},
                      resumed_from_step=self.resumed_from)


class _RunDriver:
    """The runner's side of :class:`coupler.adaptive.Driver`: rollback includes the controller.

    A rollback point holds the simulation object, its :func:`save_simulation` point and a
    deep copy of every attribute of the controller except the simulation it points to. The
    controller's own get/set state is not enough here: a refinement inside the rejected step
    replaced its simulation and re-indexed per-cell data (the in-situ stress) to the new mesh.
    """

    def __init__(self, runner: _Runner) -> None:
        self.runner = runner

    @property
    def sim(self) -> Simulation:
        return self.runner.sim

    def save(self) -> dict[str, Any]:
        sim, ctl = self.runner.sim, self.runner.controller
        return {"sim": sim, "point": save_simulation(sim),
                "controller": None if ctl is None else copy.deepcopy(vars(ctl), {id(sim): sim})}

    def restore(self, point: dict[str, Any]) -> None:
        sim = point["sim"]
        restore_simulation(sim, point["point"])
        self.runner.sim = sim
        ctl = self.runner.controller
        if ctl is not None:
            vars(ctl).clear()
            vars(ctl).update(copy.deepcopy(point["controller"], {id(sim): sim}))

    def after_step(self, report: StepReport) -> Verdict:
        ctl = self.runner.controller
        if ctl is None:
            return Verdict()

        def nucleate() -> tuple[Any, ...]:
            events = tuple(ctl.after_step(self.runner.sim, report) or ())
            self.runner._follow_controller()
            return events

        stepper = self.runner.stepper
        return topology_verdict(ctl, report, None if stepper is None else stepper.s, nucleate)


def _opt_float(x: Any) -> float | None:
    return None if x is None else float(x)


def _plain(event: Any, t: float) -> Any:
    """A JSON-friendly form of a controller event."""
    for attr in ("as_dict", "to_dict", "_asdict"):
        if hasattr(event, attr):
            return getattr(event, attr)()
    if isinstance(event, Mapping):
        return dict(event)
    if isinstance(event, str | int | float):
        return event
    return {"time_s": float(t), "event": str(event)}

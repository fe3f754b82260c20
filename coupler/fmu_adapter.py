"""The component interface over exported tdfrac FMUs, through fmpy's low-level API.

:class:`FmuComponent` implements :class:`components.interface.Component` for an FMU written
by :func:`fmu.export.export_fmu` (FMI 2 or FMI 3), so :class:`coupler.SplitCoupler`, the
:class:`coupler.Simulation` driver and a topology controller that sets damage inputs
between steps run unchanged on FMUs:

* **transfers** go through persistent numpy buffers and value-reference arrays, handed to
  ``fmi2GetReal``/``fmi2SetReal`` (``fmi3GetFloat64``/``fmi3SetFloat64``) as ctypes
  pointers — no Python lists on the master side (``exchange="fmi"``, what any importer does);
* **same-interpreter fast path** (``exchange="auto"``, the default): when the FMU's tdfrac
  facade runs in this interpreter (:func:`fmu.facade.direct_peer`), whole variables are
  handed to it as numpy arrays instead, skipping the per-value Python lists that
  pythonfmu's native layer builds for every ``fmi2SetReal``/``fmi2GetReal``. Everything else
  (initialisation, ``doStep``, FMU state, rollback) stays FMI calls, and the values land
  where ``fmi2SetReal`` puts them, so plain FMI reads see them (``tests/fmu``);
* **redundant inputs are not sent**: while the flow's fixed-stress stabilisation is
  L = α²/K_b cell-wise with scale 1, its step does not depend on ``pressure_iterate``
  (:func:`pressure_iterate_redundant`); the adapter keeps the value and sends it only when it
  matters again, or before an FMU state is taken (so states equal the in-process ones);
* **rollback**: ``get_state`` takes an FMU state (``fmi2GetFMUstate``, a deep copy inside the
  FMU) and wraps it in a :class:`~components.interface.ComponentState` whose
  ``fmu_state`` field serialises it (``fmi2SerializeFMUstate``) the first time the snapshot
  is pickled, copied or read — so it can be restored in another process — while a
  rollback within the step uses the live handle (``fmi2SetFMUstate``, no serialisation);
* inputs are validated like the in-process components (shape, finiteness, bounds) and
  raise :class:`~components.interface.InputError` before reaching the FMU.

The FMU runs inside this Python process (pythonfmu shares the host interpreter), so the
interpreter needs tdfrac's dependencies; the FMU checks at instantiation that the tdfrac
code it finds is the code it was exported with.

Examples
--------
Typical use, after ``tdfrac export-fmu SCENE --all --out fmus``::

    mech, flow = open_fmu_pair("fmus")
    sim = fmu_simulation(mech, flow, CouplingSettings(), initial_pressure=p0)
    sim.run(dt=1.0, n_steps=10)
"""

from __future__ import annotations

import collections
import contextlib
import ctypes
import functools
import itertools
import os
import shutil
import sys
import uuid
import weakref
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

import numpy as np
from numpy.typing import NDArray

from components.interface import Causality, ComponentState, InputError, Location, Variable
from fmu.bundle import DATA_DIR, SPEC_FILE, load_build_info
from fmu.naming import fmi_fields, variable_from_dict
from fmu.spec import ComponentSpec

__all__ = ["EXCHANGES", "FmuComponent", "FmuError", "SerializedFmuState", "check_fmu_scene", "fmu_simulation",
           "open_fmu_pair", "pressure_iterate_redundant", "scene_fmu_simulation"]

#: ``exchange`` modes of :class:`FmuComponent`: plain FMI calls only, the same-interpreter
#: fast path when available, or the fast path required
EXCHANGES = ("fmi", "auto", "direct")

#: flow inputs held back by the adapter while :func:`pressure_iterate_redundant` holds
_DEFERRABLE = frozenset({"pressure_iterate"})


def pressure_iterate_redundant(params: Any, scale: float) -> bool:
    """True when a flow step does not depend on its ``pressure_iterate`` input.

    The flow's right-hand side carries (M_L − M_K) p^k (``components/flow/solver.py``): M_L is
    the cell-mean mass matrix of L = s·α²/(ρ K_dr), M_K that of α²/(ρ K_b). With the cell-wise
    L, K_dr = K_b (``bulk_modulus = "3d"``) and s = 1 both coefficients are the same
    floating-point numbers for every ρ and α (1.0·x is exact), the difference is exactly
    zero and the solver drops the term, so p^k has no effect at all (checked against the
    solver in ``tests/fmu/test_exchange.py``).
    """
    return params.stabilisation == "cellwise" and params.bulk_modulus == "3d" and float(scale) == 1.0


class FmuError(RuntimeError):
    """An FMI call failed; the message carries the FMU's recent log lines."""


@dataclass
class _Transfer:
    """Persistent buffer and value references of one component variable."""

    vrs: NDArray[np.uint32]
    buf: NDArray[np.float64]
    ncomp: int
    size: int
    shape: tuple[int, ...]

    def __post_init__(self) -> None:
        self.vr_ptr = self.vrs.ctypes.data_as(ctypes.POINTER(ctypes.c_uint32))
        self.buf_ptr = self.buf.ctypes.data_as(ctypes.POINTER(ctypes.c_double))

    def load(self, arr: NDArray[np.float64]) -> None:
        """Copy a component-shaped array into the FMI-ordered buffer (column after column)."""
        if self.ncomp == 1:
            self.buf[:] = arr.reshape(-1)
        else:
            self.buf.reshape(self.ncomp, self.size)[:] = arr.reshape(self.size, self.ncomp).T

    def value(self) -> NDArray[np.float64]:
        """A component-shaped copy of the buffer."""
        if self.ncomp == 1:
            return self.buf.reshape(self.shape).copy()
        return self.buf.reshape(self.ncomp, self.size).T.reshape(self.shape).copy()


class SerializedFmuState:
    """The serialised bytes of an FMU state, produced on first use (array-like, uint8).

    Behaves as a read-only uint8 array for ``np.asarray``, ``copy()``, ``tobytes()`` and
    pickling; all of them serialise the state once (``fmi2SerializeFMUstate``) and keep the
    bytes, so the snapshot stays valid after the FMU or its state handle is gone.
    """

    __slots__ = ("__weakref__", "_data", "_owner", "_token")

    def __init__(self, owner: FmuComponent, token: str) -> None:
        self._owner: FmuComponent | None = owner
        self._token = token
        self._data: NDArray[np.uint8] | None = None

    def materialize(self) -> NDArray[np.uint8]:
        if self._data is None:
            if self._owner is None:
                raise FmuError("FMU state snapshot lost its FMU before being serialised")
            raw = self._owner._serialize(self._token)
            self._data = np.frombuffer(raw, dtype=np.uint8)
            self._owner = None
        return self._data

    def __array__(self, dtype: Any = None, copy: bool | None = None) -> NDArray[Any]:
        data = self.materialize()
        if dtype is not None:
            data = data.astype(dtype, copy=False)
        return data.copy() if copy else data

    def copy(self) -> NDArray[np.uint8]:
        return self.materialize().copy()

    def tobytes(self) -> bytes:
        return self.materialize().tobytes()

    def __len__(self) -> int:
        return int(self.materialize().size)

    def __reduce__(self) -> tuple[Any, ...]:
        return (np.array, (self.materialize(),))

    def __repr__(self) -> str:
        state = "pending" if self._data is None else f"{self._data.size} bytes"
        return f"SerializedFmuState({state})"


class FmuComponent:
    """A tdfrac FMU (FMI 2 or 3) behind the :class:`~components.interface.Component` interface.

    Parameters
    ----------
    path
        The ``.fmu`` file.
    instance_name
        FMI instance name (default: the component name).
    logging_on
        Let the FMU log (FMI 2 pythonfmu forwards even its error messages only when on);
        messages are kept, not printed, and shown in :class:`FmuError`.
    keep_states
        Number of live FMU-state handles kept for fast rollback.
    exchange
        ``"auto"`` (default): whole variables straight to the FMU's tdfrac facade when it runs
        in this interpreter, plain FMI transfers otherwise; ``"fmi"``: plain
        ``fmi2SetReal``/``fmi2GetReal`` (``fmi3*Float64``) only; ``"direct"``: the fast path,
        or an error if it is not available. See :attr:`exchange`.
    """

    def __init__(self, path: str | Path, *, instance_name: str | None = None, logging_on: bool = True,
                 keep_states: int = 4, exchange: str = "auto") -> None:
        from fmpy import extract, read_model_description

        if exchange not in EXCHANGES:
            raise ValueError(f"FmuComponent exchange = {exchange!r}: allowed {', '.join(map(repr, EXCHANGES))}")

        self.path = Path(path)
        self._unzip = Path(extract(str(self.path)))
        self._cleanup = weakref.finalize(self, shutil.rmtree, self._unzip, True)
        self._fmu: Any = None
        self._fatal = False
        self._log: collections.deque[str] = collections.deque(maxlen=40)
        self._states: collections.OrderedDict[str, tuple[Any, Any]] = collections.OrderedDict()
        self._keep = max(1, int(keep_states))
        self._direct: Any = None
        self._pending: set[str] = set()
        try:
            md = read_model_description(str(self._unzip), validate=False)
            info = load_build_info(self._unzip / "resources")
            self.name: str = info["component"]
            self.fmi_version = int(str(md.fmiVersion).split(".")[0])
            self.mesh_sha256: str = info["mesh_sha256"]
            self._n_nodes, self._n_cells = int(info["n_nodes"]), int(info["n_cells"])
            self._vars = {d["name"]: variable_from_dict(d) for d in info["variables"]}
            self._vr = {v.name: v.valueReference for v in md.modelVariables}
            self._transfers = self._make_transfers()
            self._instantiate(md, instance_name or self.name, logging_on)
            self._direct = self._find_direct(exchange)
            self._deferrable = _DEFERRABLE & set(self._vars) if self.name == "flow" else frozenset()
            self._defer_params = bool(self._deferrable) and pressure_iterate_redundant(self.params, 1.0)
            self._scale = self._read_scale()
        except BaseException:
            self.close()
            raise
        self._time = 0.0
        self._is_setup = False

    # -- construction -------------------------------------------------------------------
    def _make_transfers(self) -> dict[str, _Transfer]:
        out = {}
        fields = fmi_fields(self._vars.values(), self._n_nodes, self._n_cells)
        for var in self._vars.values():
            mine = [f for f in fields if f.variable == var.name]
            size = mine[0].size
            if self.fmi_version == 2:
                vrs = np.concatenate([self._block_vrs(f.scalar_names()) for f in mine])
            else:
                vrs = np.asarray([self._vr[f.name] for f in mine], dtype=np.int64)
            shape = _shape(var, self._n_nodes, self._n_cells)
            out[var.name] = _Transfer(vrs=vrs.astype(np.uint32), buf=np.zeros(size * var.ncomp),
                                      ncomp=var.ncomp, size=size, shape=shape)
        return out

    def _block_vrs(self, names: list[str]) -> NDArray[np.int64]:
        """Value references of the scalars of one field (looked up once, at load)."""
        return np.fromiter((self._vr[n] for n in names), dtype=np.int64, count=len(names))

    def _instantiate(self, md: Any, instance_name: str, logging_on: bool) -> None:
        if self.fmi_version == 2:
            from fmpy import calloc, free
            from fmpy.fmi2 import (
                FMU2Slave,
                fmi2CallbackAllocateMemoryTYPE,
                fmi2CallbackFreeMemoryTYPE,
                fmi2CallbackFunctions,
                fmi2CallbackLoggerTYPE,
            )
            from fmpy.logging import addLoggerProxy

            cb = fmi2CallbackFunctions()
            cb.logger = _fmi2_logger(fmi2CallbackLoggerTYPE)
            cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            self._sink_id = next(_SINK_IDS)
            _LOG_SINKS[self._sink_id] = weakref.ref(self)
            cb.componentEnvironment = self._sink_id
            # fmpy's varargs proxy keeps ONE process-wide target: it must never be a callback
            # that dies with this adapter, hence the module-level dispatcher above
            addLoggerProxy(ctypes.byref(cb))
            self._callbacks = cb  # the FMU keeps a pointer to this struct
            fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(self._unzip),
                            modelIdentifier=md.coSimulation.modelIdentifier, instanceName=instance_name)
            self._fmu = fmu
            self._call(fmu.instantiate, callbacks=cb, loggingOn=logging_on)
            self._raw_get, self._raw_set = fmu.fmi2GetReal, fmu.fmi2SetReal
        else:
            from fmpy.fmi3 import FMU3Slave

            fmu = FMU3Slave(guid=md.guid, unzipDirectory=str(self._unzip),
                            modelIdentifier=md.coSimulation.modelIdentifier, instanceName=instance_name)
            self._fmu = fmu
            self._call(fmu.instantiate, loggingOn=logging_on, logMessage=self._log3)
            self._raw_get, self._raw_set = fmu.fmi3GetFloat64, fmu.fmi3SetFloat64
        self._instantiated = True
        self._check_identity()

    def _find_direct(self, exchange: str) -> Any:
        if exchange == "fmi":
            return None
        from fmu.facade import direct_peer

        peer = direct_peer(self._unzip / "resources", self.name, self.mesh_sha256)
        if peer is None and exchange == "direct":
            raise FmuError(f"{self.path.name}: exchange='direct' needs the FMU's tdfrac facade in this "
                           "interpreter (a pythonfmu FMU loaded by this process); use exchange='auto' or 'fmi'")
        return peer

    @property
    def exchange(self) -> str:
        """``"direct"`` when values go straight to the FMU's facade, ``"fmi"`` for plain FMI calls."""
        return "fmi" if self._direct is None else "direct"

    def _log3(self, env: Any, status: int, category: bytes, message: bytes) -> None:
        self._log.append(f"[{status}] {_s(category)}: {_s(message)}")

    def _check_identity(self) -> None:
        vr = [self._vr["n_nodes"], self._vr["n_cells"]]
        ints = self._fmu.getInteger(vr) if self.fmi_version == 2 else self._fmu.getInt32(vr)
        sha = _s(self._fmu.getString([self._vr["mesh_sha256"]])[0])
        if (list(ints), sha) != ([self._n_nodes, self._n_cells], self.mesh_sha256):
            raise FmuError(f"{self.path}: FMU reports n_nodes, n_cells = {list(ints)}, mesh {sha[:12]}; "
                           f"its build info says {self._n_nodes}, {self._n_cells}, {self.mesh_sha256[:12]}")

    def _call(self, fn: Any, *args: Any, **kwargs: Any) -> Any:
        if self._fatal:
            raise FmuError(f"{self.path.name}: an earlier FMI call failed fatally; the instance is unusable")
        try:
            return fn(*args, **kwargs)
        except Exception as e:
            # pythonfmu turns every Python exception into fmi2Fatal/fmi3Fatal and drops its
            # Python instance: no further call (not even terminate) is safe after that
            self._fatal = getattr(e, "status", None) == 4 or self._fatal
            log = "\n  ".join(self._log) or "(no log messages)"
            raise FmuError(f"{self.path.name} ({getattr(self, 'name', '?')}): {e}\n  FMU log:\n  {log}") from e

    # -- Component protocol: declarations ------------------------------------------------
    @property
    def variables(self) -> Mapping[str, Variable]:
        return dict(self._vars)

    @property
    def time(self) -> float:
        return self._time

    @property
    def n_nodes(self) -> int:
        return self._n_nodes

    @property
    def n_cells(self) -> int:
        return self._n_cells

    @functools.cached_property
    def spec(self) -> ComponentSpec:
        """The component spec bundled in the FMU (mesh, material, parameters)."""
        return ComponentSpec.load(self._unzip / "resources" / DATA_DIR / SPEC_FILE)

    # read-only attributes of the in-process solvers, for code that inspects them
    @property
    def params(self) -> Any:
        """The component's parameters (``MechanicsParams`` or ``FlowParams``) as exported."""
        return self.spec.mechanics if self.name == "mechanics" else self.spec.flow

    @property
    def domain(self) -> Any:
        return self.spec.domain

    @property
    def material(self) -> Any:
        return self.spec.material

    # -- data exchange ---------------------------------------------------------------------
    def set(self, name: str, values: Any) -> None:
        """Validate like the in-process components, then one bulk FMI set."""
        var = self._vars.get(name)
        if var is None or var.causality is Causality.OUTPUT:
            allowed = sorted(k for k, v in self._vars.items() if v.causality is not Causality.OUTPUT)
            raise InputError(f"{self.name}: '{name}' is not an input; inputs are {allowed}")
        tr = self._transfers[name]
        arr = _validated(self.name, var, tr.shape, values)
        tr.load(arr)
        if name in self._deferrable and self._inputs_redundant():
            self._pending.add(name)  # kept here; sent when it matters or before a state is taken
            return
        self._pending.discard(name)
        self._push(name, arr)
        if name == "stabilisation_scale":
            self._scale = float(arr)
            if not self._inputs_redundant():
                self._flush_pending()

    def get(self, name: str) -> NDArray[np.float64]:
        """One bulk transfer (FMI get into the persistent buffer, or the fast path); a copy."""
        tr = self._transfers.get(name)
        if tr is None:
            raise InputError(f"{self.name}: unknown variable '{name}'; known {sorted(self._vars)}")
        if name in self._pending:
            return tr.value()
        if self._direct is not None:
            return self._call(self._direct.get_variable, name)
        self._call(self._raw_get, self._fmu.component, tr.vr_ptr, tr.vrs.size, tr.buf_ptr,
                   *(() if self.fmi_version == 2 else (tr.buf.size,)))
        return tr.value()

    def _push(self, name: str, arr: NDArray[np.float64]) -> None:
        """Hand a validated, component-shaped value to the FMU (its buffer already holds it)."""
        if self._direct is not None:
            self._call(self._direct.set_variable, name, arr)
            return
        tr = self._transfers[name]
        self._call(self._raw_set, self._fmu.component, tr.vr_ptr, tr.vrs.size, tr.buf_ptr,
                   *(() if self.fmi_version == 2 else (tr.buf.size,)))

    def _inputs_redundant(self) -> bool:
        """Whether the deferrable inputs have no effect now (the flow's L = α²/K_b, scale 1)."""
        return self._defer_params and self._scale == 1.0

    def _flush_pending(self) -> None:
        for name in sorted(self._pending):
            self._pending.discard(name)
            self._push(name, self._transfers[name].value())

    def _read_scale(self) -> float:
        return float(self.get("stabilisation_scale")) if "stabilisation_scale" in self._vars else 0.0

    # -- stepping --------------------------------------------------------------------------------
    def setup(self, start_time: float = 0.0) -> None:
        """FMI initialisation: setupExperiment (FMI 2) or the ``start_time`` parameter (FMI 3)."""
        fmu = self._fmu
        if self.fmi_version == 2:
            self._call(fmu.setupExperiment, startTime=float(start_time))
            self._call(fmu.enterInitializationMode)
        else:
            self._call(fmu.setFloat64, [self._vr["start_time"]], [float(start_time)])
            self._call(fmu.enterInitializationMode, startTime=float(start_time))
        self._call(fmu.exitInitializationMode)
        self._time = float(start_time)
        self._is_setup = True

    def do_step(self, t: float, dt: float) -> None:
        if not self._is_setup:
            raise RuntimeError(f"{self.name}: call setup() before do_step()")
        if not (np.isfinite(dt) and dt > 0):
            raise InputError(f"{self.name}: dt must be finite and > 0, got {dt!r}")
        if abs(t - self._time) > 1e-9 * max(1.0, abs(self._time), abs(dt)):
            raise InputError(f"{self.name}: do_step(t={t!r}) but component is at t={self._time!r}")
        if self._pending and not self._inputs_redundant():
            self._flush_pending()
        if self.fmi_version == 2:
            self._call(self._fmu.doStep, t, dt, noSetFMUStatePriorToCurrentPoint=False)
        else:
            _, terminate, _, _ = self._call(self._fmu.doStep, t, dt, noSetFMUStatePriorToCurrentPoint=False)
            if terminate:
                raise FmuError(f"{self.name}: FMU asked to terminate at t = {t!r}")
        self._time = t + dt

    # -- state ------------------------------------------------------------------------------------
    def get_state(self) -> ComponentState:
        """The FMU state wrapped in a ComponentState: an immutable snapshot, picklable.

        The FMU-state handle is itself a deep copy inside the FMU; its serialised bytes
        (``fields["fmu_state"]``, a :class:`SerializedFmuState`) are produced only when the
        snapshot leaves this adapter — pickled, copied, turned into an array, restored
        elsewhere — or before the handle is freed, so a coupler that only rolls back within a
        step never pays for serialisation.
        """
        self._flush_pending()  # the state must hold every input as set, like in-process
        handle = self._call(self._fmu.getFMUState)
        token = uuid.uuid4().hex
        lazy = SerializedFmuState(self, token)
        self._remember(token, handle, lazy)
        return ComponentState(
            component=self.name, time=self._time, fields={"fmu_state": lazy},
            extra={"fmi_version": self.fmi_version, "mesh_sha256": self.mesh_sha256, "token": token},
        )

    def set_state(self, state: ComponentState) -> None:
        """Restore a state from :meth:`get_state` (of this or another instance/process)."""
        if state.component != self.name:
            raise InputError(f"{self.name}.set_state: state belongs to '{state.component}'")
        extra = dict(state.extra)
        if "fmu_state" not in state.fields:
            raise InputError(f"{self.name}.set_state: not an FMU state (fields {sorted(state.fields)})")
        if extra.get("mesh_sha256") != self.mesh_sha256 or extra.get("fmi_version") != self.fmi_version:
            raise InputError(f"{self.name}.set_state: state is for another mesh or FMI version")
        token = str(extra.get("token", ""))
        entry = self._states.get(token)
        if entry is None:
            data = np.ascontiguousarray(state.fields["fmu_state"], dtype=np.uint8).tobytes()
            deser = self._fmu.deSerializeFMUstate if self.fmi_version == 2 else self._fmu.deserializeFMUState
            handle = self._call(deser, data)
            self._remember(token or uuid.uuid4().hex, handle, None)
        else:
            handle = entry[0]
            self._states.move_to_end(token)
        self._call(self._fmu.setFMUState, handle)
        self._pending.clear()  # the FMU now holds the state's inputs
        self._time = float(state.time)
        if self._deferrable:
            self._scale = self._read_scale()

    def _serialize(self, token: str) -> bytes:
        entry = self._states.get(token)
        if entry is None or self._fmu is None:
            raise FmuError(f"{self.name}: FMU state {token[:8]} is no longer held by the FMU")
        return bytes(self._call(self._fmu.serializeFMUState, entry[0]))

    def _remember(self, token: str, handle: Any, lazy: SerializedFmuState | None) -> None:
        self._states[token] = (handle, None if lazy is None else weakref.ref(lazy))
        while len(self._states) > self._keep:
            old_token, (old, ref) = next(iter(self._states.items()))
            self._settle(ref)
            del self._states[old_token]
            self._call(self._fmu.freeFMUState, old)

    @staticmethod
    def _settle(ref: weakref.ref[SerializedFmuState] | None) -> None:
        """Serialise a still-referenced snapshot before its FMU-state handle is freed."""
        lazy = ref() if ref is not None else None
        if lazy is not None:
            lazy.materialize()

    # -- life cycle -------------------------------------------------------------------------------
    def close(self) -> None:
        """Free FMU states and the instance, unload the library, delete the unzipped files."""
        fmu, self._fmu = self._fmu, None
        self._direct = None  # the facade must not outlive its FMU instance through this adapter
        if fmu is not None and getattr(self, "_instantiated", False):
            if not self._fatal:
                self._fmu = fmu  # snapshots still referenced get their bytes before the states go
                for _, ref in self._states.values():
                    with contextlib.suppress(Exception):
                        self._settle(ref)
                self._fmu = None
                for handle, _ in self._states.values():
                    with contextlib.suppress(Exception):  # best effort while closing
                        fmu.freeFMUState(handle)
            self._states.clear()
            try:
                if getattr(self, "_is_setup", False) and not self._fatal:
                    fmu.terminate()
            finally:
                fmu.freeInstance()
        _LOG_SINKS.pop(getattr(self, "_sink_id", 0), None)
        self._cleanup()

    def __enter__(self) -> FmuComponent:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return (f"FmuComponent({self.path.name!r}, {self.name}, FMI {self.fmi_version}, "
                f"{self._n_nodes} nodes, {self._n_cells} cells)")


# -- helpers ------------------------------------------------------------------------------------
_LOG_SINKS: dict[int, weakref.ref[FmuComponent]] = {}
_SINK_IDS = itertools.count(1)
_LOGGER2: Any = None


def _dispatch_fmi2_log(env: Any, instance: bytes, status: int, category: bytes, message: bytes) -> None:
    ref = _LOG_SINKS.get(int(env or 0))
    owner = ref() if ref is not None else None
    line = f"[{status}] {_s(category)}: {_s(message)}"
    if owner is None:
        print(f"[{_s(instance)}] {line}", file=sys.stderr)
    else:
        owner._log.append(line)


def _fmi2_logger(cfunctype: Any) -> Any:
    """The one FMI 2 logger callback of the process (created once, never freed)."""
    global _LOGGER2
    if _LOGGER2 is None:
        _LOGGER2 = cfunctype(_dispatch_fmi2_log)
    return _LOGGER2


def _s(b: Any) -> str:
    return b.decode("utf-8", "replace") if isinstance(b, bytes) else str(b)


def _shape(var: Variable, n_nodes: int, n_cells: int) -> tuple[int, ...]:
    if var.location is Location.GLOBAL:
        return () if var.ncomp == 1 else (var.ncomp,)
    n = n_nodes if var.location is Location.NODE else n_cells
    return (n,) if var.ncomp == 1 else (n, var.ncomp)


def _validated(owner: str, var: Variable, shape: tuple[int, ...], values: Any) -> NDArray[np.float64]:
    """The checks of :meth:`components.interface.ComponentBase.set`, same messages."""
    arr = np.asarray(values, dtype=float)
    if arr.shape != shape:
        if arr.size == 1:
            arr = np.full(shape, float(arr.reshape(-1)[0]))
        else:
            raise InputError(f"{owner}.{var.name}: expected shape {shape} ({var.location.value}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr.reshape(-1)))[0])
        raise InputError(f"{owner}.{var.name}: non-finite value at index {bad}")
    if var.lower is not None:
        viol = arr <= var.lower if var.strict_lower else arr < var.lower
        if np.any(viol):
            i = int(np.flatnonzero(viol.reshape(-1))[0])
            op = ">" if var.strict_lower else ">="
            raise InputError(f"{owner}.{var.name}: value {arr.reshape(-1)[i]!r} at index {i} "
                             f"violates {var.name} {op} {var.lower}")
    return arr


def _fmu_files(directory: Path) -> dict[str, Path]:
    ssd = directory / "SystemStructure.ssd"
    if ssd.exists():
        ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription"}
        found = {c.get("name"): directory / c.get("source", "")
                 for c in ET.parse(ssd).getroot().findall(".//ssd:Component", ns)}
        if {"mechanics", "flow"} <= set(found):
            return {k: found[k] for k in ("mechanics", "flow")}
    return {"mechanics": directory / "mechanics.fmu", "flow": directory / "flow.fmu"}


def open_fmu_pair(directory: str | Path, **kwargs: Any) -> tuple[FmuComponent, FmuComponent]:
    """Load ``mechanics`` and ``flow`` FMUs from an export folder and check they share a mesh.

    The folder is the ``--out`` of ``tdfrac export-fmu --all`` (FMUs located through
    ``SystemStructure.ssd``) or any folder holding ``mechanics.fmu`` and ``flow.fmu``.
    ``kwargs`` go to both :class:`FmuComponent` (e.g. ``exchange="fmi"``).
    """
    files = _fmu_files(Path(directory))
    missing = [str(p) for p in files.values() if not p.exists()]
    if missing:
        raise FmuError(f"FMU folder {directory}: missing {', '.join(missing)} "
                       "(write them with: tdfrac export-fmu SCENE --all --out DIR)")
    mech = FmuComponent(files["mechanics"], **kwargs)
    try:
        flow = FmuComponent(files["flow"], **kwargs)
    except BaseException:
        mech.close()
        raise
    problems = [f"{a.path.name} is '{a.name}', expected '{k}'" for k, a in (("mechanics", mech), ("flow", flow))
                if a.name != k]
    if mech.mesh_sha256 != flow.mesh_sha256:
        problems.append(f"meshes differ ({mech.mesh_sha256[:12]} vs {flow.mesh_sha256[:12]})")
    if problems:
        mech.close()
        flow.close()
        raise FmuError(f"FMU folder {directory}: " + "; ".join(problems))
    return mech, flow


def fmu_simulation(mechanics: FmuComponent, flow: FmuComponent, coupling: Any = None, *,
                   schedule: Any = None, initial_pressure: NDArray[np.float64] | float = 0.0,
                   cell_inputs: Mapping[str, NDArray[np.float64]] | None = None,
                   start_time: float = 0.0) -> Any:
    """A :class:`coupler.Simulation` over two FMUs, initialised like :meth:`Simulation.build`.

    ``cell_inputs`` (stiffness_factor, biot_alpha, permeability) are set on both FMUs before
    the coupler initialises, as in-process.
    """
    from .api import Simulation, make_coupler
    from .schedule import WellSchedule
    from .settings import CouplingSettings

    spec = mechanics.spec
    coupling = coupling or CouplingSettings()
    flow.set("initial_pressure", initial_pressure)
    for name, value in (cell_inputs or {}).items():
        targets = [c for c in (mechanics, flow) if name in c.variables]
        if not targets:
            raise KeyError(f"no cell input '{name}'")
        for c in targets:
            c.set(name, value)
    c = make_coupler(mechanics, flow, coupling, spec.material)
    c.initialize(start_time)
    return Simulation(domain=spec.domain, material=spec.material, mechanics=mechanics, flow=flow, coupler=c,
                      schedule=schedule or WellSchedule(), time=start_time)


def _exchange_from_env() -> str:
    """``TDFRAC_FMU_EXCHANGE`` (``auto`` when unset): the exchange path of ``tdfrac run --fmu``."""
    from .scene import Issue, SceneError

    value = os.environ.get("TDFRAC_FMU_EXCHANGE", "auto")
    if value not in EXCHANGES:
        raise SceneError([Issue("TDFRAC_FMU_EXCHANGE", value, f"allowed {', '.join(map(repr, EXCHANGES))}")])
    return value


def check_fmu_scene(scene: Any) -> None:
    """Refuse, before any compute, scene settings that cannot run over FMUs (SceneError).

    * ``topology.refinement.enabled``: tip refinement re-meshes, but an FMU's mesh is fixed
      when it is exported; the controller runs on a mesh pre-refined along a band instead;
    * ``coupling.scheme = "monolithic"``: the block solve needs the in-process operators.
    """
    from .scene import Issue, SceneError

    issues = []
    topo = scene.topology
    if topo.enabled and topo.refinement.enabled:
        issues.append(Issue("topology.refinement.enabled", True,
                            "crack-tip refinement re-meshes, but an FMU's mesh is fixed at export; allowed over "
                            "--fmu: false, with the mesh pre-refined along a band where the crack may grow "
                            "([[mesh.refine]] shape = 'band' or 'fault')"))
    if scene.coupling.scheme == "monolithic":
        issues.append(Issue("coupling.scheme", "monolithic",
                            "the monolithic block solve needs the in-process solvers; allowed over --fmu: "
                            "'fixed_stress', 'fixed_strain', 'drained', 'undrained'"))
    if issues:
        raise SceneError(issues)


def scene_fmu_simulation(scene: Any, fmu_dir: str | Path, state: Mapping[str, Any] | None = None) -> Any:
    """The FMU counterpart of :func:`coupler.build.build_simulation` (``tdfrac run SCENE --fmu DIR``).

    Loads the FMU pair of ``fmu_dir`` and refuses it unless it was exported for this scene's
    mesh, material and parameters (same ``--set`` overrides). The exchange path is
    ``TDFRAC_FMU_EXCHANGE`` (``auto``, ``fmi`` or ``direct``; default ``auto``). ``state`` is a resume
    checkpoint (its damage and time are used; the component states are restored by the caller).
    """
    from .build import build_components, build_schedule, damaged_inputs, initial_damage

    check_fmu_scene(scene)
    exchange = _exchange_from_env()
    comps = build_components(scene)
    domain = state["domain"] if state is not None else comps.domain
    material = state["material"] if state is not None else comps.material
    mech, flow = open_fmu_pair(fmu_dir, exchange=exchange)
    try:
        exported = mech.spec
        wanted = ComponentSpec(domain=domain, material=material, mechanics=comps.mechanics, flow=comps.flow,
                               metadata=exported.metadata)
        if wanted.mesh_sha256 != exported.mesh_sha256:
            raise FmuError(f"FMUs in {fmu_dir} were exported for another mesh ({exported.n_nodes} nodes, "
                           f"scene has {wanted.n_nodes}); re-export with tdfrac export-fmu SCENE --all")
        if wanted.sha256() != exported.sha256():
            raise FmuError(f"FMUs in {fmu_dir} were exported with other material or parameters than this "
                           "scene; re-export with the same --set overrides")
        damage = initial_damage(scene, domain) if state is None else state["damage"]
        return fmu_simulation(mech, flow, scene.coupling.settings(), schedule=build_schedule(scene),
                              initial_pressure=scene.initial.pressure,
                              cell_inputs=damaged_inputs(scene, material, damage),
                              start_time=0.0 if state is None else state["time"])
    except BaseException:
        mech.close()
        flow.close()
        raise

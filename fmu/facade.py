"""The FMI-independent core of the FMU facades: one component, numpy buffers, index tables, state.

:class:`FieldFacade` is what the pythonfmu (FMI 2) and pythonfmu3 (FMI 3) slave classes
delegate to. It

* rebuilds the component from the spec bundled in ``resources/tdfrac_data`` after checking
  that the running code is the exported code (:func:`fmu.bundle.check_runtime`);
* keeps one flat numpy buffer per component variable and maps value references to
  (variable, flat index) with integer tables, so a bulk get/set is one fancy-index per
  variable touched — never a Python loop over values;
* applies inputs lazily: a set that covers a whole variable is handed to the component at
  once (so a bad value fails the ``set`` call), a partial set is staged and handed over
  before the next read, step or state capture;
* offers a same-interpreter fast path to a tdfrac master (:func:`direct_peer`): whole
  variables in and out as numpy arrays, skipping the per-value Python lists of the
  pythonfmu/pythonfmu3 native layer. The values land in the same buffers and component as
  through ``fmi2SetReal``, so plain FMI calls, FMU state and rollback see them unchanged;
* routes FMU state through the component's deep-copied
  :meth:`~components.interface.Component.get_state`/``set_state``, and serialises it with
  pickle (the default pythonfmu state stores only registered scalars, by reference, and so
  silently does not roll back the finite-element fields).

Nothing here imports pythonfmu; :mod:`fmu._fmi2` and :mod:`fmu._fmi3` do.
"""

from __future__ import annotations

import pickle
import weakref
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .bundle import DATA_DIR, SPEC_FILE, BundleMismatch, check_runtime, load_build_info
from .naming import FmiField, fmi_fields, variable_to_dict
from .spec import ComponentSpec

__all__ = ["STATE_FORMAT", "FacadeError", "FieldFacade", "direct_peer", "state_from_bytes", "state_to_bytes"]

STATE_FORMAT = "tdfrac-fmu-state/1"

FmuState = dict[str, Any]


class FacadeError(RuntimeError):
    """An FMI call the facade cannot honour (unknown reference, write to an output, wrong state)."""


#: live facades by their FMU's resources folder (resolved path), for :func:`direct_peer`
_LIVE: dict[str, list[weakref.ref[FieldFacade]]] = {}


def _resources_key(resources: str | Path) -> str:
    return str(Path(resources).resolve())


def _forget(key: str) -> Callable[[weakref.ref[FieldFacade]], None]:
    """Weakref callback: drop a collected facade (and its folder's entry once empty)."""
    def drop(ref: weakref.ref[FieldFacade]) -> None:
        refs = [r for r in _LIVE.get(key, []) if r is not ref]
        if refs:
            _LIVE[key] = refs
        else:
            _LIVE.pop(key, None)
    return drop


def direct_peer(resources: str | Path, kind: str, mesh_sha256: str) -> FieldFacade | None:
    """The facade instantiated from ``resources`` in this interpreter, if there is exactly one.

    A tdfrac master (:class:`coupler.fmu_adapter.FmuComponent`) extracts every FMU into its
    own folder, so after ``fmi2Instantiate`` exactly one live facade is registered under it —
    when the FMU runs in the master's interpreter (pythonfmu shares the host's). Anything else
    (another process, a proxy, two instances from one folder, another component or mesh)
    gives None, and the master keeps to plain FMI calls.
    """
    live = [f for f in (r() for r in _LIVE.get(_resources_key(resources), [])) if f is not None]
    if len(live) != 1 or live[0].kind != kind or live[0].mesh_sha256 != mesh_sha256:
        return None
    return live[0]


class FieldFacade:
    """One component behind FMI-style value references.

    Parameters
    ----------
    kind
        ``"mechanics"`` or ``"flow"``.
    resources
        The FMU's ``resources`` folder (holds ``tdfrac_data/spec.npz`` and ``build_info.json``).
    script
        File of the facade module actually imported, for the bundle check.
    log
        Callable receiving warnings (the slave's ``log``).
    check
        Run the bundle check (disable only for in-process unit tests of a spec folder).
    """

    def __init__(self, kind: str, resources: str | Path, *, script: str | Path,
                 log: Callable[[str], None] | None = None, check: bool = True) -> None:
        data = Path(resources) / DATA_DIR
        self.info = load_build_info(resources)
        if check:
            check_runtime(self.info, script, log)
        if self.info["component"] != kind:
            raise BundleMismatch(f"FMU data is for component '{self.info['component']}', facade is '{kind}'")
        self.spec = ComponentSpec.load(data / SPEC_FILE)
        if self.spec.mesh_sha256 != self.info["mesh_sha256"]:
            raise BundleMismatch("bundled spec does not match the mesh hash recorded at export")
        self.kind = kind
        self.component = self.spec.build(kind)
        c = self.component
        self.n_nodes, self.n_cells, self.mesh_sha256 = c.n_nodes, c.n_cells, self.spec.mesh_sha256
        variables = list(c.variables.values())
        declared = [variable_to_dict(v) for v in variables]
        if declared != self.info["variables"]:
            raise BundleMismatch(f"{kind}: the component declares other variables than at export; re-export")
        self.fields: list[FmiField] = fmi_fields(variables, self.n_nodes, self.n_cells)
        self.variables = {v.name: v for v in variables}
        self._names = [v.name for v in variables]
        self._outputs = frozenset(v.name for v in variables if v.causality.value == "output")
        self._fixed = frozenset(f.variable for f in self.fields if f.variability == "fixed")
        self._shape: dict[str, tuple[int, ...]] = {}
        self._flat: dict[str, NDArray[np.float64]] = {}
        for name in self._names:
            value = np.asarray(c.get(name), dtype=float)
            self._shape[name] = value.shape
            self._flat[name] = value.reshape(-1).copy()
        self._fresh: set[str] = set(self._names)
        self._dirty: set[str] = set()
        self.start_time = 0.0
        self.initialized = False
        self._header = {"component": kind, "mesh_sha256": self.mesh_sha256, "module": self.info["module"]}
        # value-reference tables, filled by bind_scalars / bind_arrays
        self._vr_var = np.zeros(0, dtype=np.int64)
        self._vr_flat = np.zeros(0, dtype=np.int64)
        self._vr_field = np.zeros(0, dtype=np.int64)
        self._array_vr: dict[int, FmiField] = {}
        key = _resources_key(resources)
        _LIVE[key] = [r for r in _LIVE.get(key, []) if r() is not None] + [weakref.ref(self, _forget(key))]

    # -- value references -------------------------------------------------------------
    def bind_scalars(self, first_vr: int) -> list[tuple[FmiField, int]]:
        """FMI 2 layout: field after field, one value reference per entry from ``first_vr``.

        Returns (field, first value reference) per field.
        """
        total = first_vr + sum(f.size for f in self.fields)
        vr_var = np.full(total, -1, dtype=np.int64)
        vr_flat = np.full(total, -1, dtype=np.int64)
        vr_field = np.full(total, -1, dtype=np.int64)
        out = []
        vr = first_vr
        for k, f in enumerate(self.fields):
            var = self._names.index(f.variable)
            vr_var[vr:vr + f.size] = var
            vr_flat[vr:vr + f.size] = np.arange(f.size) * f.ncomp + f.component
            vr_field[vr:vr + f.size] = k
            out.append((f, vr))
            vr += f.size
        self._vr_var, self._vr_flat, self._vr_field = vr_var, vr_flat, vr_field
        return out

    def bind_arrays(self, vrs: Mapping[int, FmiField]) -> None:
        """FMI 3 layout: one value reference per field (an array, or a scalar for globals)."""
        self._array_vr = dict(vrs)

    def is_array_vr(self, vr: int) -> bool:
        return vr in self._array_vr

    # -- buffers ------------------------------------------------------------------------
    def _refresh(self, name: str) -> None:
        if name not in self._fresh:
            self._flat[name][:] = np.asarray(self.component.get(name), dtype=float).reshape(-1)
            self._fresh.add(name)

    def _flush(self, names: Sequence[str] | None = None) -> None:
        todo = [n for n in (self._dirty if names is None else names) if n in self._dirty]
        for name in todo:
            self._dirty.discard(name)
            try:
                self.component.set(name, self._flat[name].reshape(self._shape[name]))
            except Exception:
                self._fresh.discard(name)  # the component kept its old value; re-read it
                raise
        if todo:
            self._fresh -= self._outputs  # outputs may depend on inputs (σ̄ on p)

    def _check_writable(self, name: str) -> None:
        if name in self._outputs:
            raise FacadeError(f"{self.kind}: '{name}' is an output and cannot be set")
        if name in self._fixed and self.initialized:
            raise FacadeError(f"{self.kind}: fixed parameter '{name}' cannot change after initialisation")

    def _write(self, name: str, idx: NDArray[np.int64] | slice, values: NDArray[np.float64], full: bool) -> None:
        self._check_writable(name)
        flat = self._flat[name]
        if not full and name not in self._dirty:
            self._refresh(name)  # keep the current values of the entries not written
        flat[idx] = values
        self._dirty.add(name)
        self._fresh.add(name)
        if full:
            self._flush([name])

    def values(self, f: FmiField) -> NDArray[np.float64]:
        """Current values of one field (a copy)."""
        self._flush()
        self._refresh(f.variable)
        return self._flat[f.variable][f.component::f.ncomp].copy()

    # -- FMI 2: scalars -------------------------------------------------------------------
    def _groups(self, vrs: Sequence[int]) -> tuple[int, list[tuple[int, Any, Any]]]:
        """Split a request by variable: (variable, positions in the request, flat indices).

        A request that is one contiguous run of one field (what a bulk master sends) maps
        to a strided slice of the variable's buffer; anything else to index arrays.
        """
        vr = np.fromiter(vrs, dtype=np.int64, count=len(vrs)) if isinstance(vrs, list) else \
            np.asarray(vrs, dtype=np.int64).reshape(-1)
        n = vr.size
        if n == 0:
            return 0, []
        if vr.min() < 0 or vr.max() >= self._vr_var.size:
            raise FacadeError(f"{self.kind}: value reference out of range in {vr.min()}..{vr.max()}")
        first, last = int(vr[0]), int(vr[-1])
        if (last - first == n - 1 and self._vr_field[first] == self._vr_field[last] >= 0
                and (n < 3 or bool(np.all(np.diff(vr) == 1)))):
            f = self.fields[int(self._vr_field[first])]
            start = int(self._vr_flat[first])
            return n, [(int(self._vr_var[first]), slice(None), slice(start, start + (n - 1) * f.ncomp + 1, f.ncomp))]
        var = self._vr_var[vr]
        vmin, vmax = int(var.min()), int(var.max())
        if vmin < 0:
            raise FacadeError(f"{self.kind}: value reference {int(vr[np.argmin(var)])} is not a Real field")
        if vmin == vmax:
            return n, [(vmin, slice(None), self._vr_flat[vr])]
        return n, [(int(v), var == v, self._vr_flat[vr[var == v]]) for v in np.unique(var)]

    def get_scalars(self, vrs: Sequence[int]) -> list[float]:
        """Values of FMI 2 scalar references, vectorised per variable."""
        n, groups = self._groups(vrs)
        self._flush()
        if len(groups) == 1 and isinstance(groups[0][1], slice):
            name = self._names[groups[0][0]]
            self._refresh(name)
            return self._flat[name][groups[0][2]].tolist()
        out = np.empty(n)
        for v, sel, idx in groups:
            name = self._names[v]
            self._refresh(name)
            out[sel] = self._flat[name][idx]
        return out.tolist()

    def set_scalars(self, vrs: Sequence[int], values: Sequence[float]) -> None:
        """Write FMI 2 scalar references, vectorised per variable."""
        n, groups = self._groups(vrs)
        vals = (np.fromiter(values, dtype=float, count=len(values)) if isinstance(values, list)
                else np.asarray(values, dtype=float).reshape(-1))
        if vals.size != n:
            raise FacadeError(f"{self.kind}: {n} value references but {vals.size} values")
        for v, sel, idx in groups:
            name = self._names[v]
            size = self._flat[name].size
            if isinstance(idx, slice):
                full = idx.step == 1 and idx.start == 0 and idx.stop == size
            else:
                full = idx.size == size and bool(np.all(np.diff(idx) > 0))
            self._write(name, idx, vals[sel], full)

    # -- FMI 3: arrays ------------------------------------------------------------------------
    def _field(self, vr: int) -> FmiField:
        try:
            return self._array_vr[vr]
        except KeyError:
            raise FacadeError(f"{self.kind}: value reference {vr} is not a Float64 field") from None

    def field_size(self, vr: int) -> int:
        return self._field(vr).size

    def get_array(self, vr: int) -> NDArray[np.float64]:
        """Values of one FMI 3 field (array or scalar), a view into the buffer: copy before keeping."""
        f = self._field(vr)
        self._flush()
        self._refresh(f.variable)
        return self._flat[f.variable][f.component::f.ncomp]

    def set_array(self, vr: int, values: Sequence[float] | NDArray[np.float64]) -> None:
        """Write a whole FMI 3 field."""
        f = self._field(vr)
        vals = np.asarray(values, dtype=float).reshape(-1)
        if vals.size != f.size:
            raise FacadeError(f"{self.kind}: field '{f.name}' has {f.size} values, got {vals.size}")
        full = f.ncomp == 1
        self._write(f.variable, slice(f.component, None, f.ncomp), vals, full)

    # -- same-interpreter fast path (direct_peer) --------------------------------------------
    def set_variable(self, name: str, value: NDArray[np.float64]) -> None:
        """Write a whole variable in the component's shape (what a full ``fmi2SetReal`` does)."""
        if name not in self._flat:
            raise FacadeError(f"{self.kind}: no variable '{name}'")
        self._check_writable(name)
        vals = np.asarray(value, dtype=float).reshape(-1)
        if vals.size != self._flat[name].size:
            raise FacadeError(f"{self.kind}: '{name}' has {self._flat[name].size} values, got {vals.size}")
        self._write(name, slice(None), vals, True)

    def get_variable(self, name: str) -> NDArray[np.float64]:
        """A whole variable in the component's shape, a copy (what a full ``fmi2GetReal`` reads)."""
        if name not in self._flat:
            raise FacadeError(f"{self.kind}: no variable '{name}'")
        self._flush()
        self._refresh(name)
        return self._flat[name].reshape(self._shape[name]).copy()

    # -- stepping ------------------------------------------------------------------------------
    def exit_initialization(self) -> None:
        """Hand staged inputs over and set the component up at :attr:`start_time`."""
        if self.initialized:
            return
        self._flush()
        self.component.setup(self.start_time)
        self.initialized = True
        self._fresh.clear()

    def do_step(self, current_time: float, step_size: float) -> bool:
        self.exit_initialization()
        self._flush()
        self.component.do_step(current_time, step_size)
        self._fresh.clear()  # the step may change inputs too (flow's reference stress)
        return True

    def expect(self, name: str, value: Any) -> None:
        """Setter of the read-only identity parameters: accept only the FMU's own value."""
        own = {"n_nodes": self.n_nodes, "n_cells": self.n_cells, "mesh_sha256": self.mesh_sha256}[name]
        if value != own:
            raise FacadeError(f"{self.kind}: this FMU has {name} = {own!r}; cannot set {value!r}")

    # -- state ----------------------------------------------------------------------------------
    def get_state(self) -> FmuState:
        """FMU state: the component's deep-copied state plus an identity header."""
        self._flush()
        return {"header": dict(self._header), "state": self.component.get_state(), "bytes": None}

    def set_state(self, handle: FmuState) -> None:
        """Restore an FMU state (deep-copied into the component, the handle stays intact)."""
        header = handle.get("header", {})
        if header.get("component") != self.kind or header.get("mesh_sha256") != self.mesh_sha256:
            raise FacadeError(
                f"{self.kind}: FMU state belongs to component '{header.get('component')}' on mesh "
                f"{str(header.get('mesh_sha256'))[:12]}, this FMU is '{self.kind}' on {self.mesh_sha256[:12]}")
        if not self.initialized:
            self.exit_initialization()
        self._dirty.clear()
        self._fresh.clear()
        self.component.set_state(handle["state"])


def state_to_bytes(handle: FmuState) -> bytes:
    """Serialise an FMU state (cached on the handle: FMI asks for the size, then the bytes)."""
    if handle.get("bytes") is None:
        handle["bytes"] = pickle.dumps(
            {"format": STATE_FORMAT, "header": handle["header"], "state": handle["state"]}, protocol=5)
    return handle["bytes"]


def state_from_bytes(data: bytes) -> FmuState:
    """Inverse of :func:`state_to_bytes`."""
    raw = bytes(data)
    doc = pickle.loads(raw)
    if not isinstance(doc, dict) or doc.get("format") != STATE_FORMAT:
        fmt = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise FacadeError(f"serialized FMU state has format {fmt!r}, expected {STATE_FORMAT!r}")
    return {"header": doc["header"], "state": doc["state"], "bytes": raw}

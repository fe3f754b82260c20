"""The one component interface shared by mechanics, flow, FMU adapters and the coupler.

A component is a steppable solver with declared variables, in the spirit of FMI 2
co-simulation but numpy in, numpy out:

* every variable has a name, a causality (parameter, input or output), a location
  (``node``: one value per mesh vertex, ``cell``: one per triangle, ``global``: one value)
  a unit and a number of components per location (2 for nodal displacement);
* ``setup(start_time)`` prepares the component and fixes its time;
* ``set(name, values)`` and ``get(name)`` move data in and out; ``get`` returns a copy;
* ``do_step(t, dt)`` advances from ``t`` (which must equal the component's time) to ``t + dt``;
* ``get_state()`` returns a deep copy of everything that evolves, ``set_state(state)``
  restores it, so that a master can roll back a step (FMI ``get/setFMUstate``);
* an optional class attribute ``memoryless = True`` declares that ``do_step``'s results
  depend only on the current inputs and parameters, never on earlier steps (quasi-static
  mechanics): a master may then repeat the last step from its start time without
  ``set_state`` (components without the attribute count as having memory).

Nothing here imports an FMI library: the FMU facades in :mod:`fmu` and the fmpy adapter in
:mod:`coupler` wrap this interface, never the other way round.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "Causality",
    "Component",
    "ComponentBase",
    "ComponentState",
    "InputError",
    "Location",
    "Variable",
    "all_finite",
    "copy_once",
    "mean_stress_names",
]


def mean_stress_names(flow: Any) -> tuple[str, str]:
    """Names of the σ̄ input and its reference σ̄ⁿ that ``flow`` integrates.

    ``("mean_total_stress_vertices", "reference_mean_total_stress_vertices")`` when the flow
    takes σ̄ at the cells' vertices (``FlowParams(stress_exchange="vertices")``, exact for P2
    mechanics), else the cell means. The mechanics outputs σ̄ under the same input name.
    """
    if "mean_total_stress_vertices" in flow.variables:
        return "mean_total_stress_vertices", "reference_mean_total_stress_vertices"
    return "mean_total_stress", "reference_mean_total_stress"


def all_finite(a: NDArray[np.float64]) -> bool:
    """True if every entry of the float array ``a`` is finite.

    One pass without a temporary: a NaN or ±inf makes ``a·a`` non-finite, so only an
    overflowing (or non-finite) sum of squares needs the entry-wise check.
    """
    v = np.ravel(a)
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow only sends us to the full check
        s = v @ v
    if np.isfinite(s):
        return True
    return bool(np.all(np.isfinite(v)))


class Causality(str, Enum):
    """FMI causality of a variable."""

    PARAMETER = "parameter"
    INPUT = "input"
    OUTPUT = "output"


class Location(str, Enum):
    """Where a field lives on the mesh."""

    NODE = "node"
    CELL = "cell"
    GLOBAL = "global"


class InputError(ValueError):
    """A value handed to a component is malformed (shape, finiteness, range)."""


@dataclass(frozen=True, kw_only=True)
class Variable:
    """Declaration of one exchanged variable.

    Examples
    --------
    >>> v = Variable(name="pressure", causality=Causality.OUTPUT, location=Location.NODE,
    ...              unit="Pa", description="pore pressure")
    >>> v.location.value
    'node'
    """

    #: identifier, unique within a component
    name: str
    causality: Causality
    location: Location
    #: SI unit string, e.g. ``"Pa"`` or ``"m^2"``
    unit: str
    description: str = ""
    #: values per location entry (2 for a 2D vector field)
    ncomp: int = 1
    #: inclusive lower bound checked on ``set`` (None: unbounded)
    lower: float | None = None
    #: True if the lower bound is strict
    strict_lower: bool = False


@dataclass(frozen=True)
class ComponentState:
    """A deep-copied snapshot of everything that evolves in a component.

    ``fields`` holds numpy arrays that the snapshot owns (components build it from fresh
    copies), ``extra`` any other picklable data. Mutating a live component after
    ``get_state`` never changes a snapshot, and ``set_state`` copies out of it (or, as the
    flow does, holds its arrays read-only until its next ``get_state``), so restoring a
    snapshot never lets the component change it; :meth:`copy` gives an independent duplicate.

    A snapshot is a value: do not write into its arrays. Components may skip, in
    ``set_state``, the fields they have not replaced since they took or last restored this
    very snapshot (those still hold copies of its values).
    """

    component: str
    time: float
    fields: Mapping[str, NDArray[Any]] = field(default_factory=dict)
    extra: Mapping[str, Any] = field(default_factory=dict)

    def copy(self) -> ComponentState:
        """Return an independent deep copy."""
        return ComponentState(
            component=self.component,
            time=float(self.time),
            fields={k: np.array(v, copy=True) for k, v in self.fields.items()},
            extra=copy.deepcopy(dict(self.extra)),
        )


@runtime_checkable
class Component(Protocol):
    """What the coupler needs from a steppable component."""

    name: str

    @property
    def variables(self) -> Mapping[str, Variable]: ...

    @property
    def time(self) -> float: ...

    @property
    def n_nodes(self) -> int: ...

    @property
    def n_cells(self) -> int: ...

    def setup(self, start_time: float = 0.0) -> None: ...

    def set(self, name: str, values: Any) -> None: ...

    def get(self, name: str) -> NDArray[np.float64]: ...

    def do_step(self, t: float, dt: float) -> None: ...

    def get_state(self) -> ComponentState: ...

    def set_state(self, state: ComponentState) -> None: ...


def copy_once(a: NDArray[Any], copies: dict[int, tuple[NDArray[Any], NDArray[Any]]]) -> NDArray[Any]:
    """A fresh copy of ``a``, the same one for every call with the same array and ``copies``.

    Live fields are replaced, never written in place, so fields that shared one array may
    share one copy; the copies alias neither the originals nor anything else.
    """
    c = copies.get(id(a))
    if c is None or c[0] is not a:
        c = (a, np.array(a, copy=True))
        copies[id(a)] = c
    return c[1]


class ComponentBase:
    """Variable bookkeeping shared by the in-process components (composition helper).

    Subclasses declare ``_declare()`` returning their variables, keep inputs in
    ``self._inputs`` (validated and copied by :meth:`set`) and implement ``_output(name)``
    and ``_step(dt)``. Inputs that change a system matrix are listed in
    ``_matrix_inputs``; setting one of them to a *different* value marks the matrices dirty,
    so the factorisation is reused as long as nothing changes.
    """

    name: str = "component"
    #: True if ``do_step`` depends only on the current inputs and parameters (no memory of
    #: earlier steps): the last step may then be repeated from its start time
    memoryless: bool = False
    _matrix_inputs: frozenset[str] = frozenset()
    #: inputs whose versions change only when their value does (matrix inputs always are);
    #: others, such as the pressure that changes every iteration, bump their version on every
    #: ``set``, without the cost of a comparison
    _tracked_inputs: frozenset[str] = frozenset()
    #: outputs whose ``_output`` builds a new array on every call, so ``get`` need not copy it
    _fresh_outputs: frozenset[str] = frozenset()

    def __init__(self, n_nodes: int, n_cells: int) -> None:
        self._n_nodes = int(n_nodes)
        self._n_cells = int(n_cells)
        self._vars = {v.name: v for v in self._declare()}
        self._inputs: dict[str, NDArray[np.float64]] = {}
        #: bumped whenever an input's value really changes (caches key on it)
        self._version: dict[str, int] = {}
        self._time = 0.0
        self._is_setup = False
        self._dirty = True
        #: start time of the last step (a memoryless component may repeat that step)
        self._step_start: float | None = None
        #: the snapshot last taken or restored, and the live objects that held its values
        self._synced: tuple[ComponentState, dict[str, Any]] | None = None

    # -- declarations ---------------------------------------------------------------
    def _declare(self) -> list[Variable]:  # pragma: no cover - abstract
        raise NotImplementedError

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

    def _shape(self, var: Variable) -> tuple[int, ...]:
        n = {Location.NODE: self._n_nodes, Location.CELL: self._n_cells, Location.GLOBAL: 1}[
            var.location
        ]
        if var.location is Location.GLOBAL:
            return () if var.ncomp == 1 else (var.ncomp,)
        return (n,) if var.ncomp == 1 else (n, var.ncomp)

    # -- data exchange --------------------------------------------------------------
    def set(self, name: str, values: Any) -> None:
        """Set an input or parameter; scalars broadcast over the location."""
        var = self._vars.get(name)
        if var is None or var.causality is Causality.OUTPUT:
            allowed = sorted(k for k, v in self._vars.items() if v.causality != Causality.OUTPUT)
            raise InputError(f"{self.name}: '{name}' is not an input; inputs are {allowed}")
        shape = self._shape(var)
        arr = np.asarray(values, dtype=float)
        if arr.shape != shape:
            if arr.size == 1:
                arr = np.full(shape, float(arr.reshape(-1)[0]))
            else:
                raise InputError(
                    f"{self.name}.{name}: expected shape {shape} ({var.location.value}), "
                    f"got {arr.shape}"
                )
        if not all_finite(arr):
            bad = int(np.flatnonzero(~np.isfinite(arr.reshape(-1)))[0])
            raise InputError(f"{self.name}.{name}: non-finite value at index {bad}")
        if var.lower is not None:
            viol = arr <= var.lower if var.strict_lower else arr < var.lower
            if np.any(viol):
                i = int(np.flatnonzero(viol.reshape(-1))[0])
                op = ">" if var.strict_lower else ">="
                raise InputError(
                    f"{self.name}.{name}: value {float(arr.reshape(-1)[i])!r} at index {i} "
                    f"violates {name} {op} {var.lower}"
                )
        self._store(name, arr)

    def _store(self, name: str, arr: NDArray[np.float64], *, owned: bool = False) -> None:
        """Keep ``arr`` as input ``name``: a copy, or ``arr`` itself if ``owned`` (a fresh float array)."""
        old = self._inputs.get(name)
        if name not in self._matrix_inputs and name not in self._tracked_inputs:
            # bumped without comparing values (that would cost as much as the copy)
            self._version[name] = self._version.get(name, 0) + 1
            self._inputs[name] = arr if owned else np.array(arr, dtype=float, copy=True)
            return
        if old is None or old.shape != arr.shape or not np.array_equal(old, arr):
            self._version[name] = self._version.get(name, 0) + 1
            if name in self._matrix_inputs:
                self._dirty = True
        self._inputs[name] = arr if owned else np.array(arr, dtype=float, copy=True)

    def _restore_inputs(self, fields: Mapping[str, NDArray[np.float64]],
                        copies: dict[int, tuple[NDArray[Any], NDArray[Any]]] | None = None) -> None:
        """Restore inputs saved by ``get_state`` (keys ``in:<name>``), without re-validation.

        ``copies`` (see :func:`copy_once`) shares one copy between fields that share one array.
        """
        copies = {} if copies is None else copies
        for k, v in fields.items():
            if k.startswith("in:"):
                name = k[3:]
                if name not in self._vars:
                    raise InputError(f"{self.name}.set_state: unknown input '{name}' in state")
                self._store(name, copy_once(v, copies), owned=True)

    def _versions(self, *names: str) -> tuple[int, ...]:
        return tuple(self._version.get(n, 0) for n in names)

    def get(self, name: str) -> NDArray[np.float64]:
        """Return a copy of a variable's current value."""
        var = self._vars.get(name)
        if var is None:
            raise InputError(f"{self.name}: unknown variable '{name}'; known {sorted(self._vars)}")
        if var.causality is Causality.OUTPUT:
            out = self._output(name)
            if name in self._fresh_outputs:  # a new array nobody else holds: no second copy
                return np.asarray(out, dtype=float)
            return np.array(out, dtype=float, copy=True)
        return np.array(self._inputs[name], copy=True)

    def _output(self, name: str) -> NDArray[np.float64]:  # pragma: no cover - abstract
        raise NotImplementedError

    # -- stepping -------------------------------------------------------------------
    def setup(self, start_time: float = 0.0) -> None:
        self._time = float(start_time)
        self._is_setup = True

    def _check_step(self, t: float, dt: float) -> None:
        if not self._is_setup:
            raise RuntimeError(f"{self.name}: call setup() before do_step()")
        if not (np.isfinite(dt) and dt > 0):
            raise InputError(f"{self.name}: dt must be finite and > 0, got {dt!r}")
        repeat = self.memoryless and self._step_start is not None and self._at(t, self._step_start, dt)
        if not (self._at(t, self._time, dt) or repeat):
            raise InputError(f"{self.name}: do_step(t={t!r}) but component is at t={self._time!r}")
        self._step_start = float(t)

    @staticmethod
    def _at(t: float, when: float, dt: float) -> bool:
        return abs(t - when) <= 1e-9 * max(1.0, abs(when), abs(dt))

    # -- state helpers ----------------------------------------------------------------
    def _live_fields(self) -> dict[str, Any]:  # pragma: no cover - abstract
        """The live objects behind every state field (key as in ``get_state``)."""
        raise NotImplementedError

    def _snapshot(self, *, extra: Mapping[str, Any] | None = None) -> ComponentState:
        """A snapshot of fresh copies of :meth:`_live_fields`, remembered for :meth:`_changed_keys`."""
        live = self._live_fields()
        copies: dict[int, tuple[NDArray[Any], NDArray[Any]]] = {}  # shared arrays: one copy
        state = ComponentState(component=self.name, time=self._time,
                               fields={k: copy_once(v, copies) for k, v in live.items()},
                               extra=dict(extra or {}))
        self._synced = (state, live)
        return state

    def _changed_keys(self, state: ComponentState) -> list[str]:
        """State fields that ``set_state(state)`` must copy back.

        All of them, unless ``state`` is the snapshot last taken or restored: then only the
        fields whose live object was replaced since (the others still hold copies of the
        snapshot's values, because live fields are replaced, never written in place).
        """
        if self._synced is None or self._synced[0] is not state:
            return list(state.fields)
        before = self._synced[1]
        live = self._live_fields()
        return [k for k in state.fields if k not in live or live[k] is not before.get(k)]

    def _mark_synced(self, state: ComponentState) -> None:
        self._synced = (state, self._live_fields())

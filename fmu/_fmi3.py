"""FMI 3 (pythonfmu3) half of the facades: array variables delegating to :class:`FieldFacade`.

Each field is one ``Float64`` array (``Dimension(start=n)``) or a scalar for globals, so a
bulk transfer is one value reference. pythonfmu3 traps worked around here:

* the default array setter calls ``np.reshape(..., newshape=)``, removed in numpy 2.4, and
  rebinds the attribute — ``get_float64``/``set_float64`` are overridden instead;
* array start values longer than 1000 characters are cut to their first *character*
  (``MAX_LENGTH``) — :class:`_Float64Field` writes one value when all entries agree
  (FMI 3: a single start value means "all equal") and the full list otherwise;
* ``fmi3EnterInitializationMode`` never passes the start time to Python — the FMU has a
  ``start_time`` parameter [s] instead (default 0).

Value references: 0 ``n_nodes``, 1 ``n_cells``, 2 ``mesh_sha256``, 3 ``start_time``, 4 ``time``
(the independent variable FMI 3 requires), then one per field in the component's declaration
order (see :mod:`fmu.naming`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
from pythonfmu3 import Dimension, Float64, Fmi3Causality, Fmi3Status, Fmi3Variability, Int32, String, Unit

from .bundle import tdfrac_version
from .facade import FieldFacade, state_from_bytes, state_to_bytes
from .naming import UNIT_EXPONENTS

__all__ = ["Fmi3FieldMixin"]

_CAUSALITY = {"input": Fmi3Causality.input, "output": Fmi3Causality.output,
              "parameter": Fmi3Causality.parameter}
_VARIABILITY = {"continuous": Fmi3Variability.continuous, "tunable": Fmi3Variability.tunable,
                "fixed": Fmi3Variability.fixed}


class _Float64Field(Float64):
    """Float64 whose start value round-trips exactly (``repr``, not ``.16g``) and is never truncated.

    An array start is written in full, or as one value when all entries agree.
    """

    def get_start_str(self, value: Any, formatter: Callable[[Any], str]) -> str:
        if not self.dimensions:
            return repr(float(value))
        vals = np.asarray(value, dtype=float).reshape(-1)
        if vals.size and np.all(vals == vals[0]):
            return repr(float(vals[0]))
        return " ".join(map(repr, vals.tolist()))


class Fmi3FieldMixin:
    """Registers identity parameters and field arrays, delegates everything to a facade."""

    #: ``"mechanics"`` or ``"flow"``, set by the concrete slave class
    component_kind: ClassVar[str]
    #: ``__file__`` of the concrete facade module (hashed by the bundle check)
    _script_file: ClassVar[str]

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)  # type: ignore[call-arg]
        self.author = "tdfrac"
        self.version = tdfrac_version()
        self.description = type(self).__doc__
        f = self._facade = FieldFacade(self.component_kind, self.resources, script=self._script_file,
                                       log=lambda m: self.log(m, Fmi3Status.warning))
        fixed, par = Fmi3Variability.fixed, Fmi3Causality.parameter
        self.register_variable(Int32("n_nodes", causality=par, variability=fixed, getter=lambda: f.n_nodes,
                                     setter=lambda v: f.expect("n_nodes", int(v)),
                                     description="number of mesh nodes (length of nodal fields)"))
        self.register_variable(Int32("n_cells", causality=par, variability=fixed, getter=lambda: f.n_cells,
                                     setter=lambda v: f.expect("n_cells", int(v)),
                                     description="number of mesh cells (length of cell fields)"))
        self.register_variable(String("mesh_sha256", causality=par, variability=fixed,
                                      getter=lambda: f.mesh_sha256,
                                      setter=lambda v: f.expect("mesh_sha256", str(v)),
                                      description="SHA-256 of mesh points and cells"))
        self.register_variable(Float64("start_time", causality=par, variability=fixed, unit="s",
                                       getter=lambda: f.start_time, setter=self._set_start_time,
                                       description="time at initialisation (FMI 3 start time is not "
                                                   "passed to Python by pythonfmu3)"))
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous, unit="s",
                                       getter=lambda: float(f.component.time), description="simulation time"))
        units = {"s"}
        vrs = {}
        for field in f.fields:
            dims = [Dimension(start=str(field.size))] if field.indexed else []
            var = _Float64Field(
                field.name, causality=_CAUSALITY[field.causality], variability=_VARIABILITY[field.variability],
                description=field.description, unit=field.unit, dimensions=dims,
                getter=lambda fld=field: f.values(fld).tolist() if fld.indexed else float(f.values(fld)[0]),
                setter=_no_setter)
            self.register_variable(var)
            vrs[var.value_reference] = field
            units.add(field.unit)
        f.bind_arrays(vrs)
        self.register_units([Unit(u, **UNIT_EXPONENTS.get(u, {})) for u in sorted(units)])

    def _set_start_time(self, value: float) -> None:
        self._facade.start_time = float(value)

    # -- data ------------------------------------------------------------------------------
    def get_float64(self, vrs: list[int]) -> list[float]:
        f = self._facade
        if len(vrs) == 1 and f.is_array_vr(vrs[0]):
            return f.get_array(vrs[0]).tolist()
        parts = [f.get_array(vr) if f.is_array_vr(vr) else np.asarray([self.vars[vr].getter()], dtype=float)
                 for vr in vrs]  # one entry per variable, not per value
        return np.concatenate(parts).tolist() if parts else []

    def set_float64(self, vrs: list[int], values: list[float]) -> None:
        f = self._facade
        vals = np.fromiter(values, dtype=float, count=len(values))
        offset = 0
        for vr in vrs:  # one entry per variable, not per value
            if f.is_array_vr(vr):
                n = f.field_size(vr)
                f.set_array(vr, vals[offset:offset + n])
            else:
                n = 1
                self.vars[vr].setter(float(vals[offset]))
            offset += n
        if offset != vals.size:
            raise ValueError(f"set_float64: {vals.size} values for {offset} entries")

    # -- life cycle ----------------------------------------------------------------------------
    def exit_initialization_mode(self) -> None:
        self._facade.exit_initialization()

    def do_step(self, current_time: float, step_size: float) -> bool:
        return self._facade.do_step(current_time, step_size)

    # -- state -------------------------------------------------------------------------------
    def _get_fmu_state(self) -> dict[str, Any]:
        return self._facade.get_state()

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        self._facade.set_state(state)

    _fmu_state_to_bytes = staticmethod(state_to_bytes)
    _fmu_state_from_bytes = staticmethod(state_from_bytes)


def _no_setter(value: Any) -> None:  # pragma: no cover - set_float64 is overridden
    raise RuntimeError("field arrays are written through set_float64")

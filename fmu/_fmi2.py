"""FMI 2 (pythonfmu) half of the facades: variable registration and delegation to :class:`FieldFacade`.

:class:`Fmi2FieldMixin` is not itself an ``Fmi2Slave``: each facade module defines exactly
one ``Fmi2Slave`` subclass, ``class X(Fmi2FieldMixin, Fmi2Slave)``, which only names its
component. pythonfmu calls ``get_real``/``set_real`` with lists of value references; the
mixin overrides them with the facade's vectorised index tables, and overrides the state
hooks with the component's deep-copied state.

Value references: 0 ``n_nodes``, 1 ``n_cells``, 2 ``mesh_sha256``, then the Real fields
block after block (``pressure[1]`` … ``pressure[n]``, ...), in the component's declaration
order (see :mod:`fmu.naming`).
"""

from __future__ import annotations

from typing import Any, ClassVar

from pythonfmu import Fmi2Causality, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

from .bundle import describe_variables, tdfrac_version
from .facade import FieldFacade, state_from_bytes, state_to_bytes

__all__ = ["Fmi2FieldMixin"]

_CAUSALITY = {"input": Fmi2Causality.input, "output": Fmi2Causality.output,
              "parameter": Fmi2Causality.parameter}
_VARIABILITY = {"continuous": Fmi2Variability.continuous, "tunable": Fmi2Variability.tunable,
                "fixed": Fmi2Variability.fixed}


class Fmi2FieldMixin:
    """Registers the identity parameters and field scalars, delegates everything to a facade."""

    #: ``"mechanics"`` or ``"flow"``, set by the concrete slave class
    component_kind: ClassVar[str]
    #: ``__file__`` of the concrete facade module (hashed by the bundle check)
    _script_file: ClassVar[str]
    author = "tdfrac"
    version = tdfrac_version()

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)  # type: ignore[call-arg]
        f = self._facade = FieldFacade(self.component_kind, self.resources, script=self._script_file,
                                       log=lambda m: self.log(m, Fmi2Status.warning))
        fixed, par = Fmi2Variability.fixed, Fmi2Causality.parameter
        self.register_variable(Integer("n_nodes", causality=par, variability=fixed, getter=lambda: f.n_nodes,
                                       setter=lambda v: f.expect("n_nodes", int(v)),
                                       description="number of mesh nodes (length of nodal fields)"))
        self.register_variable(Integer("n_cells", causality=par, variability=fixed, getter=lambda: f.n_cells,
                                       setter=lambda v: f.expect("n_cells", int(v)),
                                       description="number of mesh cells (length of cell fields)"))
        self.register_variable(String("mesh_sha256", causality=par, variability=fixed,
                                      getter=lambda: f.mesh_sha256,
                                      setter=lambda v: f.expect("mesh_sha256", str(v)),
                                      description="SHA-256 of mesh points and cells"))
        blocks = f.bind_scalars(first_vr=len(self.vars))
        if describe_variables():
            # only while exporting: pythonfmu writes the model description from these objects
            for field, _ in blocks:
                for i, name in enumerate(field.scalar_names()):
                    self.register_variable(Real(
                        name, causality=_CAUSALITY[field.causality], variability=_VARIABILITY[field.variability],
                        description=f"{field.description} [{field.unit}]" if i == 0 else None,
                        getter=_no_getter, setter=_no_setter))

    # -- data -------------------------------------------------------------------------
    def get_real(self, vrs: list[int]) -> list[float]:
        return self._facade.get_scalars(vrs)

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        self._facade.set_scalars(vrs, values)

    # -- life cycle -------------------------------------------------------------------------
    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        self._facade.start_time = float(start_time)

    def exit_initialization_mode(self) -> None:
        self._facade.exit_initialization()

    def do_step(self, current_time: float, step_size: float) -> bool:
        return self._facade.do_step(current_time, step_size)

    # -- state ------------------------------------------------------------------------------
    def _get_fmu_state(self) -> dict[str, Any]:
        return self._facade.get_state()

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        self._facade.set_state(state)

    _fmu_state_to_bytes = staticmethod(state_to_bytes)
    _fmu_state_from_bytes = staticmethod(state_from_bytes)


def _no_getter() -> float:  # pragma: no cover - get_real is overridden
    raise RuntimeError("field scalars are read through get_real")


def _no_setter(value: float) -> None:  # pragma: no cover - set_real is overridden
    raise RuntimeError("field scalars are written through set_real")

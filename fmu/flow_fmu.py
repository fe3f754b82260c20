"""FMI 2 co-simulation FMU of the flow component (pythonfmu).

Exported by :func:`fmu.export.export_fmu`; the mesh, material and parameters come from
``resources/tdfrac_data/spec.npz``. Fields are indexed Real scalars, 1-based in mesh
order: inputs ``mean_total_stress[j]``, ``pressure_iterate[i]``, ``permeability[j]``,
``biot_alpha[j]``, ``stiffness_factor[j]``, ``well_pressure``; parameters
``initial_pressure[i]`` (fixed), ``reference_mean_total_stress[j]`` and
``stabilisation_scale`` (tunable); outputs ``pressure[i]``, ``darcy_velocity_x[j]``,
``darcy_velocity_y[j]``, ``well_inflow``, ``drained_outflow`` (i: nodes, j: cells).

The module stem ``flow_fmu`` is unique among tdfrac FMUs (see :mod:`fmu.mechanics_fmu`).
"""

from __future__ import annotations

from typing import Any

from pythonfmu import Fmi2Slave

from fmu._fmi2 import Fmi2FieldMixin


class TdfracFlow(Fmi2FieldMixin, Fmi2Slave):
    """Transient Darcy flow with the fixed-stress source (tdfrac) on a fixed mesh."""

    _script_file = __file__
    component_kind = "flow"
    description = "tdfrac flow: Darcy flow with mean-total-stress source, P1 triangles, fields as indexed scalars"

    def __init__(self, **kwargs: Any) -> None:
        # Keep a method defined in this module: pythonfmu 0.7.0's native class lookup drops one
        # reference to the module's globals dict per instantiation when the slave class defines
        # no function here, which frees the dict and crashes the interpreter at the next GC.
        super().__init__(**kwargs)

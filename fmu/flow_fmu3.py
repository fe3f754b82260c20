"""FMI 3 co-simulation FMU of the flow component (pythonfmu3), fields as Float64 arrays.

Same variables as :mod:`fmu.flow_fmu`, each field one array of length n_nodes or n_cells
(``pressure``, ``mean_total_stress``, ``pressure_iterate``, ...), plus the ``start_time``
parameter. The module stem ``flow_fmu3`` is unique among tdfrac FMUs.
"""

from __future__ import annotations

from pythonfmu3 import Fmi3Slave

from fmu._fmi3 import Fmi3FieldMixin


class TdfracFlow3(Fmi3FieldMixin, Fmi3Slave):
    """tdfrac flow: Darcy flow with the fixed-stress source on a fixed mesh, fields as Float64 arrays."""

    _script_file = __file__
    component_kind = "flow"
